//! Constructor inputs from Python: the scenario (a built-in name, a path to a `.toml` file, a
//! dict of the same content, or a scenario of a benchmark suite by name), an optional preset
//! replacing the scenario's plant, an optional control rate, and the task options as JSON.
//!
//! The scenario is resolved as everywhere else: [`Scenario::resolve_source`] (a replaced preset
//! or rate is checked against the whole scenario, messages name the origin as `<file> with
//! preset = "<name>"`) and, with `suite`, [`Suite::scenario_as_defined`].

use std::path::PathBuf;

use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use valveless_env::scenario::{Scenario, ScenarioSource};
use valveless_env::task::TaskConfig;

use crate::bench::bench_to_py;
use crate::errors::{ConfigError, guard};
use valveless_bench::suite::Suite;

/// Reads the Python `scenario` argument (`None` = the built-in `randomized`).
fn source(py: Python<'_>, scenario: Option<&Bound<'_, PyAny>>) -> PyResult<ScenarioSource> {
    let Some(scenario) = scenario.filter(|s| !s.is_none()) else {
        return Ok(ScenarioSource::Builtin("randomized".to_owned()));
    };
    if let Ok(name) = scenario.cast::<PyString>() {
        return Ok(ScenarioSource::from_spec(name.to_str()?));
    }
    if let Ok(dict) = scenario.cast::<PyDict>() {
        return dict_to_table(py, dict).map(|table| ScenarioSource::Table {
            table,
            origin: "scenario dict".to_owned(),
        });
    }
    if let Ok(path) = scenario.extract::<PathBuf>() {
        return Ok(ScenarioSource::File(path));
    }
    Err(PyTypeError::new_err(format!(
        "scenario must be a built-in name, a path to a scenario .toml file or a dict, not {}",
        scenario.get_type().name()?
    )))
}

/// A dict of scenario content as a TOML table, through JSON.
fn dict_to_table(py: Python<'_>, dict: &Bound<'_, PyDict>) -> PyResult<toml::Table> {
    let text: String = py
        .import("json")?
        .call_method1("dumps", (dict,))
        .and_then(|t| t.extract())
        .map_err(|e| ConfigError::new_err(format!("scenario dict: not convertible to TOML: {e}")))?;
    let json: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| ConfigError::new_err(format!("scenario dict: not convertible to TOML: {e}")))?;
    let mut path = Vec::new();
    if let Some(at) = find_null(&json, &mut path) {
        return Err(ConfigError::new_err(format!(
            "scenario dict: field `{at}` is None, which TOML cannot represent: leave the key out"
        )));
    }
    toml::Table::try_from(json)
        .map_err(|e| ConfigError::new_err(format!("scenario dict: not convertible to TOML: {e}")))
}

/// The dotted path of the first `null` in `value`, if any.
fn find_null(value: &serde_json::Value, path: &mut Vec<String>) -> Option<String> {
    match value {
        serde_json::Value::Null => Some(path.join(".")),
        serde_json::Value::Object(map) => map.iter().find_map(|(k, v)| {
            path.push(k.clone());
            let found = find_null(v, path);
            path.pop();
            found
        }),
        serde_json::Value::Array(items) => items.iter().enumerate().find_map(|(i, v)| {
            let last = path.pop().unwrap_or_default();
            path.push(format!("{last}[{i}]"));
            let found = find_null(v, path);
            path.pop();
            path.push(last);
            found
        }),
        _ => None,
    }
}

/// The scenario `name` of the benchmark suite `suite` (a built-in name or a suite file), exactly
/// as `valveless bench` runs it.
fn suite_scenario(
    suite: &str,
    name: Option<&Bound<'_, PyAny>>,
    preset: Option<&str>,
    control_rate_hz: Option<f64>,
) -> PyResult<Scenario> {
    let Some(name) = name.filter(|s| !s.is_none()) else {
        return Err(PyTypeError::new_err(format!(
            "suite={suite:?} needs scenario=<name of one of its scenarios>"
        )));
    };
    let name: String = name.extract().map_err(|_| {
        PyTypeError::new_err("with suite=..., scenario must be the name of one of the suite's scenarios")
    })?;
    let suite = Suite::load(suite).map_err(bench_to_py)?;
    let s = suite
        .scenario_as_defined(&name, preset, control_rate_hz)
        .map_err(bench_to_py)?;
    Ok(s.scenario.clone())
}

/// Reads the scenario, with `preset` and `control_rate_hz` replacing the scenario's own; with
/// `suite`, `scenario` names one of the suite's scenarios, run as the suite defines it.
pub fn scenario(
    py: Python<'_>,
    scenario: Option<&Bound<'_, PyAny>>,
    suite: Option<&str>,
    preset: Option<&str>,
    control_rate_hz: Option<f64>,
) -> PyResult<Scenario> {
    if let Some(suite) = suite {
        return suite_scenario(suite, scenario, preset, control_rate_hz);
    }
    let source = source(py, scenario)?;
    guard(|| Scenario::resolve_source(&source, preset, control_rate_hz))
}

/// Reads the task options (`None` = defaults): a JSON object; unknown options are errors.
pub fn task_config(json: Option<&str>) -> PyResult<TaskConfig> {
    let config = match json {
        None => TaskConfig::default(),
        Some(text) => {
            let bad = |e: serde_json::Error| ConfigError::new_err(format!("task config: {e}"));
            let value: serde_json::Value = serde_json::from_str(text).map_err(bad)?;
            if !value.is_object() {
                // serde would read a JSON array as the fields in order.
                return Err(ConfigError::new_err(format!(
                    "task config: must be a JSON object of options, got {value}"
                )));
            }
            serde_json::from_value(value).map_err(bad)?
        }
    };
    guard(|| config.validate())?;
    Ok(config)
}
