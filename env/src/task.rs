//! The tracking task for learning agents (DESIGN §4): observation, action, reward and episode
//! end on top of [`Env`], composed like gym-electric-motor's environments — the physical system
//! (`Env`), the reference (in the episode), a reward function ([`RewardWeights`]) and a
//! constraint monitor (the plant's safety events) — and wired by [`Task::step`].
//!
//! **Observation and action**: the table of [`crate::observation`] (fixed physical scales, the
//! same for a policy in the benchmark or the deployed loop), built from what the sensors report.
//! A [`Command`] can also be applied as is ([`Task::step_command`]): a classical controller's
//! exact command, which the action then records as the nearest action.
//!
//! **Reward**: minus a cost, every term weighted ([`RewardWeights`]), with e the true tracking
//! error, a the pump action and Δi the change of the commanded pump current:
//!
//! `w_tracking·ln(1 + |e|/e_scale) + w_effort·a² + w_rate·|Δi|/i_max + w_chatter·c_k + w_oscillation·min(Δp_pp/1 MPa, 1) + w_oscillation_flag·[Δp_pp > 0.5 MPa] + w_energy·min(E_pump/(P_scale·dt), 1)`
//!
//! where Δp_pp is the largest peak-to-peak line pressure inside the period and E_pump the pump
//! energy delivered in the period.
//!
//! The chatter and oscillation-flag terms are the benchmark's score factors taken per period
//! (`docs/metrics.md`): c_k = (|ī_k − ī_(k−1)| − |y_k − y_(k−1)|)/i_max is period k's share of
//! `command_chatter_per_s`, the command's travel that the pump's first-order lag y (τ_p of the
//! true pump, y_k = y_(k−1) + α·(ī_(k−1) − y_(k−1)), α = 1 − e^(−T/τ_p)) does not follow, so
//! its sum over an episode is the metric times i_max·N·T; and [Δp_pp > 0.5 MPa] is the
//! in-period excursion that the oscillation criterion counts (Tables 5.2/5.3). Both weigh 0 by
//! default.
//!
//! - The logarithm is sharp at zero (a 0.1 mm offset still costs) and keeps a gradient at large
//!   errors (a squared error saturated at e_scale gives none past it), while bounded by the
//!   stroke: ln(1 + 0.508 m/10 mm) = 3.95 on the testbed.
//! - |Δi|/i_max is the command's total variation in full scales, what the benchmark's smoothness
//!   criterion charges (a chattering command wears a real solenoid and swash plate). It is taken
//!   on the current, not the action: through the dead-zone inverse a tiny action crossing zero
//!   jumps the current by twice the dead-zone start (±630 mA on the testbed), which the action's
//!   change would not show.
//!
//! A safety event (relief valve, cavitation, end stop) ends the episode (`terminated`) with
//! reward `−safety_penalty_per_step·(remaining periods + 1)`. The default per-step penalty is
//! above the largest per-period cost of the default weights on the testbed, so ending early never
//! pays. The episode is `truncated` at its scenario duration.

use crate::base::{BaseController, BaseFactory, combine, no_base_controllers};
use crate::env::Env;
use crate::error::{EnvError, Result};
use crate::observation::{ActionMapping, MAX_HISTORY, ObservationLayout, Observer};
pub use crate::observation::{ObservationField, PumpAction};
use crate::plant::{Command, EnergyAccount, PlantState, StepEvents};
use crate::scenario::{MAX_EPISODE_PERIODS, Scenario};
use rand::{RngCore, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

/// Weights of the reward terms (see the module docs); all ≥ 0.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardWeights {
    /// Weight of the logarithmic tracking error ln(1 + |e|/e_scale). Default 1.
    pub tracking: f64,
    /// Error scale e_scale [m]. Default 0.01 m.
    pub error_scale_m: f64,
    /// Weight of the squared pump action. Default 0.01.
    pub effort: f64,
    /// Weight of the pump current's change |Δi|/i_max (its total variation). Default 1.
    pub rate: f64,
    /// Weight of the per-period command chatter c_k (the score's smoothness measure). Default 0.
    pub chatter: f64,
    /// Weight of the in-period pressure oscillation. Default 0.5.
    pub oscillation: f64,
    /// Weight of a period whose pressure excursion the oscillation criterion counts. Default 0.
    pub oscillation_flag: f64,
    /// Weight of the pump energy delivered. Default 0.01.
    pub energy: f64,
    /// Power scale of the energy term [W]. Default 1000 W.
    pub power_scale_w: f64,
    /// Penalty per remaining period when a safety event ends the episode. Default 7, above the
    /// largest per-period cost with the default weights on the testbed (3.95 + 0.01 + 2 + 0.5 +
    /// 0.01 = 6.47).
    pub safety_penalty_per_step: f64,
}

impl Default for RewardWeights {
    fn default() -> Self {
        Self {
            tracking: 1.0,
            error_scale_m: 0.01,
            effort: 0.01,
            rate: 1.0,
            chatter: 0.0,
            oscillation: 0.5,
            oscillation_flag: 0.0,
            energy: 0.01,
            power_scale_w: 1000.0,
            safety_penalty_per_step: 7.0,
        }
    }
}

/// Most future reference samples an observation may hold.
pub const MAX_PREVIEW_STEPS: usize = 1000;
/// Pressure excursion within a period that the oscillation criterion counts [Pa] (the
/// benchmark's `OSCILLATION_PEAK_TO_PEAK_PA`, Tables 5.2/5.3).
pub const OSCILLATION_PEAK_TO_PEAK_PA: f64 = 0.5e6;
/// Default largest correction of a residual policy [mA]: a fifth of the testbed's ±2 A drive.
pub const DEFAULT_CORRECTION_LIMIT_MA: f64 = 400.0;

/// Options of a [`Task`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
    /// Pump commands sent in the last periods in the observation ([`crate::observation`]).
    /// Default 0.
    pub command_history: usize,
    /// Changes of the measured position over the last periods in the observation. Default 0.
    pub position_history: usize,
    /// A controller that runs beside the policy ([`crate::base`]): `"vl"` (the valve loop while
    /// the policy drives the pump) or the base of a residual policy (`"hybrid+vl"`, with
    /// `pump_action = "correction"`). Default none.
    pub base: Option<String>,
    /// Largest correction of `pump_action = "correction"` [mA]. Default
    /// [`DEFAULT_CORRECTION_LIMIT_MA`].
    pub correction_limit_ma: f64,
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
            command_history: 0,
            position_history: 0,
            base: None,
            correction_limit_ma: DEFAULT_CORRECTION_LIMIT_MA,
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
            ("reward.chatter", w.chatter, false),
            ("reward.oscillation", w.oscillation, false),
            ("reward.oscillation_flag", w.oscillation_flag, false),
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
        for (field, value) in [
            ("command_history", self.command_history),
            ("position_history", self.position_history),
        ] {
            if value > MAX_HISTORY {
                return Err(EnvError::InvalidValue {
                    origin: "task config".into(),
                    field: field.into(),
                    value: value.to_string(),
                    reason: format!("must be ≤ {MAX_HISTORY} periods"),
                });
            }
        }
        if !(self.correction_limit_ma.is_finite() && self.correction_limit_ma > 0.0) {
            return Err(EnvError::InvalidValue {
                origin: "task config".into(),
                field: "correction_limit_ma".into(),
                value: self.correction_limit_ma.to_string(),
                reason: "must be finite and > 0".into(),
            });
        }
        match (&self.base, self.pump_action) {
            (None, PumpAction::Correction) => {
                return Err(EnvError::InvalidValue {
                    origin: "task config".into(),
                    field: "pump_action".into(),
                    value: "correction".into(),
                    reason: "corrects a base controller's command: set `base` (e.g. \"hybrid+vl\")".into(),
                });
            }
            (Some(base), _) if base.trim().is_empty() || base.contains("policy:") => {
                return Err(EnvError::InvalidValue {
                    origin: "task config".into(),
                    field: "base".into(),
                    value: format!("{base:?}"),
                    reason: "must name classical controllers (e.g. \"vl\" or \"hybrid+vl\"), not a policy".into(),
                });
            }
            _ => {}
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
        self.actions().size()
    }

    /// The observation layout of this configuration.
    pub fn layout(&self) -> ObservationLayout {
        ObservationLayout {
            preview_steps: self.preview_steps,
            preview_stride: self.preview_stride,
            valve_actions: self.valve_actions,
            command_history: self.command_history,
            position_history: self.position_history,
            base_command: self.base.is_some(),
        }
    }

    /// The action mapping of this configuration.
    pub fn actions(&self) -> ActionMapping {
        ActionMapping {
            pump_action: self.pump_action,
            valve_actions: self.valve_actions,
            correction_limit_ma: self.correction_limit_ma,
        }
    }
}

/// The task's verdict on one period: its reward and whether the episode ends.
///
/// The period itself is recorded once, by the environment ([`Env::last_step`], a
/// [`crate::env::Step`]); this type holds only what the task adds to that record. It stays
/// separate because reward and termination belong to the task, not to the machine: the same
/// period judged with other [`RewardWeights`] or another `terminate_on_safety_event` gives
/// another transition, and the benchmark and the deployed loop step the environment without one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition {
    /// Reward of the period.
    pub reward: f64,
    /// The episode ended by a safety event.
    pub terminated: bool,
    /// The episode reached its duration (the record's `finished`) without a safety event ending
    /// it first.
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
    /// Chatter cost (weighted).
    pub chatter: f64,
    /// Oscillation cost (weighted).
    pub oscillation: f64,
    /// Oscillation-flag cost (weighted).
    pub oscillation_flag: f64,
    /// Energy cost (weighted).
    pub energy: f64,
    /// Safety penalty (0 unless terminated).
    pub safety: f64,
}

/// A scenario turned into a reinforcement-learning task; see the module docs.
#[derive(Debug)]
pub struct Task {
    scenario: Scenario,
    config: TaskConfig,
    env: Env,
    episode_seeds: Pcg64Mcg,
    observer: Observer,
    /// Pump current of the last command [mA] (0 at the start of an episode).
    previous_current_ma: f64,
    /// The pump's lag output y of the chatter term [mA] (`None` before the first command).
    lagged_current_ma: Option<f64>,
    /// The controller beside the policy and its command for the current period.
    base: Option<(Box<dyn BaseController>, Command)>,
    last_terms: RewardTerms,
    done: bool,
}

impl Task {
    /// A task on `scenario`; the first episode is the one `scenario.sample(seed)` draws (the
    /// benchmark's episode for `seed`).
    /// A task whose config names a `base` needs [`Task::with_bases`].
    pub fn new(scenario: Scenario, config: TaskConfig, seed: u64) -> Result<Self> {
        Self::with_bases(scenario, config, seed, &no_base_controllers)
    }

    /// [`Task::new`], building the config's `base` controller (if any) with `bases` for the
    /// scenario's nominal plant.
    pub fn with_bases(scenario: Scenario, config: TaskConfig, seed: u64, bases: &BaseFactory) -> Result<Self> {
        config.validate()?;
        let env = Env::new(scenario.sample(seed)?);
        let base = match &config.base {
            Some(spec) => {
                let controller = bases(spec, &env.episode().nominal).map_err(|reason| EnvError::InvalidValue {
                    origin: "task config".into(),
                    field: "base".into(),
                    value: format!("{spec:?}"),
                    reason,
                })?;
                Some((controller, Command::default()))
            }
            None => None,
        };
        let observer = Observer::new(config.layout(), env.period_s());
        let mut task = Self {
            scenario,
            config,
            env,
            episode_seeds: Pcg64Mcg::seed_from_u64(seed),
            observer,
            previous_current_ma: 0.0,
            lagged_current_ma: None,
            base,
            last_terms: RewardTerms::default(),
            done: false,
        };
        task.sense();
        Ok(task)
    }

    /// Takes in the period's measurement: the observer's, and the base controller's command.
    fn sense(&mut self) {
        let o = self.env.observation();
        self.observer.sense(&o.measurement, &o.reference);
        if let Some((base, command)) = &mut self.base {
            let preview = self.env.reference_preview(base.preview_periods());
            *command = base.command(&o.measurement, &o.reference, preview, self.env.period_s());
            let i_max = self.env.episode().nominal.pump.max_current_ma;
            self.observer.set_base_command(command.pump_current_ma / i_max);
        }
    }

    /// Starts a new episode: with `Some(seed)` the episode `scenario.sample(seed)` (and the
    /// episode-seed stream restarts from `seed`), with `None` the next episode of the stream, so
    /// a seeded sequence of episodes is reproducible.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<()> {
        let episode_seed = match seed {
            Some(seed) => {
                self.episode_seeds = Pcg64Mcg::seed_from_u64(seed);
                seed
            }
            None => self.episode_seeds.next_u64(),
        };
        let episode = self.scenario.sample(episode_seed)?;
        self.env.renew(episode);
        self.observer.reset();
        self.previous_current_ma = 0.0;
        self.lagged_current_ma = None;
        if let Some((base, _)) = &mut self.base {
            base.reset();
        }
        self.sense();
        self.last_terms = RewardTerms::default();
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
        self.observer.layout().size()
    }

    /// The observation layout (names, units, offsets, scales, bounds), in order.
    pub fn observation_fields(&self) -> Vec<ObservationField> {
        self.observer.layout().fields()
    }

    /// Writes the observation into `out` (length [`Task::observation_size`]).
    pub fn observe(&self, out: &mut [f32]) {
        let o = self.env.observation();
        let preview = self.env.reference_preview(self.observer.layout().preview_periods());
        self.observer.write(&o.measurement, &o.reference, preview, out);
    }

    /// The command an action asks for (clamped to [−1, 1]; a wrong length or a non-finite entry
    /// is an error), the base controller's command of the period added.
    pub fn command(&self, action: &[f32]) -> Result<Command> {
        let mapping = self.config.actions();
        mapping.check(action)?;
        let own = mapping.command(action, &self.env.episode().nominal);
        Ok(match &self.base {
            Some((_, base)) => combine(base, &own),
            None => own,
        })
    }

    /// The base controller's command of the current period (none without a base).
    pub fn base_command(&self) -> Option<&Command> {
        self.base.as_ref().map(|(_, command)| command)
    }

    /// Runs one control period with `action`. Stepping a finished episode is an error.
    pub fn step(&mut self, action: &[f32]) -> Result<Transition> {
        let command = self.command(action)?;
        let mut taken = [0.0; 3];
        for (slot, &a) in taken.iter_mut().zip(action) {
            *slot = f64::from(a).clamp(-1.0, 1.0);
        }
        self.advance(&command, taken)
    }

    /// Runs one control period with `command` applied as is (valves included, whatever the
    /// action size); the observation records the action that asks for it
    /// ([`Task::action_of`]). Stepping a finished episode is an error.
    pub fn step_command(&mut self, command: &Command) -> Result<Transition> {
        let taken = self.action_of(command);
        self.advance(command, taken)
    }

    /// The action (clamped to [−1, 1]) that asks for `command` this period: with a base, for
    /// what `command` adds to the base's command ([`ActionMapping::action`] of the difference).
    pub fn action_of(&self, command: &Command) -> [f64; 3] {
        let own = match &self.base {
            Some((_, base)) => Command {
                pump_current_ma: command.pump_current_ma - base.pump_current_ma,
                valve_a: command.valve_a - base.valve_a,
                valve_b: command.valve_b - base.valve_b,
            },
            None => *command,
        };
        self.config.actions().action(&own, &self.env.episode().nominal)
    }

    fn advance(&mut self, command: &Command, taken: [f64; 3]) -> Result<Transition> {
        if self.done {
            return Err(EnvError::InvalidInput {
                field: "step",
                value: self.env.observation().period as f64,
                reason: "the episode has ended: reset first",
            });
        }
        let energy_before = self.env.plant().energy().pump_delivered_j;
        let step = self.env.step(command)?;
        let w = self.config.reward;
        let pump = self.env.episode().params.pump;
        let i_max = pump.max_current_ma;
        let sent = command.pump_current_ma.clamp(-i_max, i_max);
        // The metric's lag starts on the first command: that period travels nothing.
        let chatter = match self.lagged_current_ma {
            None => {
                self.lagged_current_ma = Some(sent);
                0.0
            }
            Some(lagged) => {
                let alpha = 1.0 - (-self.env.period_s() / pump.time_constant_s).exp();
                let previous = self.previous_current_ma.clamp(-i_max, i_max);
                let next = lagged + alpha * (previous - lagged);
                self.lagged_current_ma = Some(next);
                ((sent - previous).abs() - (next - lagged).abs()) / i_max
            }
        };
        let o = &step.observation;
        let error = o.reference.position_m - step.state.position_m;
        let pump = taken[0];
        let s = &step.summary;
        let peak_to_peak = (s.pressure_a_range_pa[1] - s.pressure_a_range_pa[0])
            .max(s.pressure_b_range_pa[1] - s.pressure_b_range_pa[0]);
        let power = (self.env.plant().energy().pump_delivered_j - energy_before) / self.env.period_s();
        let mut terms = RewardTerms {
            tracking: w.tracking * (error.abs() / w.error_scale_m).ln_1p(),
            effort: w.effort * pump * pump,
            rate: w.rate * (command.pump_current_ma - self.previous_current_ma).abs()
                / self.env.episode().nominal.pump.max_current_ma,
            chatter: w.chatter * chatter,
            oscillation: w.oscillation * (peak_to_peak / 1e6).min(1.0),
            oscillation_flag: if peak_to_peak > OSCILLATION_PEAK_TO_PEAK_PA {
                w.oscillation_flag
            } else {
                0.0
            },
            energy: w.energy * (power / w.power_scale_w).clamp(0.0, 1.0),
            safety: 0.0,
        };
        let terminated = self.config.terminate_on_safety_event && s.events.any();
        if terminated {
            let remaining = self.env.periods().saturating_sub(o.period);
            terms.safety = w.safety_penalty_per_step * (remaining + 1) as f64;
        }
        let i_max_nominal = self.env.episode().nominal.pump.max_current_ma;
        self.observer.acted(&taken, command.pump_current_ma / i_max_nominal);
        self.previous_current_ma = command.pump_current_ma;
        self.sense();
        self.last_terms = terms;
        let truncated = step.finished && !terminated;
        self.done = terminated || truncated;
        Ok(Transition {
            reward: -(terms.tracking
                + terms.effort
                + terms.rate
                + terms.chatter
                + terms.oscillation
                + terms.oscillation_flag
                + terms.energy
                + terms.safety),
            terminated,
            truncated,
        })
    }

    /// The true state at the end of the last period (at the start after a reset).
    pub fn state(&self) -> &PlantState {
        &self.env.last_step().state
    }

    /// The energy account of the episode so far.
    pub fn energy(&self) -> &EnergyAccount {
        self.env.plant().energy()
    }

    /// The reward terms of the last step.
    pub fn reward_terms(&self) -> &RewardTerms {
        &self.last_terms
    }

    /// The safety events of the last step (none after a reset).
    pub fn events(&self) -> &StepEvents {
        &self.env.last_step().summary.events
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
    fn a_seed_gives_the_episode_the_benchmark_draws_for_it() {
        let scenario = Scenario::builtin("randomized").unwrap();
        let mut t = Task::new(scenario.clone(), TaskConfig::default(), 7).unwrap();
        assert_eq!(t.env().episode(), &scenario.sample(7).unwrap());
        t.reset(Some(11)).unwrap();
        assert_eq!(t.env().episode(), &scenario.sample(11).unwrap());
    }

    #[test]
    fn a_command_step_applies_the_command_and_records_its_action() {
        let mut by_action = task(TaskConfig::default());
        let mut by_command = task(TaskConfig::default());
        let command = by_action.command(&[0.5]).unwrap();
        let a = by_action.step(&[0.5]).unwrap();
        let b = by_command.step_command(&command).unwrap();
        assert_eq!(a, b);
        let mut obs = [
            vec![0.0; by_action.observation_size()],
            vec![0.0; by_action.observation_size()],
        ];
        by_action.observe(&mut obs[0]);
        by_command.observe(&mut obs[1]);
        assert_eq!(obs[0], obs[1]);
    }

    #[test]
    fn the_chatter_term_charges_reversals_the_pump_lag_does_not_follow_and_not_a_held_command() {
        let config = TaskConfig {
            reward: RewardWeights {
                chatter: 1.0,
                ..Default::default()
            },
            terminate_on_safety_event: false,
            ..Default::default()
        };
        let chatter_of = |currents: &dyn Fn(usize) -> f64| {
            let mut t = task(config.clone());
            (0..100)
                .map(|k| {
                    t.step_command(&Command {
                        pump_current_ma: currents(k),
                        ..Default::default()
                    })
                    .unwrap();
                    t.reward_terms().chatter
                })
                .sum::<f64>()
        };
        let held = chatter_of(&|_| 900.0);
        assert_eq!(held, 0.0, "a held command travels nothing above the pump's bandwidth");
        let dither = chatter_of(&|k| if k % 2 == 0 { 900.0 } else { 700.0 });
        // 99 reversals of 200 mA, of which the 0.25 s lag follows a few percent: most of
        // 99·200/i_max in full scales.
        let i_max = Scenario::builtin("randomized")
            .unwrap()
            .sample(3)
            .unwrap()
            .params
            .pump
            .max_current_ma;
        assert!(dither > 0.8 * 99.0 * 200.0 / i_max, "{dither}");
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
        assert!(tr.reward < -6.47 * remaining, "{}", tr.reward);
        assert!(t.step(&[0.0]).is_err(), "a finished episode needs a reset");
    }
}
