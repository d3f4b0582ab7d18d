//! The `info` of a step as data: one table of named getters on a [`Task`], turned into a dict of
//! Python scalars for one environment or a dict of numpy arrays (one entry per environment, in
//! gymnasium's vector format) for a batch. Both come from the same table, so a vector
//! environment's infos equal the single environment's key by key.
//!
//! Layout (SI units in the names):
//! - top level: `time_s`, the true plant state (`position_m`, `velocity_m_per_s`,
//!   `pressure_a_pa`, `pressure_b_pa`, `displacement_fraction`, `shuttle_spool`,
//!   `valve_opening_a`, `valve_opening_b`, `shaft_speed_rpm`), the reference
//!   (`reference_position_m`, `reference_velocity_m_per_s`) and `episode_seed`;
//! - `energy`: the episode's energy account so far [J] (`EnergyAccount`);
//! - `reward_terms`: the weighted cost terms of the last step (reward = −their sum);
//! - `safety_events`: which safety events happened during the last step.

use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyString};
use valveless_env::task::Task;

type Number = fn(&Task) -> f64;
type Flag = fn(&Task) -> bool;

/// Top-level float entries.
const STATE: &[(&str, Number)] = &[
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

/// `energy` entries [J].
const ENERGY: &[(&str, Number)] = &[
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

/// `reward_terms` entries (weighted costs).
const REWARD_TERMS: &[(&str, Number)] = &[
    ("tracking", |t| t.reward_terms().tracking),
    ("effort", |t| t.reward_terms().effort),
    ("rate", |t| t.reward_terms().rate),
    ("oscillation", |t| t.reward_terms().oscillation),
    ("energy", |t| t.reward_terms().energy),
    ("safety", |t| t.reward_terms().safety),
];

/// `safety_events` entries.
const SAFETY_EVENTS: &[(&str, Flag)] = &[
    ("end_stop", |t| t.events().end_stop),
    ("relief", |t| t.events().relief),
    ("cavitation", |t| t.events().cavitation),
];

/// The dict keys as Python strings, made once (building a key per entry and step would cost
/// more than the value).
struct Keys {
    state: Vec<Py<PyString>>,
    energy: Vec<Py<PyString>>,
    reward_terms: Vec<Py<PyString>>,
    safety_events: Vec<Py<PyString>>,
    /// `_`-prefixed mask keys, in the same order.
    masks: [Vec<Py<PyString>>; 4],
    /// `episode_seed`, `energy`, `reward_terms`, `safety_events` and their masks.
    groups: [Py<PyString>; 4],
    group_masks: [Py<PyString>; 4],
}

static KEYS: PyOnceLock<Keys> = PyOnceLock::new();

fn keys(py: Python<'_>) -> &Keys {
    KEYS.get_or_init(py, || {
        let names = |entries: &[&str]| -> Vec<Py<PyString>> {
            entries.iter().map(|n| PyString::intern(py, n).unbind()).collect()
        };
        let masks = |entries: &[&str]| -> Vec<Py<PyString>> {
            entries
                .iter()
                .map(|n| PyString::intern(py, &format!("_{n}")).unbind())
                .collect()
        };
        let state: Vec<&str> = STATE.iter().map(|e| e.0).collect();
        let energy: Vec<&str> = ENERGY.iter().map(|e| e.0).collect();
        let reward_terms: Vec<&str> = REWARD_TERMS.iter().map(|e| e.0).collect();
        let safety_events: Vec<&str> = SAFETY_EVENTS.iter().map(|e| e.0).collect();
        let groups = ["episode_seed", "energy", "reward_terms", "safety_events"];
        Keys {
            state: names(&state),
            energy: names(&energy),
            reward_terms: names(&reward_terms),
            safety_events: names(&safety_events),
            masks: [
                masks(&state),
                masks(&energy),
                masks(&reward_terms),
                masks(&safety_events),
            ],
            groups: groups.map(|g| PyString::intern(py, g).unbind()),
            group_masks: groups.map(|g| PyString::intern(py, &format!("_{g}")).unbind()),
        }
    })
}

/// The info of one task as a dict of Python floats, bools and ints.
pub fn single<'py>(py: Python<'py>, task: &Task) -> PyResult<Bound<'py, PyDict>> {
    let k = keys(py);
    let numbers = |entries: &[(&str, Number)], keys: &[Py<PyString>]| -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for ((_, get), key) in entries.iter().zip(keys) {
            d.set_item(key.bind(py), get(task))?;
        }
        Ok(d)
    };
    let info = numbers(STATE, &k.state)?;
    info.set_item(k.groups[0].bind(py), task.env().episode().seed)?;
    info.set_item(k.groups[1].bind(py), numbers(ENERGY, &k.energy)?)?;
    info.set_item(k.groups[2].bind(py), numbers(REWARD_TERMS, &k.reward_terms)?)?;
    let events = PyDict::new(py);
    for ((_, get), key) in SAFETY_EVENTS.iter().zip(&k.safety_events) {
        events.set_item(key.bind(py), get(task))?;
    }
    info.set_item(k.groups[3].bind(py), events)?;
    Ok(info)
}

/// The infos of a batch in gymnasium's vector format: every key maps to an array with one entry
/// per task and, with `masks`, is paired with a boolean array `_key` saying which environments
/// report it — all of them, so every key shares one read-only all-true mask.
pub fn batch<'py>(py: Python<'py>, tasks: &[Task], masks: bool) -> PyResult<Bound<'py, PyDict>> {
    let k = keys(py);
    let mask = if masks {
        let m = PyArray1::from_slice(py, &vec![true; tasks.len()]);
        m.call_method1("setflags", (false,))?;
        Some(m)
    } else {
        None
    };
    let add_mask = |d: &Bound<'py, PyDict>, key: &Py<PyString>| -> PyResult<()> {
        match &mask {
            Some(m) => d.set_item(key.bind(py), m),
            None => Ok(()),
        }
    };
    let mut values = Vec::with_capacity(tasks.len());
    let mut numbers = |d: &Bound<'py, PyDict>, entries: &[(&str, Number)], group: usize| -> PyResult<()> {
        let names = [&k.state, &k.energy, &k.reward_terms][group];
        for (((_, get), key), mask_key) in entries.iter().zip(names).zip(&k.masks[group]) {
            values.clear();
            values.extend(tasks.iter().map(get));
            d.set_item(key.bind(py), PyArray1::from_slice(py, &values))?;
            add_mask(d, mask_key)?;
        }
        Ok(())
    };
    let info = PyDict::new(py);
    numbers(&info, STATE, 0)?;
    let seeds: Vec<u64> = tasks.iter().map(|t| t.env().episode().seed).collect();
    info.set_item(k.groups[0].bind(py), PyArray1::from_slice(py, &seeds))?;
    add_mask(&info, &k.group_masks[0])?;
    for (group, entries) in [(1, ENERGY), (2, REWARD_TERMS)] {
        let d = PyDict::new(py);
        numbers(&d, entries, group)?;
        info.set_item(k.groups[group].bind(py), d)?;
        add_mask(&info, &k.group_masks[group])?;
    }
    let events = PyDict::new(py);
    for (((_, get), key), mask_key) in SAFETY_EVENTS.iter().zip(&k.safety_events).zip(&k.masks[3]) {
        let flags: Vec<bool> = tasks.iter().map(get).collect();
        events.set_item(key.bind(py), PyArray1::from_slice(py, &flags))?;
        add_mask(&events, mask_key)?;
    }
    info.set_item(k.groups[3].bind(py), events)?;
    add_mask(&info, &k.group_masks[3])?;
    Ok(info)
}
