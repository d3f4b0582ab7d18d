//! A classical controller inside the task, so that a policy trains in the loop it is deployed
//! in: the `vl` inner loop of §4.4 on the valves while the policy drives the pump, or the base
//! of a residual policy, whose action is a bounded correction of the base's pump current.
//!
//! The controllers live in `valveless-controllers`, which depends on this crate; a task gets
//! them through a [`BaseFactory`] that builds one for a spec and a nominal plant. The task calls
//! [`BaseController::command`] once per period on what the sensors report, exactly as the
//! policy controller (`policy:<dir>` with a `base` in its manifest) calls its base in the
//! benchmark and the deployed loop, and applies the sum of the base's command and the policy's
//! (as the composition `+` of controllers sums them), so both give bitwise the same commands.

use crate::params::PlantParams;
use crate::plant::Command;
use crate::reference::Reference;
use crate::sensors::Measurement;

/// A controller a task runs beside the policy.
pub trait BaseController: Send + Sync + std::fmt::Debug {
    /// Back to its initial state (start of an episode).
    fn reset(&mut self);
    /// Future reference samples it reads.
    fn preview_periods(&self) -> usize;
    /// Its command for one period.
    fn command(
        &mut self,
        measurement: &Measurement,
        reference: &Reference,
        preview: &[Reference],
        dt_s: f64,
    ) -> Command;
}

/// Builds the base controller named by a spec for a nominal plant, or says why it cannot.
pub type BaseFactory = dyn Fn(&str, &PlantParams) -> Result<Box<dyn BaseController>, String> + Send + Sync;

/// The factory of a build without controllers: every base spec is refused.
pub fn no_base_controllers(spec: &str, _prior: &PlantParams) -> Result<Box<dyn BaseController>, String> {
    Err(format!(
        "base controller `{spec}`: valveless-env runs no controllers of its own; build the task \
         with valveless-controllers' factory (`valveless_controllers::base_factory`)"
    ))
}

/// The sum of the base's command and the policy's: pump currents add, valve openings add and
/// are clamped to [0, 1] (the composition of controllers).
pub fn combine(base: &Command, policy: &Command) -> Command {
    Command {
        pump_current_ma: base.pump_current_ma + policy.pump_current_ma,
        valve_a: (base.valve_a + policy.valve_a).clamp(0.0, 1.0),
        valve_b: (base.valve_b + policy.valve_b).clamp(0.0, 1.0),
    }
}
