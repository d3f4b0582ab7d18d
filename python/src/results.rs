//! The benchmark's sweep pieces for Python (DESIGN §6, §9): the cells of a suite one at a time,
//! and the results file (`valveless.results/2`) assembled from runs that ran anywhere, so a
//! sweep spread over a cluster writes what `valveless bench` writes.
//!
//! - [`bench_cells`]: (controller, scenario, seed) cells of a suite, each run by
//!   [`valveless_bench::bench::run_one`], the function `valveless bench` calls per cell;
//! - [`bench_results`]: the runs of every cell, checked (each cell exactly once) and put in the
//!   benchmark's order, ranked by [`valveless_bench::bench::rank`]; the header (suite, seeds,
//!   presets, tool version) comes from [`valveless_bench::bench::run_suite`] itself, run on no
//!   controllers;
//! - [`bench_suite`]: the whole suite on this machine's threads (`run_suite`), for the sweep
//!   without a cluster;
//! - [`suite_info`], [`parse_seeds`], [`resolve_controllers`], [`seed_overlap_warnings`],
//!   [`leaderboard_markdown`]: the command line's parsing, checks and tables.
//!
//! A suite file can travel as text (`suite_text`): it is parsed as if read from its path
//! `suite` (the origin written into results, and the folder its relative scenario files
//! resolve against), so a worker without the file runs the same suite.
//!
//! Runs come back from Python as dicts; they are read into [`RunResult`] value by value (a
//! Python float is an `f64`), never through decimal text, so every number of a run that crossed
//! a cluster is bit for bit the number the cell computed.

use std::collections::HashMap;
use std::path::Path;

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde_json::Value;
use valveless_bench::bench::{self, Results, RunResult};
use valveless_bench::suite::Suite;

use crate::errors::{ConfigError, guard_py};
use crate::layout;

/// The suite `suite` (a built-in name or a suite file), or `suite_text` parsed as the file at
/// path `suite`.
fn load_suite(suite: &str, suite_text: Option<&str>) -> PyResult<Suite> {
    let loaded = match suite_text {
        Some(text) => Suite::parse(text, suite, Path::new(suite).parent()),
        None => Suite::load(suite),
    };
    loaded.map_err(|e| ConfigError::new_err(e.to_string()))
}

/// The suite's name, version, origin, whether it is built in (else a file), and its scenario
/// names (in the order of its results).
#[pyfunction]
#[pyo3(signature = (suite, *, suite_text=None))]
pub fn suite_info<'py>(py: Python<'py>, suite: &str, suite_text: Option<&str>) -> PyResult<Bound<'py, PyDict>> {
    let suite = load_suite(suite, suite_text)?;
    let out = PyDict::new(py);
    out.set_item("name", &suite.name)?;
    out.set_item("version", &suite.version)?;
    out.set_item("origin", &suite.origin)?;
    out.set_item(
        "builtin",
        suite_text.is_none() && Suite::builtin_names().contains(&suite.origin.as_str()),
    )?;
    let names: Vec<&str> = suite.scenarios.iter().map(|s| s.name.as_str()).collect();
    out.set_item("scenarios", names)?;
    Ok(out)
}

/// The seeds of `--seeds` as `valveless bench` reads them: a count `5`, an inclusive range
/// `101..105` or a list `1,7,9`. `ValueError` names the offending part and the rule.
#[pyfunction]
pub fn parse_seeds(text: &str) -> PyResult<Vec<u64>> {
    bench::parse_seeds(text).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// The controllers of a comma-separated list, `all` expanded, each built once for the testbed
/// prior (`ValueError` for an unknown name or an unreadable policy export).
#[pyfunction]
pub fn resolve_controllers(controllers: &str) -> PyResult<Vec<String>> {
    bench::resolve_controllers(controllers).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// Warnings for learned policies ranked on seeds they trained or were selected on.
#[pyfunction]
pub fn seed_overlap_warnings(controllers: Vec<String>, seeds: Vec<u64>) -> Vec<String> {
    bench::seed_overlap_warnings(&controllers, &seeds)
}

/// Runs cells of `suite` one after the other, each `(controller, scenario, seed)` as
/// `valveless bench` runs it (a controller on the suite's scenario of that name for that episode
/// seed), and returns their entries of a results file in the same order; a run that fails is a
/// result (`failed`, `failure`), not an exception. The suite is read once for all of them.
/// `config` (a JSON object, as `valveless.controllers.make` takes it) replaces the controllers'
/// default configuration, for tuning gains; such a run keeps its controller's name. The GIL is
/// released while they run.
#[pyfunction]
#[pyo3(signature = (suite, cells, *, suite_text=None, config=None))]
pub fn bench_cells<'py>(
    py: Python<'py>,
    suite: &str,
    cells: Vec<(String, String, u64)>,
    suite_text: Option<&str>,
    config: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let suite = load_suite(suite, suite_text)?;
    let config = match config.filter(|c| !c.is_none()) {
        Some(c) => from_python(c, "config")?,
        None => Value::Null,
    };
    let prior = valveless_env::config::preset("testbed").map_err(crate::errors::to_py)?;
    let mut jobs = Vec::with_capacity(cells.len());
    for (i, (controller, scenario, seed)) in cells.iter().enumerate() {
        let Some(index) = suite.scenarios.iter().position(|s| &s.name == scenario) else {
            let known: Vec<&str> = suite.scenarios.iter().map(|s| s.name.as_str()).collect();
            return Err(PyValueError::new_err(format!(
                "cells[{i}]: scenario {scenario:?}: suite `{}` has no such scenario (known: {})",
                suite.name,
                known.join(", ")
            )));
        };
        // The benchmark checks every controller up front; so does this (a bad spec,
        // configuration or policy directory is an error, not a failed run).
        if !jobs.iter().any(|&(c, _, _)| c == controller.as_str()) {
            valveless_controllers::make(controller, &prior, &config).map_err(crate::errors::controller_to_py)?;
        }
        jobs.push((controller.as_str(), index, *seed));
    }
    let results = guard_py(|| {
        Ok(py.detach(|| {
            jobs.iter()
                .map(|&(controller, index, seed)| {
                    if config.is_null() {
                        bench::run_one(&suite, controller, index, seed)
                    } else {
                        run_configured(&suite, controller, index, seed, &config)
                    }
                })
                .collect::<Vec<_>>()
        }))
    })?;
    layout::to_python(py, &results)
}

/// One cell of `suite` with a controller configuration ([`bench::run_scenario_with`]).
fn run_configured(suite: &Suite, controller: &str, index: usize, seed: u64, config: &Value) -> RunResult {
    let s = &suite.scenarios[index];
    bench::run_scenario_with(&s.name, &s.scenario, controller, config, seed).0
}

/// Runs every cell of `suite` on this machine's threads (`valveless bench`'s `run_suite`, the
/// GIL released) and returns the results file's text, as `valveless bench --json` writes it.
#[pyfunction]
#[pyo3(signature = (suite, controllers, seeds, *, suite_text=None))]
pub fn bench_suite(
    py: Python<'_>,
    suite: &str,
    controllers: Vec<String>,
    seeds: Vec<u64>,
    suite_text: Option<&str>,
) -> PyResult<String> {
    let suite = load_suite(suite, suite_text)?;
    let results = guard_py(|| Ok(py.detach(|| bench::run_suite(&suite, &controllers, &seeds, &|_, _| {}))))?;
    Ok(pretty_json(&results))
}

/// The results file (`valveless.results/2`) of a sweep whose cells ran elsewhere: `runs` holds
/// one result of [`bench_cells`] per (controller, scenario, seed) of `controllers` × the suite's
/// scenarios × `seeds`, in any order. They are put in the order `valveless bench` writes and
/// ranked by its ranking; `wall_time_s` is the sweep's. A cell missing, given twice or not part
/// of the sweep is a `ValueError` naming it. Returns the file's text.
#[pyfunction]
#[pyo3(signature = (suite, controllers, seeds, runs, wall_time_s, *, suite_text=None))]
pub fn bench_results(
    suite: &str,
    controllers: Vec<String>,
    seeds: Vec<u64>,
    runs: &Bound<'_, PyAny>,
    wall_time_s: f64,
    suite_text: Option<&str>,
) -> PyResult<String> {
    let suite = load_suite(suite, suite_text)?;
    let mut by_cell: HashMap<(String, String, u64), RunResult> = HashMap::new();
    for (i, item) in runs.try_iter()?.enumerate() {
        let value = from_python(&item?, &format!("runs[{i}]"))?;
        let run: RunResult = serde_json::from_value(value)
            .map_err(|e| PyValueError::new_err(format!("runs[{i}]: not a run of the benchmark: {e}")))?;
        let twice = format!(
            "runs[{i}]: cell ({}, {}, seed {}) given twice",
            run.controller, run.scenario, run.seed
        );
        if by_cell
            .insert((run.controller.clone(), run.scenario.clone(), run.seed), run)
            .is_some()
        {
            return Err(PyValueError::new_err(twice));
        }
    }
    // The header exactly as the benchmark writes it: run_suite on no controllers runs nothing.
    let mut results = bench::run_suite(&suite, &[], &seeds, &|_, _| {});
    for controller in &controllers {
        for s in &suite.scenarios {
            for &seed in &seeds {
                let key = (controller.clone(), s.name.clone(), seed);
                let run = by_cell.remove(&key).ok_or_else(|| {
                    PyValueError::new_err(format!("runs: cell ({controller}, {}, seed {seed}) is missing", s.name))
                })?;
                results.runs.push(run);
            }
        }
    }
    if let Some((controller, scenario, seed)) = by_cell.into_keys().min() {
        return Err(PyValueError::new_err(format!(
            "runs: cell ({controller}, {scenario}, seed {seed}) is not part of the sweep"
        )));
    }
    results.leaderboard = bench::rank(&results.runs, &suite);
    results.wall_time_s = wall_time_s;
    Ok(pretty_json(&results))
}

/// The leaderboard of a results file's text as Markdown (`valveless leaderboard`'s table), and
/// with `scenarios` the per-scenario scores after it.
#[pyfunction]
#[pyo3(signature = (results, *, scenarios=false))]
pub fn leaderboard_markdown(results: &str, scenarios: bool) -> PyResult<String> {
    let results = Results::from_json_str(results, "results").map_err(|e| PyValueError::new_err(e.to_string()))?;
    let mut out = bench::leaderboard_markdown(&results.leaderboard);
    if scenarios {
        out += "\n";
        out += &bench::scenario_markdown(&results.leaderboard);
    }
    Ok(out)
}

/// Pretty JSON as `valveless bench --json` writes it.
fn pretty_json(value: &impl serde::Serialize) -> String {
    serde_json::to_string_pretty(value).unwrap_or_default()
}

/// A Python value of JSON content (dicts with string keys, lists, tuples, strings, ints,
/// floats, bools, None) as a JSON value, floats kept as the same `f64` (non-finite → null, as
/// serde_json writes them). `at` names the argument in errors.
fn from_python(value: &Bound<'_, PyAny>, at: &str) -> PyResult<Value> {
    if value.is_none() {
        return Ok(Value::Null);
    }
    if let Ok(b) = value.cast::<PyBool>() {
        return Ok(Value::Bool(b.is_true()));
    }
    if value.cast::<PyInt>().is_ok() {
        if let Ok(i) = value.extract::<i64>() {
            return Ok(Value::from(i));
        }
        if let Ok(u) = value.extract::<u64>() {
            return Ok(Value::from(u));
        }
        return Err(PyValueError::new_err(format!(
            "{at} = {value}: integer out of the 64-bit range"
        )));
    }
    if let Ok(f) = value.cast::<PyFloat>() {
        return Ok(serde_json::Number::from_f64(f.value()).map_or(Value::Null, Value::Number));
    }
    if let Ok(s) = value.cast::<PyString>() {
        return Ok(Value::String(s.to_str()?.to_owned()));
    }
    if let Ok(d) = value.cast::<PyDict>() {
        let mut map = serde_json::Map::new();
        for (k, v) in d.iter() {
            let key: String = k
                .extract()
                .map_err(|_| PyTypeError::new_err(format!("{at}: key {k} is not a string")))?;
            let inner = from_python(&v, &format!("{at}.{key}"))?;
            map.insert(key, inner);
        }
        return Ok(Value::Object(map));
    }
    if value.cast::<PyList>().is_ok() || value.cast::<PyTuple>().is_ok() {
        return value
            .try_iter()?
            .enumerate()
            .map(|(i, v)| from_python(&v?, &format!("{at}[{i}]")))
            .collect::<PyResult<Vec<_>>>()
            .map(Value::Array);
    }
    Err(PyTypeError::new_err(format!(
        "{at}: a {} is not JSON content (dict, list, str, int, float, bool, None)",
        value.get_type().name()?
    )))
}

/// Adds this module's functions to `_core`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(suite_info, m)?)?;
    m.add_function(wrap_pyfunction!(parse_seeds, m)?)?;
    m.add_function(wrap_pyfunction!(resolve_controllers, m)?)?;
    m.add_function(wrap_pyfunction!(seed_overlap_warnings, m)?)?;
    m.add_function(wrap_pyfunction!(bench_cells, m)?)?;
    m.add_function(wrap_pyfunction!(bench_suite, m)?)?;
    m.add_function(wrap_pyfunction!(bench_results, m)?)?;
    m.add_function(wrap_pyfunction!(leaderboard_markdown, m)?)?;
    Ok(())
}
