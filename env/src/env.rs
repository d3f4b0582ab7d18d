//! One control period of the closed loop, the same in training, benchmarking and deployment
//! (DESIGN §1): the command is held (ZOH) over the period, the plant advances, the sensors sample.
//!
//! [`Env`] wires an [`Episode`] (true parameters, reference, shaft-speed schedule, external
//! force pulses; drawn from a [`crate::scenario::Scenario`]) to a [`Plant`] and its [`Sensors`].
//! It knows nothing of rewards or controllers: the Python environment adds the reward, the
//! benchmark adds the controller, the deployed loop replaces the plant by the bus.
//!
//! What happened in a period is one record, a [`Step`]: what went in (the observation the
//! command was computed from, the command) and what came out (the true state, the in-period
//! summary, the next observation). Everything else that describes a period is derived from it:
//! the benchmark's trace rows, the task's reward ([`crate::task`]) and the `info` of
//! [`crate::info`].

use crate::error::Result;
use crate::plant::{Command, PeriodSummary, Plant, PlantState};
use crate::reference::{Reference, ReferenceTrajectory};
use crate::scenario::Episode;
use crate::sensors::{Measurement, Sensors};

/// What the controller gets at the start of a period.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Observation {
    /// Index k of the period about to start (time k·dt).
    pub period: usize,
    /// The measurement available now (after the transport delay).
    pub measurement: Measurement,
    /// The reference at time k·dt.
    pub reference: Reference,
}

/// The record of one control period, from time k·dt to (k + 1)·dt; [`Env::step`] returns it and
/// [`Env::last_step`] keeps it.
///
/// After a reset, before any period has run, [`Env::last_step`] is the record of the initial
/// instant: `start` and `observation` are both the first observation, the command is zero, the
/// pressure ranges are the initial pressures and there are no events.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Step {
    /// The observation at the start of the period, the one the command was computed from.
    pub start: Observation,
    /// The command held over the period, as given to [`Env::step`].
    pub command: Command,
    /// Pump shaft speed during the period [rpm] (the episode's schedule at its start).
    pub shaft_speed_rpm: f64,
    /// Simulated time at the end of the period [s]: the plant's clock, a running sum of periods
    /// (within rounding of (k + 1)·dt).
    pub time_s: f64,
    /// The true state at the end of the period.
    pub state: PlantState,
    /// Safety events and pressure excursions during the period.
    pub summary: PeriodSummary,
    /// The observation at the end of the period, for the next one.
    pub observation: Observation,
    /// The episode's duration is reached.
    pub finished: bool,
}

/// The simulated machine for one episode.
#[derive(Clone, Debug)]
pub struct Env {
    episode: Episode,
    plant: Plant,
    sensors: Sensors,
    reference: ReferenceTrajectory,
    period_s: f64,
    periods: usize,
    period: usize,
    /// The record of the last period (of the initial instant after a reset).
    last: Step,
}

impl Env {
    /// An environment for `episode`, reset and ready to step.
    pub fn new(episode: Episode) -> Self {
        Self::with_reference(episode, None)
    }

    /// Starts `episode` in place of the current one, reset and ready to step, as [`Env::new`]
    /// would; the sampled reference is kept when the new episode has the same reference, control
    /// rate and duration (an RL task's episodes usually do, and short episodes then do not pay for
    /// sampling the whole reference again).
    pub fn renew(&mut self, episode: Episode) {
        let same_reference = episode.reference == self.episode.reference
            && episode.control_rate_hz == self.episode.control_rate_hz
            && episode.duration_s == self.episode.duration_s;
        let kept = same_reference.then(|| std::mem::take(&mut self.reference));
        *self = Self::with_reference(episode, kept);
    }

    /// [`Env::new`] with the reference samples given (`None`: sampled from the episode).
    fn with_reference(episode: Episode, reference: Option<ReferenceTrajectory>) -> Self {
        let period_s = 1.0 / episode.control_rate_hz;
        let periods = (episode.duration_s * episode.control_rate_hz).round() as usize;
        let plant = Plant::new(episode.params, episode.initial_position_m);
        let sensors = Sensors::new(episode.params.sensors, episode.noise_seed);
        let reference =
            reference.unwrap_or_else(|| ReferenceTrajectory::generate(&episode.reference, period_s, periods));
        let mut env = Self {
            episode,
            plant,
            sensors,
            reference,
            period_s,
            periods,
            period: 0,
            last: Step::default(),
        };
        env.reset();
        env
    }

    /// Restarts the episode from its initial state and noise seed.
    pub fn reset(&mut self) -> Observation {
        self.plant.reset(self.episode.initial_position_m);
        self.period = 0;
        self.apply_schedule();
        let measurement = self.sensors.reset(&self.plant, self.episode.noise_seed);
        let observation = Observation {
            period: 0,
            measurement,
            reference: self.reference.at(0),
        };
        let state = *self.plant.state();
        self.last = Step {
            start: observation,
            command: Command::default(),
            shaft_speed_rpm: self.plant.shaft_speed_rpm(),
            time_s: self.plant.time_s(),
            state,
            summary: PeriodSummary {
                pressure_a_range_pa: [state.pressure_a_pa; 2],
                pressure_b_range_pa: [state.pressure_b_pa; 2],
                ..PeriodSummary::default()
            },
            observation,
            finished: self.periods == 0,
        };
        observation
    }

    /// Runs one control period with `command` held. Rejects non-finite commands
    /// ([`Command::check_finite`]).
    pub fn step(&mut self, command: &Command) -> Result<Step> {
        command.check_finite()?;
        self.apply_schedule();
        let start = self.last.observation;
        let summary = self.plant.advance(command, self.period_s);
        self.period += 1;
        let measurement = self.sensors.sample(&self.plant);
        self.last = Step {
            start,
            command: *command,
            shaft_speed_rpm: self.plant.shaft_speed_rpm(),
            time_s: self.plant.time_s(),
            state: *self.plant.state(),
            summary,
            observation: Observation {
                period: self.period,
                measurement,
                reference: self.reference.at(self.period),
            },
            finished: self.period >= self.periods,
        };
        Ok(self.last)
    }

    /// Sets shaft speed and external force for the period about to start.
    fn apply_schedule(&mut self) {
        let t = self.period as f64 * self.period_s;
        self.plant.set_shaft_speed_rpm(self.episode.shaft_speed_at(t));
        self.plant.set_external_force_n(self.episode.external_force_at(t));
    }

    /// The observation at the start of the current period.
    pub fn observation(&self) -> &Observation {
        &self.last.observation
    }

    /// The record of the last period, or of the initial instant after a reset ([`Step`]).
    pub fn last_step(&self) -> &Step {
        &self.last
    }

    /// The next `count` reference samples after the current one (shorter at the episode end).
    pub fn reference_preview(&self, count: usize) -> &[Reference] {
        let samples = self.reference.samples();
        let start = (self.period + 1).min(samples.len());
        &samples[start..(start + count).min(samples.len())]
    }

    /// The plant (true state, parameters, energy account).
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// Mutable access to the plant (e.g. to choose the integrator).
    pub fn plant_mut(&mut self) -> &mut Plant {
        &mut self.plant
    }

    /// The episode this environment runs.
    pub fn episode(&self) -> &Episode {
        &self.episode
    }

    /// Control period dt [s].
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Number of periods in the episode.
    pub fn periods(&self) -> usize {
        self.periods
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    /// Steps `env` with a fixed command pattern; the observations and true states.
    fn rollout(env: &mut Env, periods: usize) -> Vec<(Observation, PlantState)> {
        (0..periods)
            .map(|k| {
                let current = if k % 40 < 20 { 1200.0 } else { -900.0 };
                let step = env
                    .step(&Command {
                        pump_current_ma: current,
                        ..Command::default()
                    })
                    .unwrap();
                (step.observation, step.state)
            })
            .collect()
    }

    #[test]
    fn a_renewed_env_runs_as_a_new_one() {
        // Episodes of the randomized scenario share their reference; a changed reference is
        // sampled anew.
        let randomized = Scenario::builtin("randomized").unwrap();
        let (first, second) = (randomized.sample(1).unwrap(), randomized.sample(2).unwrap());
        assert_eq!(first.reference, second.reference);
        assert_ne!(first.params, second.params);
        let other = Scenario::builtin("extend-retract").unwrap().sample(3).unwrap();
        assert_ne!(first.reference, other.reference);
        for next in [second, other] {
            let mut renewed = Env::new(first.clone());
            rollout(&mut renewed, 30);
            renewed.renew(next.clone());
            let mut fresh = Env::new(next);
            assert_eq!(renewed.observation(), fresh.observation());
            assert_eq!(rollout(&mut renewed, 200), rollout(&mut fresh, 200));
            assert_eq!(renewed.reference_preview(5), fresh.reference_preview(5));
            assert_eq!(renewed.plant().energy(), fresh.plant().energy());
        }
    }

    #[test]
    fn a_step_records_what_went_in_and_what_came_out() {
        let mut env = Env::new(Scenario::builtin("extend-retract").unwrap().sample(4).unwrap());
        let initial = *env.last_step();
        assert_eq!(
            (initial.start, initial.observation),
            (*env.observation(), *env.observation())
        );
        assert_eq!((initial.state, initial.time_s), (*env.plant().state(), 0.0));
        assert!(!initial.summary.events.any());
        let command = Command {
            pump_current_ma: 1500.0,
            valve_a: 0.25,
            valve_b: 0.0,
        };
        let mut before = *env.observation();
        for k in 1..=60 {
            let step = env.step(&command).unwrap();
            assert_eq!(&step, env.last_step());
            assert_eq!((step.start, step.command), (before, command), "period {k}");
            assert_eq!(step.observation, *env.observation());
            assert_eq!(step.observation.period, k);
            assert_eq!(step.state, *env.plant().state());
            assert_eq!(
                (step.time_s, step.shaft_speed_rpm),
                (env.plant().time_s(), env.plant().shaft_speed_rpm())
            );
            let [low, high] = step.summary.pressure_a_range_pa;
            assert!(low <= step.state.pressure_a_pa && step.state.pressure_a_pa <= high);
            before = step.observation;
        }
        assert!(
            env.last_step().state.position_m > initial.state.position_m,
            "1.5 A extends the rod"
        );
    }
}
