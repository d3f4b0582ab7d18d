//! The `info` of a step in Python: a [`StepInfo`] record (`valveless_env::info`, which names
//! and documents every entry) turned into a dict of Python scalars for one environment, or the
//! records of a batch into a dict of numpy arrays (one entry per environment, in gymnasium's
//! vector format). Both come from the same record and tables, so a vector environment's infos
//! equal the single environment's key by key.
//!
//! Layout: the [`STATE`] entries and `episode_seed` at the top level, and the sub-dicts
//! `energy` ([`ENERGY`]), `reward_terms` ([`REWARD_TERMS`]) and `safety_events`
//! ([`SAFETY_EVENTS`]).

use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyString};
use valveless_env::info::{ENERGY, REWARD_TERMS, SAFETY_EVENTS, STATE, StepInfo};

/// Keys of one group with their `_`-prefixed mask keys, made once as Python strings (building a
/// key per entry and step would cost more than the value).
struct Names {
    keys: Vec<Py<PyString>>,
    masks: Vec<Py<PyString>>,
}

impl Names {
    fn new(py: Python<'_>, names: impl IntoIterator<Item = &'static str>) -> Self {
        let (keys, masks) = names
            .into_iter()
            .map(|n| {
                (
                    PyString::intern(py, n).unbind(),
                    PyString::intern(py, &format!("_{n}")).unbind(),
                )
            })
            .unzip();
        Self { keys, masks }
    }
}

/// The numbers of one group in a record.
type Numbers = fn(&StepInfo) -> &[f64];

struct Keys {
    state: Names,
    energy: Names,
    reward_terms: Names,
    safety_events: Names,
    /// `episode_seed`, `energy`, `reward_terms`, `safety_events`.
    groups: Names,
}

static KEYS: PyOnceLock<Keys> = PyOnceLock::new();

fn keys(py: Python<'_>) -> &Keys {
    KEYS.get_or_init(py, || Keys {
        state: Names::new(py, STATE.map(|e| e.0)),
        energy: Names::new(py, ENERGY.map(|e| e.0)),
        reward_terms: Names::new(py, REWARD_TERMS.map(|e| e.0)),
        safety_events: Names::new(py, SAFETY_EVENTS.map(|e| e.0)),
        groups: Names::new(py, ["episode_seed", "energy", "reward_terms", "safety_events"]),
    })
}

/// The info of one environment as a dict of Python floats, bools and ints.
pub fn single<'py>(py: Python<'py>, info: &StepInfo) -> PyResult<Bound<'py, PyDict>> {
    let k = keys(py);
    let group = |names: &Names, values: &[f64]| -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (key, value) in names.keys.iter().zip(values) {
            d.set_item(key.bind(py), value)?;
        }
        Ok(d)
    };
    let top = group(&k.state, &info.state)?;
    let g = &k.groups.keys;
    top.set_item(g[0].bind(py), info.episode_seed)?;
    top.set_item(g[1].bind(py), group(&k.energy, &info.energy)?)?;
    top.set_item(g[2].bind(py), group(&k.reward_terms, &info.reward_terms)?)?;
    let events = PyDict::new(py);
    for (key, value) in k.safety_events.keys.iter().zip(info.safety_events) {
        events.set_item(key.bind(py), value)?;
    }
    top.set_item(g[3].bind(py), events)?;
    Ok(top)
}

/// The dicts of a batch's infos with every key in place (values `None`) and, with masks, every
/// `_key` mask set: copying a dict of fixed keys costs less than building it, and the all-true
/// mask (read-only) is shared by every step of the batch.
pub struct BatchTemplate {
    top: Py<PyDict>,
    energy: Py<PyDict>,
    reward_terms: Py<PyDict>,
    safety_events: Py<PyDict>,
}

impl BatchTemplate {
    /// The template of a batch of `num_envs` environments, with or without the masks.
    pub fn new(py: Python<'_>, num_envs: usize, masks: bool) -> PyResult<Self> {
        let k = keys(py);
        let mask = PyArray1::from_vec(py, vec![true; num_envs]);
        mask.call_method1("setflags", (false,))?;
        let dict = |names: &Names| -> PyResult<Bound<'_, PyDict>> {
            let d = PyDict::new(py);
            for (key, mask_key) in names.keys.iter().zip(&names.masks) {
                d.set_item(key.bind(py), py.None())?;
                if masks {
                    d.set_item(mask_key.bind(py), &mask)?;
                }
            }
            Ok(d)
        };
        let top = dict(&k.state)?;
        top.update(dict(&k.groups)?.as_mapping())?;
        Ok(Self {
            top: top.unbind(),
            energy: dict(&k.energy)?.unbind(),
            reward_terms: dict(&k.reward_terms)?.unbind(),
            safety_events: dict(&k.safety_events)?.unbind(),
        })
    }
}

/// The infos of a batch in gymnasium's vector format: every key maps to an array with one entry
/// per environment, paired (if `template` has masks) with a boolean array `_key` saying which
/// environments report it — all of them, so every key shares one read-only all-true mask.
pub fn batch<'py>(py: Python<'py>, infos: &[StepInfo], template: &BatchTemplate) -> PyResult<Bound<'py, PyDict>> {
    let k = keys(py);
    let mut column = Vec::with_capacity(infos.len());
    // Sets each entry of `names` to the array of its values over the batch.
    let mut fill = |d: &Bound<'py, PyDict>, names: &Names, get: Numbers| -> PyResult<()> {
        for (i, key) in names.keys.iter().enumerate() {
            column.clear();
            column.extend(infos.iter().map(|info| get(info)[i]));
            d.set_item(key.bind(py), PyArray1::from_slice(py, &column))?;
        }
        Ok(())
    };
    let top = template.top.bind(py).copy()?;
    fill(&top, &k.state, |info| &info.state)?;
    let g = &k.groups.keys;
    let seeds: Vec<u64> = infos.iter().map(|info| info.episode_seed).collect();
    top.set_item(g[0].bind(py), PyArray1::from_vec(py, seeds))?;
    let groups: [(&Py<PyDict>, &Names, Numbers); 2] = [
        (&template.energy, &k.energy, |info| &info.energy),
        (&template.reward_terms, &k.reward_terms, |info| &info.reward_terms),
    ];
    for ((template, names, get), key) in groups.into_iter().zip(&g[1..]) {
        let d = template.bind(py).copy()?;
        fill(&d, names, get)?;
        top.set_item(key.bind(py), d)?;
    }
    let events = template.safety_events.bind(py).copy()?;
    for (i, key) in k.safety_events.keys.iter().enumerate() {
        let flags: Vec<bool> = infos.iter().map(|info| info.safety_events[i]).collect();
        events.set_item(key.bind(py), PyArray1::from_vec(py, flags))?;
    }
    top.set_item(g[3].bind(py), events)?;
    Ok(top)
}
