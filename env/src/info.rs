//! The `info` of a step (DESIGN §4) as plain numbers: a [`StepInfo`] record taken from a
//! [`Task`] after each step, with the names of its entries (SI units in the names).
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

use crate::task::Task;

/// A number of the record and how to read it from a task.
pub type Number = (&'static str, fn(&Task) -> f64);
/// A flag of the record and how to read it from a task.
pub type Flag = (&'static str, fn(&Task) -> bool);

/// Top-level numbers: time, true plant state, reference.
pub const STATE: [Number; 12] = [
    ("time_s", |t| t.env().plant().time_s()),
    ("position_m", |t| t.state().position_m),
    ("velocity_m_per_s", |t| t.state().velocity_m_per_s),
    ("pressure_a_pa", |t| t.state().pressure_a_pa),
    ("pressure_b_pa", |t| t.state().pressure_b_pa),
    ("displacement_fraction", |t| t.state().displacement_fraction),
    ("shuttle_spool", |t| t.state().shuttle_spool),
    ("valve_opening_a", |t| t.state().valve_opening_a),
    ("valve_opening_b", |t| t.state().valve_opening_b),
    ("shaft_speed_rpm", |t| t.env().plant().shaft_speed_rpm()),
    ("reference_position_m", |t| t.env().observation().reference.position_m),
    ("reference_velocity_m_per_s", |t| {
        t.env().observation().reference.velocity_m_per_s
    }),
];

/// `energy` numbers [J].
pub const ENERGY: [Number; 12] = [
    ("pump_delivered_j", |t| t.energy().pump_delivered_j),
    ("pump_regenerated_j", |t| t.energy().pump_regenerated_j),
    ("charge_supplied_j", |t| t.energy().charge_supplied_j),
    ("charge_returned_j", |t| t.energy().charge_returned_j),
    ("check_valve_loss_j", |t| t.energy().check_valve_loss_j),
    ("shuttle_valve_loss_j", |t| t.energy().shuttle_valve_loss_j),
    ("flow_control_loss_j", |t| t.energy().flow_control_loss_j),
    ("relief_loss_j", |t| t.energy().relief_loss_j),
    ("leakage_loss_j", |t| t.energy().leakage_loss_j),
    ("friction_loss_j", |t| t.energy().friction_loss_j),
    ("end_stop_loss_j", |t| t.energy().end_stop_loss_j),
    ("external_work_j", |t| t.energy().external_work_j),
];

/// `reward_terms` numbers (weighted costs).
pub const REWARD_TERMS: [Number; 6] = [
    ("tracking", |t| t.reward_terms().tracking),
    ("effort", |t| t.reward_terms().effort),
    ("rate", |t| t.reward_terms().rate),
    ("oscillation", |t| t.reward_terms().oscillation),
    ("energy", |t| t.reward_terms().energy),
    ("safety", |t| t.reward_terms().safety),
];

/// `safety_events` flags.
pub const SAFETY_EVENTS: [Flag; 3] = [
    ("end_stop", |t| t.events().end_stop),
    ("relief", |t| t.events().relief),
    ("cavitation", |t| t.events().cavitation),
];

/// The info of one task at one instant, entry k of each array named by entry k of the table of
/// the same name.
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
    /// The record of `task` as it is now.
    pub fn of(task: &Task) -> Self {
        Self {
            state: STATE.map(|(_, get)| get(task)),
            episode_seed: task.env().episode().seed,
            energy: ENERGY.map(|(_, get)| get(task)),
            reward_terms: REWARD_TERMS.map(|(_, get)| get(task)),
            safety_events: SAFETY_EVENTS.map(|(_, get)| get(task)),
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
        let named =
            |table: &[Number], values: &[f64], name: &str| values[table.iter().position(|(n, _)| *n == name).unwrap()];
        assert_eq!(named(&STATE, &info.state, "time_s"), task.env().plant().time_s());
        assert_eq!(named(&STATE, &info.state, "position_m"), task.state().position_m);
        assert_eq!(named(&STATE, &info.state, "pressure_b_pa"), task.state().pressure_b_pa);
        assert_eq!(
            named(&ENERGY, &info.energy, "pump_delivered_j"),
            task.energy().pump_delivered_j
        );
        assert!(task.energy().pump_delivered_j > 0.0, "a pumping step delivers energy");
        assert_eq!(
            named(&REWARD_TERMS, &info.reward_terms, "tracking"),
            task.reward_terms().tracking
        );
        assert_eq!(info.episode_seed, task.env().episode().seed);
        assert_eq!(
            info.safety_events,
            [task.events().end_stop, task.events().relief, task.events().cavitation]
        );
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
