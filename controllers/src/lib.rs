//! # valveless-controllers
//!
//! Controllers for the pump displacement-controlled single-rod cylinder, behind one
//! [`Controller`] trait that the benchmark, the Python package and the deployed loop all drive
//! (DESIGN §3). A controller sees only the [`Measurement`], the [`Reference`] and a nominal prior
//! (a [`PlantParams`] of the preset, never the randomized true values).
//!
//! | name | thesis | module |
//! |---|---|---|
//! | `p`  | Ch. 5 outer loop, dead-zone compensation §7.1 | [`proportional`] |
//! | `pd` | §7.3 PD benchmark of Figs. 7.14–7.15, dead-zone compensation §7.1, no integral | [`pd`] |
//! | `sp` | Ch. 3 singular-perturbation design, Eqs. 3.14–3.19 with case 1 (3.24) or 2 (3.26) | [`singular_perturbation`] |
//! | `adaptive` | §6.4–6.6, §7.2 discrete indirect adaptive control: model 7.11, square-root RLS, law 7.4/7.8, error dynamics (1 − 0.9z⁻¹)² | [`adaptive`] |
//! | `hybrid` | §7.4 hybrid adaptive control: continuous law with error dynamics (s + 3)², sampled RLS on filtered regressors (7.18–7.21), model 7.30 (or 7.31) | [`hybrid`] |
//! | `vl` | §4.4 inner loop on the flow-control valves, u = u_p + u_s + u_t | [`virtual_leakage`] |
//! | `vl-pump` | §4.5 virtual leakage through the pump command, Eq. 4.21 | [`virtual_leakage_pump`] |
//! | `policy:<dir>` | DESIGN §5: a learned policy exported from training (MLP on nalgebra, golden vectors checked at load) | [`policy`] |
//! | (estimator) | §6.4–6.5 RLS: standard and square-root (Eqs. 6.19–6.21) forms, dead zone, relative dead zone, projection | [`rls`] |
//!
//! Controllers compose with `+`: `p+vl` drives the pump by `p` and the valves by `vl`
//! ([`composite::Composite`]); [`make`] builds any of them from its name.
//!
//! ```
//! use valveless_controllers::make;
//! use valveless_env::{config, reference::Reference, sensors::Measurement};
//! let prior = config::preset("testbed").unwrap();
//! let mut c = make("p+vl", &prior, &serde_json::json!({})).unwrap();
//! let m = Measurement { position_m: 0.10, pressure_a_pa: 1.5e6, pressure_b_pa: 1.03e6, ..Default::default() };
//! let r = Reference { position_m: 0.20, ..Default::default() };
//! let u = c.update(&m, &r, 0.02);
//! // 0.1 m short of the reference: extend, past the dead zone start of 630 mA.
//! assert!(u.pump_current_ma > 630.0);
//! ```

pub mod adaptive;
pub mod composite;
pub mod dead_zone;
pub mod filters;
pub mod hybrid;
pub mod pd;
pub mod policy;
pub mod proportional;
pub mod registry;
pub mod rls;
pub mod singular_perturbation;
pub mod task_base;
pub mod virtual_leakage;
pub mod virtual_leakage_pump;

pub use registry::{controller_names, make};
pub use task_base::base_factory;
pub use valveless_env::params::PlantParams;
pub use valveless_env::plant::Command;
pub use valveless_env::reference::Reference;
pub use valveless_env::sensors::Measurement;

/// One named internal quantity of a controller, for plots and logs (e.g. `("u_p", 0.4)`).
pub type Diagnostic = (&'static str, f64);

/// A feedback controller running at a fixed rate.
pub trait Controller: Send {
    /// The registered name, e.g. `"p+vl"`.
    fn name(&self) -> String;
    /// Forgets all internal state (filters, estimates), as at power-up.
    fn reset(&mut self);
    /// Computes the command for the period starting now from the latest measurement and the
    /// reference at this instant; `dt_s` is the control period.
    fn update(&mut self, measurement: &Measurement, reference: &Reference, dt_s: f64) -> Command;
    /// Future reference samples (one per control period) this controller wants to see; 0 for a
    /// feedback controller. A learned policy observes a preview of the reference.
    fn preview_periods(&self) -> usize {
        0
    }
    /// [`Controller::update`] with `preview[j]` the reference `j + 1` periods ahead (up to
    /// [`Controller::preview_periods`] samples; fewer near the end of a trajectory). Every loop
    /// that drives controllers (benchmark, Python, deployed) calls this one.
    fn update_with_preview(
        &mut self,
        measurement: &Measurement,
        reference: &Reference,
        preview: &[Reference],
        dt_s: f64,
    ) -> Command {
        let _ = preview;
        self.update(measurement, reference, dt_s)
    }
    /// The controller's configuration as JSON (its serde config struct).
    fn config(&self) -> serde_json::Value;
    /// Internal terms of the last update, for plots (appended to `out`).
    fn diagnostics(&self, out: &mut Vec<Diagnostic>);
}

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    /// No controller of this name.
    #[error("unknown controller `{name}` (known: {known})")]
    UnknownController {
        /// The name asked for.
        name: String,
        /// The registered names.
        known: String,
    },
    /// A configuration that does not parse or fails validation.
    #[error("controller `{controller}`: invalid configuration: {message}")]
    InvalidConfig {
        /// Controller name.
        controller: String,
        /// What is wrong.
        message: String,
    },
    /// A learned-policy export (`policy:<dir>`) that cannot be read or fails validation.
    #[error("policy export `{}`: {message}", path.display())]
    InvalidPolicy {
        /// The file at fault (or the directory).
        path: std::path::PathBuf,
        /// What is wrong, naming the field or tensor.
        message: String,
    },
    /// A controller that drives hardware the plant's circuit lacks (`vl` on a circuit without
    /// the flow-control valves of Fig. 4.1).
    #[error("controller `{controller}` needs {needs}, which circuit `{circuit}` lacks")]
    UnsupportedCircuit {
        /// Controller name.
        controller: String,
        /// The circuit of the plant (its preset name, `valves.circuit`).
        circuit: String,
        /// What the controller needs.
        needs: String,
    },
    /// An observation of the wrong length given to [`policy::Policy::act`].
    #[error("policy `{policy}`: the observation has {got} entries, its layout {expected}")]
    ObservationSize {
        /// The policy's export directory.
        policy: String,
        /// Entries of the policy's observation layout.
        expected: usize,
        /// Entries given.
        got: usize,
    },
}

/// The range a number of a controller configuration must lie in ([`ControllerError::check`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Range {
    /// Finite and > 0: a gain the law divides by or cannot do without, a band width.
    Positive,
    /// Finite and ≥ 0: a gain that may be switched off, a time constant (0 = no filter).
    NonNegative,
    /// In [0, 1]: a valve opening or a displacement fraction.
    Fraction,
    /// In [0, 1): an activation threshold on |δ| (at 1 or more the pump is never commanded).
    Threshold,
}

impl Range {
    /// Whether `value` lies in the range (NaN never does).
    pub fn contains(self, value: f64) -> bool {
        match self {
            Self::Positive => value.is_finite() && value > 0.0,
            Self::NonNegative => value.is_finite() && value >= 0.0,
            Self::Fraction => (0.0..=1.0).contains(&value),
            Self::Threshold => (0.0..1.0).contains(&value),
        }
    }

    /// The rule, as error messages state it.
    pub fn rule(self) -> &'static str {
        match self {
            Self::Positive => "must be finite and > 0",
            Self::NonNegative => "must be finite and ≥ 0",
            Self::Fraction => "must be in [0, 1]",
            Self::Threshold => "must be in [0, 1)",
        }
    }
}

impl ControllerError {
    /// Checks each `(field, value, range)` of `controller`'s configuration in order; the first
    /// value outside its range is an [`InvalidConfig`](Self::InvalidConfig) naming the
    /// controller, the field, the value and the rule (`gain_per_m = -1: must be finite and > 0`).
    pub fn check(controller: &str, fields: &[(&str, f64, Range)]) -> Result<(), Self> {
        match fields.iter().find(|(_, value, range)| !range.contains(*value)) {
            None => Ok(()),
            Some((field, value, range)) => Err(Self::InvalidConfig {
                controller: controller.into(),
                message: format!("{field} = {value}: {}", range.rule()),
            }),
        }
    }
}
