//! # valveless-py
//!
//! The Python extension module `valveless._core`: thin bindings over `valveless-env` for the
//! gymnasium environments and the SB3 adapter of the `valveless` package (DESIGN §1, §4). The
//! Python shells build spaces, check arguments and cast dtypes; everything else happens here
//! or in the core crate.
//!
//! - [`task::PyTask`] (`_core.Task`): one environment — reset, observe, step, info, layout;
//! - [`vector::PyVecTask`] (`_core.VecTask`): a batch stepped in one call on its own threads with
//!   the GIL released, in gymnasium's next-step or same-step autoreset mode;
//! - [`controller::PyController`] (`_core.Controller`): any controller of the leaderboard wired
//!   to a task's sensors, answering with a [`task::PyCommand`] (`_core.Command`) that the task
//!   applies as is (DESIGN §3: the same trait as the benchmark and the deployed loop);
//! - [`bench::bench_run`] (`_core.bench_run`): one cell of the Rust benchmark, result and trace;
//! - [`errors`]: every `EnvError` and `ControllerError` variant as a specific Python exception,
//!   panics as `RuntimeError`;
//! - [`inputs`]: scenario (name, path or dict), preset, control rate and task options;
//! - [`info`]: the `info` dicts of one environment and of a batch, from one table.
//!
//! The typed interface is `python/valveless/_core.pyi`; it is tested from Python
//! (`tests/python`), since a Rust test harness for an extension module would need libpython.

pub mod bench;
pub mod controller;
pub mod errors;
pub mod info;
pub mod inputs;
pub mod layout;
pub mod results;
pub mod task;
pub mod vector;

use pyo3::prelude::*;
use valveless_env::{config, scenario::Scenario};

/// Names of the built-in plant presets.
#[pyfunction]
fn preset_names() -> Vec<&'static str> {
    config::preset_names().to_vec()
}

/// Names of the built-in scenarios.
#[pyfunction]
fn scenario_names() -> Vec<&'static str> {
    Scenario::builtin_names().to_vec()
}

/// The TOML text of a built-in scenario (a starting point for one's own file or dict).
#[pyfunction]
fn scenario_text(name: &str) -> PyResult<&'static str> {
    errors::guard(|| Scenario::builtin_text(name))
}

/// The TOML text of a built-in preset (every value with its unit and source).
#[pyfunction]
fn preset_text(name: &str) -> PyResult<&'static str> {
    errors::guard(|| config::preset_text(name))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("PARALLEL_MIN_BATCH", valveless_env::vector::PARALLEL_MIN_BATCH)?;
    m.add("MAX_PREVIEW_STEPS", valveless_env::task::MAX_PREVIEW_STEPS)?;
    m.add("MAX_HISTORY", valveless_env::observation::MAX_HISTORY)?;
    m.add("MAX_CONTROL_RATE_HZ", valveless_env::scenario::MAX_CONTROL_RATE_HZ)?;
    m.add("MAX_EPISODE_PERIODS", valveless_env::scenario::MAX_EPISODE_PERIODS)?;
    m.add("MIN_CONTROL_RATE_HZ", valveless_env::scenario::MIN_CONTROL_RATE_HZ)?;
    m.add(
        "DEFAULT_REWARD_WEIGHTS",
        layout::to_python(py, &valveless_env::task::RewardWeights::default())?,
    )?;
    m.add("MAX_NUM_ENVS", vector::MAX_NUM_ENVS)?;
    m.add("MAX_BATCH_PERIODS", vector::MAX_BATCH_PERIODS)?;
    m.add("MAX_NUM_THREADS", vector::MAX_NUM_THREADS)?;
    m.add("OBSERVATION_LAYOUT_VERSION", valveless_env::observation::LAYOUT_VERSION)?;
    m.add_class::<task::PyTask>()?;
    m.add_class::<vector::PyVecTask>()?;
    m.add_class::<controller::PyController>()?;
    m.add_class::<task::PyCommand>()?;
    m.add_function(wrap_pyfunction!(controller::controller_names, m)?)?;
    m.add_function(wrap_pyfunction!(bench::bench_run, m)?)?;
    results::register(m)?;
    m.add("ConfigError", py.get_type::<errors::ConfigError>())?;
    m.add("UnknownNameError", py.get_type::<errors::UnknownNameError>())?;
    m.add("InvalidInputError", py.get_type::<errors::InvalidInputError>())?;
    m.add("ResetNeeded", py.get_type::<errors::ResetNeeded>())?;
    m.add("ControllerError", py.get_type::<errors::ControllerError>())?;
    m.add("ControllerFailure", py.get_type::<errors::ControllerFailure>())?;
    m.add_function(wrap_pyfunction!(preset_names, m)?)?;
    m.add_function(wrap_pyfunction!(scenario_names, m)?)?;
    m.add_function(wrap_pyfunction!(scenario_text, m)?)?;
    m.add_function(wrap_pyfunction!(preset_text, m)?)?;
    Ok(())
}
