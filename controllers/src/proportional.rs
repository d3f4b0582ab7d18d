//! `p`: the "simple proportional" outer loop of the circuit experiments (Ch. 5.1, Tables 5.2
//! and 5.3), with the dead-zone compensation of §7.1.
//!
//! `δ = clamp(K_p·(x_d − x), −1, 1)`, then `i = deadzone⁻¹(δ)` ([`crate::dead_zone`]). The flow
//! valves are left closed: pair it with `vl` for the compensated circuit (`p+vl`).

use crate::dead_zone::DeadZoneInverse;
use crate::{Command, Controller, ControllerError, Diagnostic, Measurement, PlantParams, Range, Reference};
use serde::{Deserialize, Serialize};

/// Configuration of [`Proportional`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProportionalConfig {
    /// Gain K_p from position error to displacement fraction [1/m]. Default 3: with the
    /// testbed's 0.66 m/s at full displacement and τ_p = 0.25 s the loop τ_p·s² + s + 0.66·K_p
    /// has damping ratio ≈ 0.7.
    pub gain_per_m: f64,
    /// |δ| below which no current is commanded [-]. Default 0.01.
    pub activation_threshold: f64,
}

impl Default for ProportionalConfig {
    fn default() -> Self {
        Self {
            gain_per_m: 3.0,
            activation_threshold: 0.01,
        }
    }
}

impl ProportionalConfig {
    /// Checks the ranges: K_p > 0 (a negative gain drives the rod away from the reference, a
    /// zero one never moves it) and the activation threshold in [0, 1).
    pub fn validate(&self) -> Result<(), ControllerError> {
        ControllerError::check(
            "p",
            &[
                ("gain_per_m", self.gain_per_m, Range::Positive),
                ("activation_threshold", self.activation_threshold, Range::Threshold),
            ],
        )
    }
}

/// The proportional position loop.
#[derive(Clone, Debug)]
pub struct Proportional {
    config: ProportionalConfig,
    dead_zone: DeadZoneInverse,
    last_fraction: f64,
    last_error_m: f64,
}

impl Proportional {
    /// A `p` controller for the nominal plant `prior`; rejects a configuration out of range
    /// ([`ProportionalConfig::validate`]).
    pub fn new(config: ProportionalConfig, prior: &PlantParams) -> Result<Self, ControllerError> {
        config.validate()?;
        Ok(Self {
            dead_zone: DeadZoneInverse::from_prior(prior, config.activation_threshold),
            config,
            last_fraction: 0.0,
            last_error_m: 0.0,
        })
    }
}

impl Controller for Proportional {
    fn name(&self) -> String {
        "p".into()
    }

    fn reset(&mut self) {
        self.last_fraction = 0.0;
        self.last_error_m = 0.0;
    }

    fn update(&mut self, measurement: &Measurement, reference: &Reference, _dt_s: f64) -> Command {
        self.last_error_m = reference.position_m - measurement.position_m;
        self.last_fraction = (self.config.gain_per_m * self.last_error_m).clamp(-1.0, 1.0);
        Command {
            pump_current_ma: self.dead_zone.current_ma(self.last_fraction),
            ..Command::default()
        }
    }

    fn config(&self) -> serde_json::Value {
        serde_json::to_value(self.config).unwrap_or_default()
    }

    fn diagnostics(&self, out: &mut Vec<Diagnostic>) {
        out.push(("error_m", self.last_error_m));
        out.push(("displacement_demand", self.last_fraction));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error(config: ProportionalConfig) -> String {
        let prior = valveless_env::config::preset("testbed").unwrap();
        Proportional::new(config, &prior).expect_err("rejected").to_string()
    }

    #[test]
    fn a_gain_that_is_not_positive_and_finite_is_rejected_by_name() {
        for gain in [-3.0, 0.0, f64::NAN, f64::INFINITY] {
            let e = error(ProportionalConfig {
                gain_per_m: gain,
                ..ProportionalConfig::default()
            });
            assert!(
                e.contains("controller `p`") && e.contains(&format!("gain_per_m = {gain}: must be finite and > 0")),
                "{e}"
            );
        }
    }

    #[test]
    fn an_activation_threshold_outside_0_to_1_is_rejected_by_name() {
        for threshold in [-0.01, 1.0, f64::NAN] {
            let e = error(ProportionalConfig {
                activation_threshold: threshold,
                ..ProportionalConfig::default()
            });
            assert!(
                e.contains(&format!("activation_threshold = {threshold}: must be in [0, 1)")),
                "{e}"
            );
        }
    }
}
