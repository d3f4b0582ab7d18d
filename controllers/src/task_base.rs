//! The thesis' controllers as the base a task runs beside a policy
//! ([`valveless_env::base`]): the `vl` loop on the valves, or the base of a residual policy.
//! Built by [`base_factory`] through the registry, so a task's base is the very controller that
//! `policy:<dir>` runs beside the network in the benchmark and the deployed loop.

use crate::{Command, Controller, Measurement, PlantParams, Reference, make};
use valveless_env::base::BaseController;

/// A registered controller as a task's base. The mutex only makes it `Sync` (a task lives in a
/// Python object): every call holds `&mut self`, so it is never locked.
struct TaskBase {
    spec: String,
    preview_periods: usize,
    controller: std::sync::Mutex<Box<dyn Controller>>,
}

impl std::fmt::Debug for TaskBase {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TaskBase")
            .field("spec", &self.spec)
            .finish_non_exhaustive()
    }
}

impl TaskBase {
    fn controller(&mut self) -> &mut Box<dyn Controller> {
        self.controller
            .get_mut()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

impl BaseController for TaskBase {
    fn reset(&mut self) {
        self.controller().reset();
    }

    fn preview_periods(&self) -> usize {
        self.preview_periods
    }

    fn command(
        &mut self,
        measurement: &Measurement,
        reference: &Reference,
        preview: &[Reference],
        dt_s: f64,
    ) -> Command {
        self.controller()
            .update_with_preview(measurement, reference, preview, dt_s)
    }
}

/// Builds the classical controller `spec` (e.g. `"vl"`, `"hybrid+vl"`) with its default
/// configuration for the nominal plant `prior`, as a task's base
/// ([`valveless_env::base::BaseFactory`]).
pub fn base_factory(spec: &str, prior: &PlantParams) -> Result<Box<dyn BaseController>, String> {
    if spec.contains("policy:") {
        return Err("a base is a classical controller, not a policy".into());
    }
    let controller = make(spec, prior, &serde_json::Value::Null).map_err(|e| e.to_string())?;
    Ok(Box::new(TaskBase {
        spec: spec.into(),
        preview_periods: controller.preview_periods(),
        controller: std::sync::Mutex::new(controller),
    }))
}
