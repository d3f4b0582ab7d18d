//! `valveless._core.bench_run`: one (scenario, controller, seed) run of the Rust benchmark, the
//! code `valveless bench` runs for each cell, with its result and its trace, for Python (the
//! training's evaluation, parity tests, distributed sweeps).

use numpy::PyArray1;
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use valveless_bench::BenchError;

use crate::errors::{ConfigError, UnknownNameError, controller_to_py, guard_py, to_py};
use crate::{inputs, layout};

/// Converts a [`BenchError`] into the Python exception of its kind, the message unchanged:
/// scenario and preset errors as [`to_py`] maps them, controller errors as
/// [`controller_to_py`], a name the suite does not have as `UnknownNameError`, an unreadable
/// file as `OSError`/`FileNotFoundError`, any other suite error as `ConfigError`, and a bad
/// controller list or seed list as `ValueError`.
pub fn bench_to_py(error: BenchError) -> PyErr {
    let message = error.to_string();
    match error {
        BenchError::Env(e) => to_py(e),
        BenchError::Controller(e) => controller_to_py(e),
        BenchError::NoSuchScenario { .. } => UnknownNameError::new_err(message),
        BenchError::Io { source, .. } => {
            let errno = source.raw_os_error().unwrap_or(0);
            if source.kind() == std::io::ErrorKind::NotFound {
                PyFileNotFoundError::new_err((errno, message))
            } else {
                PyOSError::new_err((errno, message))
            }
        }
        BenchError::NoControllers { .. } | BenchError::Seeds { .. } | BenchError::Threads { .. } => {
            PyValueError::new_err(message)
        }
        _ => ConfigError::new_err(message),
    }
}

/// Runs `controller` (any spec, `policy:<dir>` included) on `scenario` for episode `seed` as
/// the benchmark does; `scenario` is resolved like the environments' (a built-in name, a
/// scenario file, a dict, or with `suite` one of the suite's scenarios). Returns
/// `{"result": <the run's entry of a results file>, "trace": {column: float64 array}}` with the
/// trace columns `time_s`, `pump_current_ma`, `valve_a`, `valve_b`, `position_m`,
/// `reference_end_m`, `pressure_a_pa`, `pressure_b_pa`. The GIL is released while it runs.
#[pyfunction]
#[pyo3(signature = (scenario, controller, seed, *, suite=None))]
pub fn bench_run<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    controller: &str,
    seed: u64,
    suite: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let name = match scenario.extract::<String>() {
        Ok(name) => name,
        Err(_) => "scenario dict".to_owned(),
    };
    let resolved = inputs::scenario(py, Some(scenario), suite, None, None)?;
    // The benchmark checks every controller up front; so does this (a bad spec or policy
    // directory is an error, not a failed run).
    valveless_bench::bench::resolve_controllers(controller).map_err(bench_to_py)?;
    let (result, trace) =
        guard_py(|| Ok(py.detach(|| valveless_bench::bench::run_scenario(&name, &resolved, controller, seed))))?;
    let out = PyDict::new(py);
    out.set_item("result", layout::to_python(py, &result)?)?;
    let columns = PyDict::new(py);
    let rows = trace.as_ref().map_or(&[][..], |t| t.rows.as_slice());
    let column = |f: fn(&valveless_bench::trace::TraceRow) -> f64| PyArray1::from_iter(py, rows.iter().map(f));
    columns.set_item("time_s", column(|r| r.time_s))?;
    columns.set_item("pump_current_ma", column(|r| r.pump_current_ma))?;
    columns.set_item("valve_a", column(|r| r.valve_a))?;
    columns.set_item("valve_b", column(|r| r.valve_b))?;
    columns.set_item("position_m", column(|r| r.position_m))?;
    columns.set_item("reference_end_m", column(|r| r.reference_end_m))?;
    columns.set_item("pressure_a_pa", column(|r| r.pressure_a_pa))?;
    columns.set_item("pressure_b_pa", column(|r| r.pressure_b_pa))?;
    out.set_item("trace", columns)?;
    Ok(out)
}
