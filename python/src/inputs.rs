//! Constructor inputs from Python: the scenario (a built-in name, a path to a `.toml` file, a
//! dict of the same content, or a scenario of a benchmark suite by name), an optional preset
//! replacing the scenario's plant, an optional control rate, and the task options as JSON.
//!
//! A replaced preset or rate is written into the scenario's TOML table, and the whole scenario
//! is read again (`Scenario::from_toml_str`), so every range the scenario checks against its
//! plant (initial position inside the stroke, a total mass above the platform mass, …) is
//! checked against the new preset too; the messages then name the origin as
//! `<file> with preset = "<name>"`.

use std::path::PathBuf;

use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use valveless_env::config;
use valveless_env::error::{EnvError, Result};
use valveless_env::scenario::Scenario;
use valveless_env::task::TaskConfig;

use crate::errors::{ConfigError, UnknownNameError, guard};
use valveless_bench::suite::Suite;

/// Where the scenario text comes from.
enum Source {
    /// A built-in scenario.
    Builtin(String),
    /// A scenario file.
    File(PathBuf),
    /// A dict, already converted to a TOML table.
    Table(toml::Table),
}

/// Reads the Python `scenario` argument (`None` = the built-in `randomized`).
fn source(py: Python<'_>, scenario: Option<&Bound<'_, PyAny>>) -> PyResult<Source> {
    let Some(scenario) = scenario.filter(|s| !s.is_none()) else {
        return Ok(Source::Builtin("randomized".to_owned()));
    };
    if let Ok(name) = scenario.cast::<PyString>() {
        let name = name.to_str()?;
        let looks_like_path = name.ends_with(".toml") || name.contains('/') || name.contains('\\');
        if Scenario::builtin_names().contains(&name) || !looks_like_path {
            // Not a path: a built-in name (an unknown one lists the built-ins).
            return Ok(Source::Builtin(name.to_owned()));
        }
        return Ok(Source::File(PathBuf::from(name)));
    }
    if let Ok(dict) = scenario.cast::<PyDict>() {
        return dict_to_table(py, dict).map(Source::Table);
    }
    if let Ok(path) = scenario.extract::<PathBuf>() {
        return Ok(Source::File(path));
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

/// The text and origin of a source.
fn text(source: &Source) -> Result<(String, String)> {
    match source {
        Source::Builtin(name) => {
            let text = Scenario::builtin_text(name)?;
            Ok((text.to_owned(), format!("built-in scenario `{name}`")))
        }
        Source::File(path) => {
            let text = std::fs::read_to_string(path).map_err(|source| EnvError::Io {
                path: path.display().to_string(),
                source,
            })?;
            Ok((text, path.display().to_string()))
        }
        Source::Table(table) => Ok((table.to_string(), "scenario dict".to_owned())),
    }
}

/// The scenario `name` of the benchmark suite `suite` (a built-in name or a suite file), exactly
/// as `valveless bench` runs it.
fn suite_scenario(suite: &str, name: Option<&Bound<'_, PyAny>>) -> PyResult<Scenario> {
    let Some(name) = name.filter(|s| !s.is_none()) else {
        return Err(PyTypeError::new_err(format!(
            "suite={suite:?} needs scenario=<name of one of its scenarios>"
        )));
    };
    let name: String = name.extract().map_err(|_| {
        PyTypeError::new_err("with suite=..., scenario must be the name of one of the suite's scenarios")
    })?;
    let suite = Suite::load(suite).map_err(|e| ConfigError::new_err(e.to_string()))?;
    match suite.scenario(&name) {
        Some(s) => Ok(s.scenario.clone()),
        None => Err(UnknownNameError::new_err(format!(
            "suite `{}` has no scenario `{name}` (known: {})",
            suite.info().name,
            suite
                .scenarios
                .iter()
                .map(|s| s.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ))),
    }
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
        if preset.is_some() || control_rate_hz.is_some() {
            return Err(ConfigError::new_err(format!(
                "a scenario of suite `{suite}` runs as the suite defines it: leave preset and control_rate_hz unset"
            )));
        }
        return suite_scenario(suite, scenario);
    }
    let source = source(py, scenario)?;
    guard(|| {
        if let Some(rate) = control_rate_hz
            && !(rate.is_finite() && rate > 0.0)
        {
            return Err(EnvError::InvalidValue {
                origin: "arguments".into(),
                field: "control_rate_hz".into(),
                value: rate.to_string(),
                reason: "must be finite and > 0".into(),
            });
        }
        if let Some(name) = preset {
            // An unknown name is an `UnknownName` listing the presets, not a scenario field error.
            config::preset(name)?;
        }
        match (&source, preset, control_rate_hz) {
            (Source::Builtin(name), None, None) => return Scenario::builtin(name),
            (Source::File(path), None, None) => return Scenario::from_file(path),
            _ => {}
        }
        let (text, mut origin) = text(&source)?;
        let mut table: toml::Table = match text.parse() {
            Ok(table) => table,
            // Let the scenario reader report the syntax error with its position.
            Err(_) => return Scenario::from_toml_str(&text, &origin),
        };
        if let Some(name) = preset {
            table.remove("preset_file");
            table.insert("preset".into(), toml::Value::String(name.to_owned()));
            origin = format!("{origin} with preset = \"{name}\"");
        }
        if let Some(rate) = control_rate_hz {
            table.insert("control_rate_hz".into(), toml::Value::Float(rate));
        }
        Scenario::from_toml_str(&table.to_string(), &origin)
    })
}

/// Reads the task options (`None` = defaults); unknown options are errors.
pub fn task_config(json: Option<&str>) -> PyResult<TaskConfig> {
    let config = match json {
        None => TaskConfig::default(),
        Some(text) => serde_json::from_str(text).map_err(|e| ConfigError::new_err(format!("task config: {e}")))?,
    };
    guard(|| config.validate())?;
    Ok(config)
}
