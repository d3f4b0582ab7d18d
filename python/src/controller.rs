//! `valveless._core.Controller`: a controller of `valveless-controllers` wired to a [`PyTask`],
//! so that a user can run any controller of the leaderboard in a gymnasium loop.
//!
//! Like an installed controller it reads the sensors, not the learning agent's observation: at
//! each `act` it takes the task's current measurement, reference and reference preview at full
//! precision and the task's control period, exactly what `valveless bench` feeds it
//! (`benchmarks/src/runner.rs`), and answers with a [`PyCommand`], which the task applies as is
//! (valves included). So a controller stepped from Python gives bitwise the commands and the
//! episode that the benchmark ranks.

use std::panic::{AssertUnwindSafe, catch_unwind};

use pyo3::prelude::*;
use pyo3::types::PyDict;
use valveless_controllers::{Controller, make};

use crate::errors::{ControllerError, ControllerFailure, controller_to_py, guard_py, panic_message};
use crate::task::{PyCommand, PyTask};

/// Names of the registered controllers (compose them with `+`; learned policies are
/// `policy:<dir>`).
#[pyfunction]
pub fn controller_names() -> Vec<&'static str> {
    valveless_controllers::controller_names().to_vec()
}

/// A controller reading the sensors of one task.
#[pyclass(module = "valveless._core", name = "Controller")]
pub struct PyController {
    /// Behind a mutex because a pyclass must be `Sync` and controllers are only `Send`.
    controller: std::sync::Mutex<Box<dyn Controller>>,
    task: Py<PyTask>,
}

impl PyController {
    /// The controller (a poisoned lock only means an earlier call panicked; its state is still
    /// the controller's own).
    fn controller(&self) -> std::sync::MutexGuard<'_, Box<dyn Controller>> {
        self.controller
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

#[pymethods]
impl PyController {
    /// The controller `spec` (e.g. `"adaptive+vl"`, `"policy:policies/ppo-vl"`) for `task`'s
    /// nominal plant; `config` is its configuration as a JSON object string. Every error is a
    /// `ControllerError` naming the controller (and the field and value).
    #[new]
    #[pyo3(signature = (spec, task, config = None))]
    fn new(spec: &str, task: Bound<'_, PyTask>, config: Option<&str>) -> PyResult<Self> {
        guard_py(|| {
            let config: serde_json::Value = match config {
                None => serde_json::Value::Null,
                Some(text) => serde_json::from_str(text).map_err(|e| {
                    ControllerError::new_err(format!("controller `{spec}`: configuration is not JSON: {e}"))
                })?,
            };
            if !(config.is_null() || config.is_object()) {
                return Err(ControllerError::new_err(format!(
                    "controller `{spec}`: configuration must be a JSON object of its fields, got {config}"
                )));
            }
            let prior = task.borrow().inner().env().episode().nominal;
            let controller = make(spec, &prior, &config).map_err(controller_to_py)?;
            Ok(Self {
                controller: std::sync::Mutex::new(controller),
                task: task.unbind(),
            })
        })
    }

    /// Forgets all internal state (filters, estimates).
    fn reset(&mut self) {
        self.controller().reset();
    }

    /// The command for the task's current period, from its sensors and reference; a
    /// `ControllerFailure` if the controller panics or answers a non-finite command.
    fn act(&self, py: Python<'_>) -> PyResult<PyCommand> {
        let task = self.task.borrow(py);
        let env = task.inner().env();
        let o = env.observation();
        let mut controller = self.controller();
        let preview = env.reference_preview(controller.preview_periods());
        let command = catch_unwind(AssertUnwindSafe(|| {
            controller.update_with_preview(&o.measurement, &o.reference, preview, env.period_s())
        }))
        .map_err(|payload| {
            ControllerFailure::new_err(format!(
                "controller `{}` failed in period {}: {}",
                controller.name(),
                o.period,
                panic_message(payload.as_ref())
            ))
        })?;
        for (field, value) in [
            ("pump_current_ma", command.pump_current_ma),
            ("valve_a", command.valve_a),
            ("valve_b", command.valve_b),
        ] {
            if !value.is_finite() {
                return Err(ControllerFailure::new_err(format!(
                    "controller `{}` answered {field} = {value} in period {}: commands must be finite",
                    controller.name(),
                    o.period
                )));
            }
        }
        Ok(PyCommand(command))
    }

    /// The registered name, e.g. `"adaptive+vl"`.
    #[getter]
    fn name(&self) -> String {
        self.controller().name()
    }

    /// The configuration as a JSON string.
    #[getter]
    fn config(&self) -> String {
        self.controller().config().to_string()
    }

    /// The internal terms of the last update (estimates, filter states, dead-zone state).
    fn diagnostics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let mut out = Vec::new();
        self.controller().diagnostics(&mut out);
        let d = PyDict::new(py);
        for (name, value) in out {
            d.set_item(name, value)?;
        }
        Ok(d)
    }
}
