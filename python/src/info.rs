//! The `info` of a step in Python: a [`StepInfo`] record (`valveless_env::info`, which names
//! and documents every entry) turned into a dict of Python scalars for one environment, or the
//! records of a batch into a dict of numpy arrays (one entry per environment, in gymnasium's
//! vector format). Both come from the same record and tables, so a vector environment's infos
//! equal the single environment's key by key.
//!
//! Layout: the [`STATE`] entries and `episode_seed` at the top level, and the sub-dicts
//! `energy` ([`ENERGY`]), `reward_terms` ([`REWARD_TERMS`]) and `safety_events`
//! ([`SAFETY_EVENTS`]).

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyIterator, PyString};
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

/// The numbers of one group of a record.
type Numbers = fn(&StepInfo) -> &[f64];

/// The Python objects of a batch's infos before their values: the dicts, copied from a
/// [`BatchTemplate`], holding arrays that are rows of two tables (the numbers and the flags) and
/// the seeds. Making them needs only the batch size, so a vector step makes them while the
/// workers step ([`valveless_env::vector::VecTask::step_with`]) and fills them afterwards.
pub struct BatchFrame {
    dict: Py<PyDict>,
    /// [`STATE`], [`ENERGY`], [`REWARD_TERMS`] rows, one column per environment.
    numbers: Py<PyArray2<f64>>,
    /// [`SAFETY_EVENTS`] rows.
    flags: Py<PyArray2<bool>>,
    seeds: Py<PyArray1<u64>>,
}

impl BatchFrame {
    /// The frame of a batch of `num_envs` environments.
    pub fn new(py: Python<'_>, template: &BatchTemplate, num_envs: usize) -> PyResult<Self> {
        let k = keys(py);
        let rows = STATE.len() + ENERGY.len() + REWARD_TERMS.len();
        let numbers = PyArray2::<f64>::zeros(py, [rows, num_envs], false);
        let flags = PyArray2::<bool>::zeros(py, [SAFETY_EVENTS.len(), num_envs], false);
        let seeds = PyArray1::<u64>::zeros(py, num_envs, false);
        // Sets each key of `names` to the next row of `table` (iterating a 2-d array makes its
        // row views faster than indexing it row by row).
        let rows_of = |d: &Bound<'_, PyDict>, names: &Names, table: &mut Bound<'_, PyIterator>| {
            for key in &names.keys {
                let row = table
                    .next()
                    .ok_or_else(|| PyRuntimeError::new_err("info table has too few rows"))??;
                d.set_item(key.bind(py), row)?;
            }
            PyResult::Ok(())
        };
        let mut number_rows = numbers.try_iter()?;
        let top = template.top.bind(py).copy()?;
        rows_of(&top, &k.state, &mut number_rows)?;
        let g = &k.groups.keys;
        top.set_item(g[0].bind(py), &seeds)?;
        for (template, names, key) in [
            (&template.energy, &k.energy, &g[1]),
            (&template.reward_terms, &k.reward_terms, &g[2]),
        ] {
            let d = template.bind(py).copy()?;
            rows_of(&d, names, &mut number_rows)?;
            top.set_item(key.bind(py), d)?;
        }
        let events = template.safety_events.bind(py).copy()?;
        rows_of(&events, &k.safety_events, &mut flags.try_iter()?)?;
        top.set_item(g[3].bind(py), events)?;
        Ok(Self {
            dict: top.unbind(),
            numbers: numbers.unbind(),
            flags: flags.unbind(),
            seeds: seeds.unbind(),
        })
    }

    /// The infos with the values of `infos` (one record per environment, as many as the frame
    /// was made for).
    pub fn fill<'py>(self, py: Python<'py>, infos: &[StepInfo]) -> PyResult<Bound<'py, PyDict>> {
        let n = infos.len();
        let mut numbers = self.numbers.bind(py).try_readwrite()?;
        let mut flags = self.flags.bind(py).try_readwrite()?;
        let mut seeds = self.seeds.bind(py).try_readwrite()?;
        let unexpected = |_| PyRuntimeError::new_err("info arrays are not contiguous");
        let numbers = numbers.as_slice_mut().map_err(unexpected)?;
        let flags = flags.as_slice_mut().map_err(unexpected)?;
        let seeds = seeds.as_slice_mut().map_err(unexpected)?;
        if numbers.len() != n * (STATE.len() + ENERGY.len() + REWARD_TERMS.len()) || seeds.len() != n {
            return Err(PyRuntimeError::new_err("info frame made for another batch size"));
        }
        // Row by row: each row is written in order from records that stay in the L1 cache.
        let mut rows = numbers.chunks_exact_mut(n);
        let groups: [(usize, Numbers); 3] = [
            (STATE.len(), |info| &info.state),
            (ENERGY.len(), |info| &info.energy),
            (REWARD_TERMS.len(), |info| &info.reward_terms),
        ];
        for (len, values) in groups {
            for (j, row) in (0..len).zip(&mut rows) {
                for (slot, info) in row.iter_mut().zip(infos) {
                    *slot = values(info)[j];
                }
            }
        }
        for (j, row) in flags.chunks_exact_mut(n).enumerate() {
            for (slot, info) in row.iter_mut().zip(infos) {
                *slot = info.safety_events[j];
            }
        }
        for (slot, info) in seeds.iter_mut().zip(infos) {
            *slot = info.episode_seed;
        }
        Ok(self.dict.into_bound(py))
    }
}

/// The infos of a batch in gymnasium's vector format: every key maps to an array with one entry
/// per environment, paired (if `template` has masks) with a boolean array `_key` saying which
/// environments report it — all of them, so every key shares one read-only all-true mask.
pub fn batch<'py>(py: Python<'py>, infos: &[StepInfo], template: &BatchTemplate) -> PyResult<Bound<'py, PyDict>> {
    BatchFrame::new(py, template, infos.len())?.fill(py, infos)
}
