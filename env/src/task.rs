//! The tracking task for learning agents (DESIGN §4): observation, action, reward and episode
//! end on top of [`Env`], composed like gym-electric-motor's environments — the physical system
//! (`Env`), the reference (in the episode), a reward function ([`RewardWeights`]) and a
//! constraint monitor (the plant's safety events) — and wired by [`Task::step`].
//!
//! **Observation** (flat `f32`, normalized; the layout is data: [`Task::observation_fields`]):
//! each entry is `(value − offset) / scale` of a physical quantity with its SI unit:
//!
//! | name | unit | offset | scale |
//! |---|---|---|---|
//! | `position` | m | L/2 | L/2 |
//! | `reference` | m | L/2 | L/2 |
//! | `reference_preview_k` (k = 1…P, every `preview_stride` periods ahead) | m | L/2 | L/2 |
//! | `reference_velocity` | m/s | 0 | 0.5 |
//! | `error` (x_d − x) | m | 0 | 0.05 |
//! | `pressure_a`, `pressure_b` | Pa | 0 | P_relief |
//! | `shaft_speed` | rpm | 0 | nominal speed |
//! | `previous_pump_action` (and `previous_valve_a/b_action`) | 1 | 0 | 1 |
//!
//! The measured quantities are what the sensors report (noise, filter, quantization, delay), so
//! a classical controller can run on the observation: position, reference and pressures
//! de-normalize with the layout.
//!
//! **Action** (`f32` in [−1, 1]): the pump command — the solenoid current `a·i_max`
//! ([`PumpAction::Current`], default) or a displacement demand through the nominal dead-zone
//! inverse of §7.1 ([`PumpAction::Displacement`]) — and optionally the two flow-control valves,
//! opening `(a + 1)/2`.
//!
//! **Reward**: minus a cost, every term bounded to [0, 1] and weighted ([`RewardWeights`]):
//! `w_tracking·min((e/e_scale)², 1) + w_effort·a_pump² + w_rate·min((Δa_pump/2)², 1) +
//! w_oscillation·min(Δp_pp/1 MPa, 1) + w_energy·min(E_pump/(P_scale·dt), 1)`, where Δp_pp is
//! the largest peak-to-peak line pressure inside the period and E_pump the pump energy delivered
//! in the period. A safety event (relief valve, cavitation, end stop) ends the episode
//! (`terminated`) with reward `−safety_penalty_per_step·(remaining periods + 1)`, which
//! outweighs any return the rest of the episode could have had. The episode is `truncated` at
//! its scenario duration.

use crate::env::Env;
use crate::error::{EnvError, Result};
use crate::plant::{Command, EnergyAccount, PlantState, StepEvents};
use crate::scenario::{MAX_EPISODE_PERIODS, Scenario};
use rand::{RngCore, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

/// How the first action entry drives the pump.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PumpAction {
    /// Solenoid current a·i_max [mA] (the raw actuator, dead zone included).
    #[default]
    Current,
    /// Displacement demand a, sent through the nominal dead-zone inverse (§7.1).
    Displacement,
}

/// Weights of the reward terms (see the module docs); all ≥ 0.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardWeights {
    /// Weight of the squared normalized tracking error. Default 1.
    pub tracking: f64,
    /// Error scale e_scale [m]. Default 0.01 m.
    pub error_scale_m: f64,
    /// Weight of the squared pump action. Default 0.01.
    pub effort: f64,
    /// Weight of the squared pump action change. Default 0.05.
    pub rate: f64,
    /// Weight of the in-period pressure oscillation. Default 0.1.
    pub oscillation: f64,
    /// Weight of the pump energy delivered. Default 0.01.
    pub energy: f64,
    /// Power scale of the energy term [W]. Default 1000 W.
    pub power_scale_w: f64,
    /// Penalty per remaining period when a safety event ends the episode. Default 2, above the
    /// largest possible per-period cost with the default weights (1.17).
    pub safety_penalty_per_step: f64,
}

impl Default for RewardWeights {
    fn default() -> Self {
        Self {
            tracking: 1.0,
            error_scale_m: 0.01,
            effort: 0.01,
            rate: 0.05,
            oscillation: 0.1,
            energy: 0.01,
            power_scale_w: 1000.0,
            safety_penalty_per_step: 2.0,
        }
    }
}

/// Most future reference samples an observation may hold.
pub const MAX_PREVIEW_STEPS: usize = 1000;

/// Options of a [`Task`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TaskConfig {
    /// Number of future reference samples in the observation. Default 5.
    pub preview_steps: usize,
    /// Periods between preview samples. Default 5 (0.1 s at 50 Hz).
    pub preview_stride: usize,
    /// Pump action mapping.
    pub pump_action: PumpAction,
    /// Also act on the two flow-control valves (action size 3 instead of 1).
    pub valve_actions: bool,
    /// Reward weights.
    pub reward: RewardWeights,
    /// Whether safety events end the episode. Default true.
    pub terminate_on_safety_event: bool,
}

impl Default for TaskConfig {
    fn default() -> Self {
        Self {
            preview_steps: 5,
            preview_stride: 5,
            pump_action: PumpAction::Current,
            valve_actions: false,
            reward: RewardWeights::default(),
            terminate_on_safety_event: true,
        }
    }
}

impl TaskConfig {
    /// Checks ranges, naming the offending field.
    pub fn validate(&self) -> Result<()> {
        let w = &self.reward;
        for (field, value, positive) in [
            ("reward.tracking", w.tracking, false),
            ("reward.error_scale_m", w.error_scale_m, true),
            ("reward.effort", w.effort, false),
            ("reward.rate", w.rate, false),
            ("reward.oscillation", w.oscillation, false),
            ("reward.energy", w.energy, false),
            ("reward.power_scale_w", w.power_scale_w, true),
            ("reward.safety_penalty_per_step", w.safety_penalty_per_step, false),
        ] {
            if !value.is_finite() || value < 0.0 || (positive && value == 0.0) {
                return Err(EnvError::InvalidValue {
                    origin: "task config".into(),
                    field: field.into(),
                    value: value.to_string(),
                    reason: if positive {
                        "must be finite and > 0"
                    } else {
                        "must be finite and ≥ 0"
                    }
                    .into(),
                });
            }
        }
        if self.preview_steps > MAX_PREVIEW_STEPS {
            return Err(EnvError::InvalidValue {
                origin: "task config".into(),
                field: "preview_steps".into(),
                value: self.preview_steps.to_string(),
                reason: format!("must be ≤ {MAX_PREVIEW_STEPS} (each is an observation entry)"),
            });
        }
        if self.preview_stride > MAX_EPISODE_PERIODS as usize {
            return Err(EnvError::InvalidValue {
                origin: "task config".into(),
                field: "preview_stride".into(),
                value: self.preview_stride.to_string(),
                reason: format!("must be ≤ {MAX_EPISODE_PERIODS} periods, the longest episode"),
            });
        }
        if self.preview_steps > 0 && self.preview_stride == 0 {
            return Err(EnvError::InvalidValue {
                origin: "task config".into(),
                field: "preview_stride".into(),
                value: "0".into(),
                reason: "must be ≥ 1 when preview_steps > 0".into(),
            });
        }
        Ok(())
    }

    /// Number of action entries (1 or 3).
    pub fn action_size(&self) -> usize {
        if self.valve_actions { 3 } else { 1 }
    }
}

/// One entry of the observation layout: `observation = (value − offset) / scale`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ObservationField {
    /// Name, e.g. `"pressure_a"`.
    pub name: String,
    /// SI unit of the physical value, e.g. `"Pa"`.
    pub unit: &'static str,
    /// Offset subtracted before scaling [unit].
    pub offset: f64,
    /// Scale divided by [unit].
    pub scale: f64,
}

/// The outcome of one [`Task::step`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition {
    /// Reward of the period.
    pub reward: f64,
    /// The episode ended by a safety event.
    pub terminated: bool,
    /// The episode reached its duration.
    pub truncated: bool,
}

/// The terms of the last reward, for `info` and debugging.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct RewardTerms {
    /// Tracking cost (weighted).
    pub tracking: f64,
    /// Effort cost (weighted).
    pub effort: f64,
    /// Rate cost (weighted).
    pub rate: f64,
    /// Oscillation cost (weighted).
    pub oscillation: f64,
    /// Energy cost (weighted).
    pub energy: f64,
    /// Safety penalty (0 unless terminated).
    pub safety: f64,
}

/// A scenario turned into a reinforcement-learning task; see the module docs.
#[derive(Clone, Debug)]
pub struct Task {
    scenario: Scenario,
    config: TaskConfig,
    env: Env,
    episode_seeds: Pcg64Mcg,
    previous_action: [f64; 3],
    last_terms: RewardTerms,
    last_events: StepEvents,
    done: bool,
}

impl Task {
    /// A task on `scenario`; the first episode is drawn with `seed`.
    pub fn new(scenario: Scenario, config: TaskConfig, seed: u64) -> Result<Self> {
        config.validate()?;
        let mut episode_seeds = Pcg64Mcg::seed_from_u64(seed);
        let env = Env::new(scenario.sample(episode_seeds.next_u64())?);
        Ok(Self {
            scenario,
            config,
            env,
            episode_seeds,
            previous_action: [0.0; 3],
            last_terms: RewardTerms::default(),
            last_events: StepEvents::default(),
            done: false,
        })
    }

    /// Starts a new episode: with `Some(seed)` the episode-seed stream restarts from `seed`, with
    /// `None` it continues, so a seeded sequence of episodes is reproducible.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<()> {
        if let Some(seed) = seed {
            self.episode_seeds = Pcg64Mcg::seed_from_u64(seed);
        }
        let episode = self.scenario.sample(self.episode_seeds.next_u64())?;
        self.env.renew(episode);
        self.previous_action = [0.0; 3];
        self.last_terms = RewardTerms::default();
        self.last_events = StepEvents::default();
        self.done = false;
        Ok(())
    }

    /// The configuration.
    pub fn config(&self) -> &TaskConfig {
        &self.config
    }

    /// The environment of the current episode.
    pub fn env(&self) -> &Env {
        &self.env
    }

    /// Number of observation entries.
    pub fn observation_size(&self) -> usize {
        7 + self.config.preview_steps + self.config.action_size()
    }

    /// The observation layout (names, units, offsets, scales), in order.
    pub fn observation_fields(&self) -> Vec<ObservationField> {
        let p = &self.env.episode().nominal;
        let half_stroke = 0.5 * p.cylinder.stroke_m;
        let field = |name: String, unit, offset, scale| ObservationField {
            name,
            unit,
            offset,
            scale,
        };
        let mut fields = vec![
            field("position".into(), "m", half_stroke, half_stroke),
            field("reference".into(), "m", half_stroke, half_stroke),
        ];
        for k in 1..=self.config.preview_steps {
            fields.push(field(format!("reference_preview_{k}"), "m", half_stroke, half_stroke));
        }
        fields.push(field("reference_velocity".into(), "m/s", 0.0, 0.5));
        fields.push(field("error".into(), "m", 0.0, 0.05));
        fields.push(field("pressure_a".into(), "Pa", 0.0, p.valves.relief_pressure_pa));
        fields.push(field("pressure_b".into(), "Pa", 0.0, p.valves.relief_pressure_pa));
        fields.push(field("shaft_speed".into(), "rpm", 0.0, p.pump.shaft_speed_rpm));
        fields.push(field("previous_pump_action".into(), "1", 0.0, 1.0));
        if self.config.valve_actions {
            fields.push(field("previous_valve_a_action".into(), "1", 0.0, 1.0));
            fields.push(field("previous_valve_b_action".into(), "1", 0.0, 1.0));
        }
        fields
    }

    /// Writes the observation into `out` (length [`Task::observation_size`]).
    pub fn observe(&self, out: &mut [f32]) {
        let p = &self.env.episode().nominal;
        let half_stroke = 0.5 * p.cylinder.stroke_m;
        let o = self.env.observation();
        let m = &o.measurement;
        let stroke = |x: f64| ((x - half_stroke) / half_stroke) as f32;
        let mut i = 0;
        let mut push = |v: f32| {
            out[i] = v;
            i += 1;
        };
        push(stroke(m.position_m));
        push(stroke(o.reference.position_m));
        let preview_span = self.config.preview_steps * self.config.preview_stride;
        let preview = self.env.reference_preview(preview_span);
        for k in 1..=self.config.preview_steps {
            let index = k * self.config.preview_stride - 1;
            let x = preview
                .get(index)
                .or(preview.last())
                .map_or(o.reference.position_m, |r| r.position_m);
            push(stroke(x));
        }
        push((o.reference.velocity_m_per_s / 0.5) as f32);
        push(((o.reference.position_m - m.position_m) / 0.05) as f32);
        push((m.pressure_a_pa / p.valves.relief_pressure_pa) as f32);
        push((m.pressure_b_pa / p.valves.relief_pressure_pa) as f32);
        push((m.shaft_speed_rpm / p.pump.shaft_speed_rpm) as f32);
        for &a in &self.previous_action[..self.config.action_size()] {
            push(a as f32);
        }
    }

    /// The command an action asks for (clamped to [−1, 1]; non-finite entries are an error).
    pub fn command(&self, action: &[f32]) -> Result<Command> {
        let n = self.config.action_size();
        if action.len() != n {
            return Err(EnvError::InvalidInput {
                field: "action",
                value: action.len() as f64,
                reason: if n == 1 {
                    "expected 1 entry (pump)"
                } else {
                    "expected 3 entries (pump, valve a, valve b)"
                },
            });
        }
        if let Some(&bad) = action.iter().find(|a| !a.is_finite()) {
            return Err(EnvError::InvalidInput {
                field: "action",
                value: f64::from(bad),
                reason: "actions must be finite",
            });
        }
        let a = |k: usize| f64::from(action[k]).clamp(-1.0, 1.0);
        let prior = &self.env.episode().nominal;
        let pump_current_ma = match self.config.pump_action {
            PumpAction::Current => a(0) * prior.pump.max_current_ma,
            PumpAction::Displacement => {
                let (i_a, i_b) = (prior.pump.dead_zone_start_ma, prior.pump.full_displacement_current_ma);
                if a(0) == 0.0 {
                    0.0
                } else {
                    a(0).signum() * (i_a + a(0).abs() * (i_b - i_a))
                }
            }
        };
        let valve = |k: usize| if n == 3 { 0.5 * (a(k) + 1.0) } else { 0.0 };
        Ok(Command {
            pump_current_ma,
            valve_a: valve(1),
            valve_b: valve(2),
        })
    }

    /// Runs one control period with `action`. Stepping a finished episode is an error.
    pub fn step(&mut self, action: &[f32]) -> Result<Transition> {
        if self.done {
            return Err(EnvError::InvalidInput {
                field: "step",
                value: self.env.observation().period as f64,
                reason: "the episode has ended: reset first",
            });
        }
        let command = self.command(action)?;
        let energy_before = self.env.plant().energy().pump_delivered_j;
        let step = self.env.step(&command)?;
        let w = self.config.reward;
        let o = &step.observation;
        let error = o.reference.position_m - step.state.position_m;
        let pump = f64::from(action[0]).clamp(-1.0, 1.0);
        let s = &step.summary;
        let peak_to_peak = (s.pressure_a_range_pa[1] - s.pressure_a_range_pa[0])
            .max(s.pressure_b_range_pa[1] - s.pressure_b_range_pa[0]);
        let power = (self.env.plant().energy().pump_delivered_j - energy_before) / self.env.period_s();
        let mut terms = RewardTerms {
            tracking: w.tracking * ((error / w.error_scale_m).powi(2)).min(1.0),
            effort: w.effort * pump * pump,
            rate: w.rate * (0.5 * (pump - self.previous_action[0])).powi(2).min(1.0),
            oscillation: w.oscillation * (peak_to_peak / 1e6).min(1.0),
            energy: w.energy * (power / w.power_scale_w).clamp(0.0, 1.0),
            safety: 0.0,
        };
        let terminated = self.config.terminate_on_safety_event && s.events.any();
        if terminated {
            let remaining = self.env.periods().saturating_sub(o.period);
            terms.safety = w.safety_penalty_per_step * (remaining + 1) as f64;
        }
        for (k, slot) in self.previous_action[..self.config.action_size()].iter_mut().enumerate() {
            *slot = f64::from(action[k]).clamp(-1.0, 1.0);
        }
        self.last_terms = terms;
        self.last_events = s.events;
        let truncated = step.finished && !terminated;
        self.done = terminated || truncated;
        Ok(Transition {
            reward: -(terms.tracking + terms.effort + terms.rate + terms.oscillation + terms.energy + terms.safety),
            terminated,
            truncated,
        })
    }

    /// The true state (for `info`).
    pub fn state(&self) -> &PlantState {
        self.env.plant().state()
    }

    /// The energy account of the episode so far.
    pub fn energy(&self) -> &EnergyAccount {
        self.env.plant().energy()
    }

    /// The reward terms of the last step.
    pub fn reward_terms(&self) -> &RewardTerms {
        &self.last_terms
    }

    /// The safety events of the last step.
    pub fn events(&self) -> &StepEvents {
        &self.last_events
    }

    /// Whether the episode has ended (terminated or truncated).
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// Periods in an episode of this scenario.
    pub fn max_episode_steps(&self) -> usize {
        self.env.periods()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn task(config: TaskConfig) -> Task {
        Task::new(Scenario::builtin("randomized").unwrap(), config, 3).unwrap()
    }

    #[test]
    fn observation_matches_its_layout_and_denormalizes_to_the_measurement() {
        let t = task(TaskConfig::default());
        let fields = t.observation_fields();
        assert_eq!(fields.len(), t.observation_size());
        let mut obs = vec![0.0f32; t.observation_size()];
        t.observe(&mut obs);
        let value = |name: &str| {
            let (i, f) = fields.iter().enumerate().find(|(_, f)| f.name == name).unwrap();
            f64::from(obs[i]) * f.scale + f.offset
        };
        let m = t.env().observation().measurement;
        assert!((value("position") - m.position_m).abs() < 1e-6);
        assert!((value("pressure_a") - m.pressure_a_pa).abs() < 10.0);
    }

    #[test]
    fn same_seed_same_episode_and_seed_stream_continues() {
        let run = |t: &mut Task| {
            let mut rewards = Vec::new();
            for _ in 0..50 {
                rewards.push(t.step(&[0.3]).unwrap().reward);
            }
            rewards
        };
        let mut a = task(TaskConfig::default());
        let mut b = task(TaskConfig::default());
        assert_eq!(run(&mut a), run(&mut b));
        a.reset(None).unwrap();
        b.reset(Some(3)).unwrap();
        assert_ne!(run(&mut a), run(&mut b), "reset(None) draws the next episode");
    }

    #[test]
    fn bad_actions_are_errors_naming_the_problem() {
        let mut t = task(TaskConfig::default());
        let e = t.step(&[0.1, 0.2]).unwrap_err().to_string();
        assert!(e.contains("action") && e.contains("expected 1 entry"), "{e}");
        let e = t.step(&[f32::NAN]).unwrap_err().to_string();
        assert!(e.contains("finite"), "{e}");
    }

    #[test]
    fn slamming_into_the_end_stop_terminates_with_a_penalty_beyond_any_return() {
        let mut t = task(TaskConfig::default());
        let mut last = None;
        for _ in 0..t.max_episode_steps() {
            let tr = t.step(&[1.0]).unwrap();
            if tr.terminated {
                last = Some(tr);
                break;
            }
        }
        let tr = last.expect("full extension hits the end stop or the relief valve");
        let remaining = (t.max_episode_steps() - t.env().observation().period) as f64;
        assert!(tr.reward < -1.17 * remaining, "{}", tr.reward);
        assert!(t.step(&[0.0]).is_err(), "a finished episode needs a reset");
    }
}
