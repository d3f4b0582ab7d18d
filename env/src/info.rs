//! The `info` of a step (DESIGN §4) as plain numbers: a [`StepInfo`] record taken from a
//! [`Task`] after each step, with the names of its entries (SI units in the names).
//!
//! Nothing here is measured twice: the top-level entries are read from the period's record
//! ([`Step`], kept by the environment), the groups from what the task adds to it (the energy
//! account so far, the reward terms, the episode seed). Each table pairs a name with the reader
//! of its source, so a name and its value cannot drift apart.
//!
//! Taking the record is the job of whoever stepped the task: [`crate::vector::VecTask`] takes it
//! on the worker thread right after the step, while the task's state is still in that core's
//! cache, so that the caller reads one contiguous table instead of every task (reading 64 tasks
//! stepped on the other core cost more than stepping them on one, measured).
//!
//! Groups, as the Python `info` dict nests them:
//! - [`STATE`] (top level): time, the true plant state and the reference;
//! - `episode_seed` (top level): the seed the episode was drawn with;
//! - [`ENERGY`]: the episode's energy account so far [J] (`EnergyAccount`);
//! - [`REWARD_TERMS`]: the weighted cost terms of the last step (reward = −their sum);
//! - [`SAFETY_EVENTS`]: which safety events happened during the last step.

use crate::env::Step;
use crate::plant::{EnergyAccount, StepEvents};
use crate::task::{RewardTerms, Task};

/// A number of the record: its name, its unit (`"1"`: a ratio or a weighted cost) and how to
/// read it from its source `S`.
pub type Number<S> = (&'static str, &'static str, fn(&S) -> f64);
/// A flag of the record and how to read it from its source `S`.
pub type Flag<S> = (&'static str, fn(&S) -> bool);

/// Top-level numbers, from the period's record: time, true plant state, reference, all at the
/// end of the period.
pub const STATE: [Number<Step>; 12] = [
    ("time_s", "s", |s| s.time_s),
    ("position_m", "m", |s| s.state.position_m),
    ("velocity_m_per_s", "m/s", |s| s.state.velocity_m_per_s),
    ("pressure_a_pa", "Pa", |s| s.state.pressure_a_pa),
    ("pressure_b_pa", "Pa", |s| s.state.pressure_b_pa),
    ("displacement_fraction", "1", |s| s.state.displacement_fraction),
    ("shuttle_spool", "1", |s| s.state.shuttle_spool),
    ("valve_opening_a", "1", |s| s.state.valve_opening_a),
    ("valve_opening_b", "1", |s| s.state.valve_opening_b),
    ("shaft_speed_rpm", "rpm", |s| s.shaft_speed_rpm),
    ("reference_position_m", "m", |s| s.observation.reference.position_m),
    ("reference_velocity_m_per_s", "m/s", |s| {
        s.observation.reference.velocity_m_per_s
    }),
];

/// `energy` numbers [J].
pub const ENERGY: [Number<EnergyAccount>; 12] = [
    ("pump_delivered_j", "J", |e| e.pump_delivered_j),
    ("pump_regenerated_j", "J", |e| e.pump_regenerated_j),
    ("charge_supplied_j", "J", |e| e.charge_supplied_j),
    ("charge_returned_j", "J", |e| e.charge_returned_j),
    ("check_valve_loss_j", "J", |e| e.check_valve_loss_j),
    ("shuttle_valve_loss_j", "J", |e| e.shuttle_valve_loss_j),
    ("flow_control_loss_j", "J", |e| e.flow_control_loss_j),
    ("relief_loss_j", "J", |e| e.relief_loss_j),
    ("leakage_loss_j", "J", |e| e.leakage_loss_j),
    ("friction_loss_j", "J", |e| e.friction_loss_j),
    ("end_stop_loss_j", "J", |e| e.end_stop_loss_j),
    ("external_work_j", "J", |e| e.external_work_j),
];

/// `reward_terms` numbers (weighted costs).
pub const REWARD_TERMS: [Number<RewardTerms>; 6] = [
    ("tracking", "1", |r| r.tracking),
    ("effort", "1", |r| r.effort),
    ("rate", "1", |r| r.rate),
    ("oscillation", "1", |r| r.oscillation),
    ("energy", "1", |r| r.energy),
    ("safety", "1", |r| r.safety),
];

/// `safety_events` flags, from the period's record.
pub const SAFETY_EVENTS: [Flag<StepEvents>; 3] = [
    ("end_stop", |e| e.end_stop),
    ("relief", |e| e.relief),
    ("cavitation", |e| e.cavitation),
];

/// The info of one task at one instant, entry k of each array named by entry k of the table of
/// the same name.
///
/// A type of its own (rather than the [`Step`] it is read from) because it is the Python `info`
/// dict's layout as fixed-size arrays: a vector step fills a contiguous table of them on its
/// worker threads, and `python/src/info.rs` turns one into a dict, or a batch into one numpy
/// row per entry, without knowing any field.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepInfo {
    /// [`STATE`] values.
    pub state: [f64; STATE.len()],
    /// The seed the episode was drawn with.
    pub episode_seed: u64,
    /// [`ENERGY`] values [J].
    pub energy: [f64; ENERGY.len()],
    /// [`REWARD_TERMS`] values.
    pub reward_terms: [f64; REWARD_TERMS.len()],
    /// [`SAFETY_EVENTS`] values.
    pub safety_events: [bool; SAFETY_EVENTS.len()],
}

impl StepInfo {
    /// The record of `task` as it is now: its last period ([`crate::env::Env::last_step`]) and
    /// what the task adds to it.
    pub fn of(task: &Task) -> Self {
        let step = task.env().last_step();
        Self {
            state: STATE.map(|(_, _, get)| get(step)),
            episode_seed: task.env().episode().seed,
            energy: ENERGY.map(|(_, _, get)| get(task.energy())),
            reward_terms: REWARD_TERMS.map(|(_, _, get)| get(task.reward_terms())),
            safety_events: SAFETY_EVENTS.map(|(_, get)| get(&step.summary.events)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use crate::task::TaskConfig;

    #[test]
    fn the_record_reads_the_task_it_names() {
        let mut task = Task::new(Scenario::builtin("randomized").unwrap(), TaskConfig::default(), 3).unwrap();
        for _ in 0..25 {
            task.step(&[0.4]).unwrap();
        }
        let info = StepInfo::of(&task);
        let index = |names: &[&str], name: &str| names.iter().position(|n| *n == name).unwrap();
        let state = |name| info.state[index(&STATE.map(|e| e.0), name)];
        assert_eq!(state("time_s"), task.env().plant().time_s());
        assert_eq!(state("position_m"), task.env().plant().state().position_m);
        assert_eq!(state("pressure_b_pa"), task.env().plant().state().pressure_b_pa);
        assert_eq!(state("shaft_speed_rpm"), task.env().plant().shaft_speed_rpm());
        assert_eq!(
            state("reference_velocity_m_per_s"),
            task.env().observation().reference.velocity_m_per_s
        );
        assert_eq!(
            info.energy[index(&ENERGY.map(|e| e.0), "pump_delivered_j")],
            task.energy().pump_delivered_j
        );
        assert!(task.energy().pump_delivered_j > 0.0, "a pumping step delivers energy");
        assert_eq!(
            info.reward_terms[index(&REWARD_TERMS.map(|e| e.0), "tracking")],
            task.reward_terms().tracking
        );
        assert_eq!(info.episode_seed, task.env().episode().seed);
        assert_eq!(
            info.safety_events,
            [task.events().end_stop, task.events().relief, task.events().cavitation]
        );
        task.reset(Some(3)).unwrap();
        let info = StepInfo::of(&task);
        assert_eq!(
            info.state[index(&STATE.map(|e| e.0), "time_s")],
            0.0,
            "a reset reads the initial instant"
        );
        assert_eq!(
            info.state[index(&STATE.map(|e| e.0), "position_m")],
            task.env().episode().initial_position_m
        );
        assert_eq!((info.safety_events, info.reward_terms), Default::default());
    }

    #[test]
    fn every_unit_is_the_one_its_name_ends_in() {
        let suffixes = [
            ("_m_per_s", "m/s"),
            ("_m", "m"),
            ("_s", "s"),
            ("_pa", "Pa"),
            ("_rpm", "rpm"),
            ("_j", "J"),
        ];
        let entries = STATE.iter().map(|e| (e.0, e.1));
        let entries = entries.chain(ENERGY.iter().map(|e| (e.0, e.1)));
        for (name, unit) in entries.chain(REWARD_TERMS.iter().map(|e| (e.0, e.1))) {
            let expected = suffixes.iter().find(|(s, _)| name.ends_with(s)).map_or("1", |(_, u)| u);
            assert_eq!(unit, expected, "{name}");
        }
    }

    #[test]
    fn names_are_unique_within_their_group() {
        for names in [
            STATE.map(|e| e.0).to_vec(),
            ENERGY.map(|e| e.0).to_vec(),
            REWARD_TERMS.map(|e| e.0).to_vec(),
            SAFETY_EVENTS.map(|e| e.0).to_vec(),
        ] {
            let mut sorted = names.clone();
            sorted.sort_unstable();
            sorted.dedup();
            assert_eq!(sorted.len(), names.len(), "{names:?}");
        }
    }
}
