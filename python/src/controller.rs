//! `valveless._core.Controller`: a classical controller (`valveless-controllers`) acting on the
//! observations of a [`PyTask`] and answering with its actions, so that a user can run any
//! controller of the thesis in a gymnasium loop.
//!
//! The observation carries what the controllers need (see `valveless_env::task`): position,
//! reference and its velocity, both pressures and the shaft speed, normalized by the layout,
//! which this binding inverts. The reference acceleration is not observed and is taken as 0.
//! The command maps back to the task's action: the pump current as `i/i_max` (or, with
//! displacement actions, the displacement through the nominal dead zone), the valve openings
//! `w` as `2w − 1` when the task has valve actions (otherwise valve commands, e.g. of `vl`, are
//! dropped — use `valve_actions=True` for `…+vl`).

use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use valveless_controllers::{Controller, make};
use valveless_env::params::PlantParams;
use valveless_env::reference::Reference;
use valveless_env::sensors::Measurement;
use valveless_env::task::{ObservationField, PumpAction, TaskConfig};

use crate::errors::guard_py;
use crate::task::PyTask;

/// Names of the registered controllers (compose them with `+`).
#[pyfunction]
pub fn controller_names() -> Vec<&'static str> {
    valveless_controllers::controller_names().to_vec()
}

/// Where each needed quantity sits in the observation: (index, offset, scale).
#[derive(Clone, Copy, Debug)]
struct Slot {
    index: usize,
    offset: f64,
    scale: f64,
}

/// A classical controller on a task's observation layout.
#[pyclass(module = "valveless._core", name = "Controller")]
pub struct PyController {
    /// Behind a mutex because a pyclass must be `Sync` and controllers are only `Send`.
    controller: std::sync::Mutex<Box<dyn Controller>>,
    prior: PlantParams,
    config: TaskConfig,
    period_s: f64,
    slots: [Slot; 6],
    size: usize,
}

fn slot(fields: &[ObservationField], name: &str) -> PyResult<Slot> {
    fields
        .iter()
        .position(|f| f.name == name)
        .map(|index| Slot {
            index,
            offset: fields[index].offset,
            scale: fields[index].scale,
        })
        .ok_or_else(|| PyValueError::new_err(format!("the observation has no `{name}` entry")))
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
    /// The controller `spec` (e.g. `"adaptive+vl"`) for `task`'s nominal plant, control period
    /// and observation layout; `config` is its configuration as a JSON object string.
    #[new]
    #[pyo3(signature = (spec, task, config = None))]
    fn new(spec: &str, task: PyRef<'_, PyTask>, config: Option<&str>) -> PyResult<Self> {
        guard_py(|| {
            let config: serde_json::Value = match config {
                None => serde_json::Value::Null,
                Some(text) => serde_json::from_str(text)
                    .map_err(|e| PyValueError::new_err(format!("controller config is not JSON: {e}")))?,
            };
            let t = task.inner();
            let prior = t.env().episode().nominal;
            let controller = make(spec, &prior, &config).map_err(|e| PyValueError::new_err(e.to_string()))?;
            let fields = t.observation_fields();
            let slots = [
                slot(&fields, "position")?,
                slot(&fields, "reference")?,
                slot(&fields, "reference_velocity")?,
                slot(&fields, "pressure_a")?,
                slot(&fields, "pressure_b")?,
                slot(&fields, "shaft_speed")?,
            ];
            Ok(Self {
                controller: std::sync::Mutex::new(controller),
                prior,
                config: *t.config(),
                period_s: t.env().period_s(),
                slots,
                size: fields.len(),
            })
        })
    }

    /// Forgets all internal state (filters, estimates).
    fn reset(&mut self) {
        self.controller().reset();
    }

    /// The action for `observation` (float32, the task's layout).
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        observation: PyReadonlyArray1<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let obs = observation.as_slice()?;
        if obs.len() != self.size {
            return Err(PyValueError::new_err(format!(
                "observation has {} entries, the task's layout {}",
                obs.len(),
                self.size
            )));
        }
        if let Some(bad) = obs.iter().find(|v| !v.is_finite()) {
            return Err(PyValueError::new_err(format!("observation entry {bad} is not finite")));
        }
        let value = |s: Slot| f64::from(obs[s.index]) * s.scale + s.offset;
        let [position, reference, velocity, pa, pb, speed] = self.slots.map(value);
        let measurement = Measurement {
            time_s: 0.0,
            position_m: position,
            pressure_a_pa: pa,
            pressure_b_pa: pb,
            shaft_speed_rpm: speed,
        };
        let reference = Reference {
            position_m: reference,
            velocity_m_per_s: velocity,
            acceleration_m_per_s2: 0.0,
        };
        let period_s = self.period_s;
        let command = guard_py(|| Ok(self.controller().update(&measurement, &reference, period_s)))?;
        let pump = &self.prior.pump;
        let pump_action = match self.config.pump_action {
            PumpAction::Current => command.pump_current_ma / pump.max_current_ma,
            PumpAction::Displacement => self.prior.pump_dead_zone(command.pump_current_ma),
        };
        let mut action = vec![pump_action.clamp(-1.0, 1.0) as f32];
        if self.config.valve_actions {
            action.push((2.0 * command.valve_a - 1.0).clamp(-1.0, 1.0) as f32);
            action.push((2.0 * command.valve_b - 1.0).clamp(-1.0, 1.0) as f32);
        }
        Ok(PyArray1::from_vec(py, action))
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
