//! `pd`: the PD benchmark of §7.3 (Figs. 7.14–7.15), with the dead-zone compensation of §7.1.
//!
//! "Since the system has a nearly pure integral part in the transfer function …, a extra
//! integral control makes the system unstable because of nonlinear frictions, thus a PD
//! controller is implemented" (§7.3). With `e = x_d − x` (positive when the rod is short of the
//! reference, the sign of [`crate::proportional`]):
//!
//! ```text
//! ė_k = f_τd((e_k − e_{k−1}) / dt)                 filtered difference of measured errors
//! δ   = clamp(K_p·e + K_d·ė + k_ff·ẋ_d / v_full, −1, 1)
//! i   = deadzone⁻¹(δ)                              (§7.1, Fig. 7.2; crate::dead_zone)
//! ```
//!
//! - The derivative is taken of the error built from the **measured** position and the
//!   reference, by a backward difference through the first-order low-pass f_τd of Eq. 4.18
//!   ([`crate::filters::LowPass`], exact for the held difference). Its lag is τ_d + dt/2; the
//!   first update after a reset sees a zero difference, so there is no derivative kick.
//! - The optional feedforward `k_ff·ẋ_d / v_full` asks for the displacement whose nominal flow
//!   D_max·n/60 moves the rod at ẋ_d through the cap side, v_full = D_max·n/60 / A1 (the cap
//!   side is the working line of a vertical load above the critical mass). Off (`k_ff = 0`) by
//!   default: the thesis' PD has no feedforward.
//! - There is deliberately no integral and no leakage or load compensation: holding a load
//!   needs a displacement that makes up the leakage (on the testbed at 142.8 kg added,
//!   C_ip·P ≈ 9 cm³/s, about 1.2% of full displacement), and the PD can only command it from a
//!   standing error e = δ/K_p. That is the static error of Fig. 7.14.
//!
//! The flow valves are left closed: pair it with `vl` for the compensated circuit (`pd+vl`).

use crate::dead_zone::DeadZoneInverse;
use crate::filters::LowPass;
use crate::{Command, Controller, ControllerError, Diagnostic, Measurement, PlantParams, Range, Reference};
use serde::{Deserialize, Serialize};

/// Configuration of [`Pd`].
///
/// The defaults are tuned for the testbed at 50 Hz. Its nominal loop from δ to x is
/// `v_full / (s·(τ_p·s + 1))` (v_full = 0.66 m/s at 1000 rpm, τ_p = 0.25 s), so a PD closes
/// `τ_p·s² + (1 + v_full·K_d)·s + v_full·K_p`: K_p = 6 /m and K_d = 0.5 s/m give ω_n = 4 rad/s and
/// damping ratio 0.67 (before the derivative filter and the sampling delay). The derivative
/// filter of 40 ms (two periods) keeps the 5 µm position noise at 50 Hz to 9e-5 of
/// displacement (standard deviation of K_d·ė). On `step-143kg` it lags the shaped step by up
/// to 32 mm while the reference moves and settles to the static error of −1.9 mm (K_p = 4:
/// −2.9 mm, 10: −1.2 mm: the error is δ_hold/K_p).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PdConfig {
    /// K_p: displacement fraction per metre of position error [1/m]. Default 6.
    pub proportional_gain_per_m: f64,
    /// K_d: displacement fraction per m/s of error rate [s/m]. Default 0.5.
    pub derivative_gain_s_per_m: f64,
    /// τ_d of the low-pass on the error difference [s] (0 = the raw difference). Default 0.04.
    pub derivative_time_constant_s: f64,
    /// k_ff: fraction of the nominal displacement for ẋ_d fed forward [-]. Default 0 (off).
    pub velocity_feedforward: f64,
    /// |δ| below which no current is commanded [-] (see [`crate::dead_zone`]). Default 0.01.
    pub activation_threshold: f64,
}

impl Default for PdConfig {
    fn default() -> Self {
        Self {
            proportional_gain_per_m: 6.0,
            derivative_gain_s_per_m: 0.5,
            derivative_time_constant_s: 0.04,
            velocity_feedforward: 0.0,
            activation_threshold: 0.01,
        }
    }
}

impl PdConfig {
    /// Checks the ranges: K_p > 0 (the loop's only restoring term), K_d, τ_d and k_ff ≥ 0 (a
    /// negative one turns damping or feedforward into excitation) and the activation threshold
    /// in [0, 1).
    pub fn validate(&self) -> Result<(), ControllerError> {
        ControllerError::check(
            "pd",
            &[
                ("proportional_gain_per_m", self.proportional_gain_per_m, Range::Positive),
                (
                    "derivative_gain_s_per_m",
                    self.derivative_gain_s_per_m,
                    Range::NonNegative,
                ),
                (
                    "derivative_time_constant_s",
                    self.derivative_time_constant_s,
                    Range::NonNegative,
                ),
                ("velocity_feedforward", self.velocity_feedforward, Range::NonNegative),
                ("activation_threshold", self.activation_threshold, Range::Threshold),
            ],
        )
    }
}

/// The PD position loop of §7.3.
#[derive(Clone, Debug)]
pub struct Pd {
    config: PdConfig,
    dead_zone: DeadZoneInverse,
    /// Nominal rod speed at full displacement through the cap side, D_max·n/60 / A1 [m/s].
    full_speed_m_per_s: f64,
    error_rate: LowPass,
    last_error_m: Option<f64>,
    terms: Terms,
}

/// The terms of the last update.
#[derive(Clone, Copy, Debug, Default)]
struct Terms {
    error_m: f64,
    error_rate_m_per_s: f64,
    proportional: f64,
    derivative: f64,
    feedforward: f64,
    fraction: f64,
}

impl Pd {
    /// A `pd` controller for the nominal plant `prior`; rejects a configuration out of range
    /// ([`PdConfig::validate`]).
    pub fn new(config: PdConfig, prior: &PlantParams) -> Result<Self, ControllerError> {
        config.validate()?;
        let full_flow = prior.pump.max_displacement_m3_per_rev * prior.pump.shaft_speed_rpm / 60.0;
        Ok(Self {
            dead_zone: DeadZoneInverse::from_prior(prior, config.activation_threshold),
            full_speed_m_per_s: full_flow / prior.cylinder.piston_area_m2(),
            error_rate: LowPass::new(config.derivative_time_constant_s),
            last_error_m: None,
            config,
            terms: Terms::default(),
        })
    }
}

impl Controller for Pd {
    fn name(&self) -> String {
        "pd".into()
    }

    fn reset(&mut self) {
        self.error_rate.reset();
        self.last_error_m = None;
        self.terms = Terms::default();
    }

    fn update(&mut self, measurement: &Measurement, reference: &Reference, dt_s: f64) -> Command {
        let c = &self.config;
        let error = reference.position_m - measurement.position_m;
        let difference = match self.last_error_m {
            Some(last) if dt_s > 0.0 => (error - last) / dt_s,
            _ => 0.0,
        };
        self.last_error_m = Some(error);
        let rate = self.error_rate.update(difference, dt_s);
        let proportional = c.proportional_gain_per_m * error;
        let derivative = c.derivative_gain_s_per_m * rate;
        let feedforward = if self.full_speed_m_per_s > 0.0 {
            c.velocity_feedforward * reference.velocity_m_per_s / self.full_speed_m_per_s
        } else {
            0.0
        };
        let fraction = (proportional + derivative + feedforward).clamp(-1.0, 1.0);
        self.terms = Terms {
            error_m: error,
            error_rate_m_per_s: rate,
            proportional,
            derivative,
            feedforward,
            fraction,
        };
        Command {
            pump_current_ma: self.dead_zone.current_ma(fraction),
            ..Command::default()
        }
    }

    fn config(&self) -> serde_json::Value {
        serde_json::to_value(self.config).unwrap_or_default()
    }

    fn diagnostics(&self, out: &mut Vec<Diagnostic>) {
        let t = &self.terms;
        out.push(("error_m", t.error_m));
        out.push(("error_rate_m_per_s", t.error_rate_m_per_s));
        out.push(("p", t.proportional));
        out.push(("d", t.derivative));
        out.push(("feedforward", t.feedforward));
        out.push(("displacement_demand", t.fraction));
    }
}

#[cfg(test)]
mod tests {
    //! The PD law on hand-computed numbers: the terms add up to the demand, the derivative is
    //! the filtered difference of the errors, and the current goes through the dead-zone inverse.

    use super::*;

    const DT_S: f64 = 0.02;

    fn testbed_pd(config: PdConfig) -> (Pd, PlantParams) {
        let prior = valveless_env::config::preset("testbed").unwrap();
        (Pd::new(config, &prior).unwrap(), prior)
    }

    fn at(position_m: f64) -> Measurement {
        Measurement {
            position_m,
            ..Measurement::default()
        }
    }

    fn diagnostic(c: &Pd, name: &str) -> f64 {
        let mut out = Vec::new();
        c.diagnostics(&mut out);
        out.iter().find(|(n, _)| *n == name).unwrap().1
    }

    #[test]
    fn proportional_and_filtered_derivative_terms_add_up() {
        // K_p = 6, K_d = 0.5, τ_d = 0.04 s. First update at x = 0.10, x_d = 0.15: e = 0.05 m,
        // no difference yet, δ = 0.3. Second at x = 0.11: e = 0.04, raw rate −0.5 m/s, filtered
        // by 1 − e^(−0.02/0.04) = 0.3935 from 0 (the first output): ė = −0.1967 m/s.
        let (mut pd, prior) = testbed_pd(PdConfig::default());
        let r = Reference {
            position_m: 0.15,
            ..Reference::default()
        };
        let u = pd.update(&at(0.10), &r, DT_S);
        assert!((diagnostic(&pd, "displacement_demand") - 0.3).abs() < 1e-12);
        let i = 630.0 + 0.3 * (1650.0 - 630.0);
        assert!((u.pump_current_ma - i).abs() < 1e-9, "{}", u.pump_current_ma);
        let u = pd.update(&at(0.11), &r, DT_S);
        let rate = -0.5 * -(-0.5f64).exp_m1();
        assert!((diagnostic(&pd, "error_rate_m_per_s") - rate).abs() < 1e-12);
        let delta = 6.0 * 0.04 + 0.5 * rate;
        assert!((diagnostic(&pd, "p") - 0.24).abs() < 1e-12);
        assert!((diagnostic(&pd, "d") - 0.5 * rate).abs() < 1e-12);
        assert!((prior.pump_dead_zone(u.pump_current_ma) - delta).abs() < 1e-12);
        assert_eq!((u.valve_a, u.valve_b), (0.0, 0.0), "the valves are left to `vl`");
    }

    #[test]
    fn feedforward_is_off_by_default_and_scales_with_the_nominal_speed() {
        let r = Reference {
            position_m: 0.2,
            velocity_m_per_s: 0.1,
            ..Reference::default()
        };
        let (mut pd, _) = testbed_pd(PdConfig::default());
        pd.update(&at(0.2), &r, DT_S);
        assert_eq!(diagnostic(&pd, "feedforward"), 0.0);
        let (mut pd, prior) = testbed_pd(PdConfig {
            velocity_feedforward: 1.0,
            ..PdConfig::default()
        });
        pd.update(&at(0.2), &r, DT_S);
        // 45 cm³/rev at 1000 rpm through A1 = 1.1401e-3 m²: 0.658 m/s at full displacement.
        let v_full = prior.pump.max_displacement_m3_per_rev * 1000.0 / 60.0 / prior.cylinder.piston_area_m2();
        assert!((v_full - 0.658).abs() < 1e-3);
        assert!((diagnostic(&pd, "feedforward") - 0.1 / v_full).abs() < 1e-12);
    }

    #[test]
    fn small_demands_stay_in_the_dead_zone_and_reset_forgets_the_last_error() {
        // 1 mm of error: δ = 0.006 < 0.01, no current (the static error of Fig. 7.14 is at
        // least threshold/K_p = 1.7 mm).
        let (mut pd, _) = testbed_pd(PdConfig::default());
        let r = Reference {
            position_m: 0.201,
            ..Reference::default()
        };
        assert_eq!(pd.update(&at(0.2), &r, DT_S).pump_current_ma, 0.0);
        pd.update(&at(0.3), &r, DT_S);
        pd.reset();
        pd.update(&at(0.2), &r, DT_S);
        assert_eq!(diagnostic(&pd, "error_rate_m_per_s"), 0.0, "no kick after reset");
    }

    #[test]
    fn each_field_out_of_range_is_rejected_naming_the_field_and_the_value() {
        let prior = valveless_env::config::preset("testbed").unwrap();
        let d = PdConfig::default();
        let cases = [
            (
                PdConfig {
                    proportional_gain_per_m: -6.0,
                    ..d
                },
                "proportional_gain_per_m = -6: must be finite and > 0",
            ),
            (
                PdConfig {
                    proportional_gain_per_m: 0.0,
                    ..d
                },
                "proportional_gain_per_m = 0: must be finite and > 0",
            ),
            (
                PdConfig {
                    derivative_gain_s_per_m: f64::NAN,
                    ..d
                },
                "derivative_gain_s_per_m = NaN: must be finite and ≥ 0",
            ),
            (
                PdConfig {
                    derivative_gain_s_per_m: -0.5,
                    ..d
                },
                "derivative_gain_s_per_m = -0.5: must be finite and ≥ 0",
            ),
            (
                PdConfig {
                    derivative_time_constant_s: -0.04,
                    ..d
                },
                "derivative_time_constant_s = -0.04: must be finite and ≥ 0",
            ),
            (
                PdConfig {
                    derivative_time_constant_s: f64::INFINITY,
                    ..d
                },
                "derivative_time_constant_s = inf: must be finite and ≥ 0",
            ),
            (
                PdConfig {
                    velocity_feedforward: -1.0,
                    ..d
                },
                "velocity_feedforward = -1: must be finite and ≥ 0",
            ),
            (
                PdConfig {
                    activation_threshold: 1.5,
                    ..d
                },
                "activation_threshold = 1.5: must be in [0, 1)",
            ),
        ];
        for (config, expected) in cases {
            let e = Pd::new(config, &prior).expect_err("rejected").to_string();
            assert!(e.contains("controller `pd`") && e.contains(expected), "{e}");
        }
        assert!(
            Pd::new(
                PdConfig {
                    derivative_gain_s_per_m: 0.0,
                    derivative_time_constant_s: 0.0,
                    ..d
                },
                &prior
            )
            .is_ok(),
            "a P loop without filter is valid"
        );
    }
}
