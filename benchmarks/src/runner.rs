//! Runs a controller on an environment for one episode (the loop of DESIGN §1).

use crate::trace::Trace;
use valveless_controllers::Controller;
use valveless_env::env::{Env, Step};
use valveless_env::scenario::Episode;

/// The outcome of [`run_episode`].
pub struct Run {
    /// The environment at the end (energy account, event counts).
    pub env: Env,
    /// Every period that ran.
    pub trace: Trace,
    /// Why the episode stopped early (e.g. a non-finite command), if it did.
    pub failure: Option<String>,
}

/// Runs `controller` on `episode` from reset to the episode's end and records every period.
///
/// The controller is reset first; it sees the measurement, the reference and the reference
/// preview it asks for at the start of each period, and its command is held over the period. A command the environment rejects
/// ends the episode with [`Run::failure`] set.
pub fn run_episode(episode: Episode, controller: &mut dyn Controller) -> Run {
    run_env(Env::new(episode), controller)
}

/// [`run_episode`] on a prepared environment (e.g. with another integrator), reset first.
pub fn run_env(env: Env, controller: &mut dyn Controller) -> Run {
    run_env_observed(env, controller, |_, _| {})
}

/// [`run_env`], calling `on_period` after every period with its record and the controller that
/// commanded it (e.g. to read the controller's diagnostics of that period).
pub fn run_env_observed(
    mut env: Env,
    controller: &mut dyn Controller,
    mut on_period: impl FnMut(&Step, &dyn Controller),
) -> Run {
    env.reset();
    controller.reset();
    let mut trace = Trace {
        period_s: env.period_s(),
        charge_pressure_pa: env.plant().params().valves.charge_pressure_pa,
        rows: Vec::with_capacity(env.periods()),
        compute_ns: Vec::with_capacity(env.periods()),
    };
    let dt = env.period_s();
    let mut observation = *env.observation();
    loop {
        let started = std::time::Instant::now();
        let preview = env.reference_preview(controller.preview_periods());
        let command = controller.update_with_preview(&observation.measurement, &observation.reference, preview, dt);
        trace
            .compute_ns
            .push(started.elapsed().as_nanos().min(u128::from(u32::MAX)) as u32);
        let step = match env.step(&command) {
            Ok(step) => step,
            Err(e) => {
                let failure = Some(format!("period {}: {e}", observation.period));
                return Run { env, trace, failure };
            }
        };
        trace.record(&step);
        on_period(&step, controller);
        observation = step.observation;
        if step.finished {
            return Run {
                env,
                trace,
                failure: None,
            };
        }
    }
}
