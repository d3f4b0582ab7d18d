//! Small conversions shared by the pyclasses: the observation layout as lists, and any
//! `Serialize` value (episode, task options) as plain Python dicts and lists through JSON.

use pyo3::prelude::*;
use serde::Serialize;
use valveless_env::task::ObservationField;

use crate::errors::ConfigError;

/// Observation entry names, in order.
pub fn names(fields: &[ObservationField]) -> Vec<String> {
    fields.iter().map(|f| f.name.clone()).collect()
}

/// SI unit of each observation entry.
pub fn units(fields: &[ObservationField]) -> Vec<String> {
    fields.iter().map(|f| f.unit.clone()).collect()
}

/// Lowest physically reachable normalized value of each entry (`(low − offset)/scale`).
pub fn lows(fields: &[ObservationField]) -> Vec<f64> {
    fields.iter().map(|f| (f.low - f.offset) / f.scale).collect()
}

/// Highest physically reachable normalized value of each entry.
pub fn highs(fields: &[ObservationField]) -> Vec<f64> {
    fields.iter().map(|f| (f.high - f.offset) / f.scale).collect()
}

/// `value` as Python dicts, lists, floats, ints, bools and strings (non-finite floats → None).
pub fn to_python<'py, T: Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    let text =
        serde_json::to_string(value).map_err(|e| ConfigError::new_err(format!("cannot convert to Python: {e}")))?;
    py.import("json")?.call_method1("loads", (text,))
}
