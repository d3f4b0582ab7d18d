//! `adaptive`: discrete-time indirect adaptive control with square-root RLS (§6.4–6.6, §7.2).
//!
//! **Model** (Eq. 7.11), from the pump displacement demand u (before the dead-zone inverse of
//! §7.1) to the rod position y, sampled at the control period T:
//!
//! `y(k) = −a1·y(k−1) − a2·y(k−2) + b·u(k−1)`, i.e. `H(z⁻¹) = b·z⁻¹ / (1 + a1·z⁻¹ + a2·z⁻²)`,
//!
//! the constrained second-order model the thesis chose over 7.9 because the test-bed is an
//! integrator behind the first-order pump (Eq. 7.10). θ = [a1, a2, b] is identified by the
//! [`crate::rls`] component (square-root form by default, forgetting, dead zone, projection) with
//! φ(k) = [−y(k−1), −y(k−2), u(k−1)].
//!
//! **Control law** (Eq. 7.4 with d = 1, B' = b, written in the state form of Eq. 7.8): with the
//! tracking error e = y_d − y (Eq. 7.2) and the desired error dynamics
//! Λ(z⁻¹)·e(k+1) = 0, Λ = (1 − p·z⁻¹)² = 1 + λ1·z⁻¹ + λ2·z⁻² (p = 0.9: "(z − 0.9)²", §7.2),
//!
//! `u(k) = (y_d(k+1) + λ1·e(k) + λ2·e(k−1) + â1·y(k) + â2·y(k−1)) / b̂`,
//!
//! which makes the predicted y(k+1) = y_d(k+1) + λ1·e(k) + λ2·e(k−1). y_d(k+1) is the reference
//! one period ahead, from its position, velocity and acceleration. u is clamped to [−1, 1] and
//! sent through the nominal dead-zone inverse; the identification uses the clamped u.
//!
//! **Prior**: θ̂(0) from the nominal plant — poles 1 and e^(−T/τ_p), gain so that a held u gives
//! the velocity v = u·D_max·n/60/A1 — and a projection box around it (b̂ within a factor 4 of
//! b̂(0) keeps the law finite and its sign right). Nothing of the true (randomized) plant is used.

use crate::dead_zone::DeadZoneInverse;
use crate::rls::{CovarianceBound, DeadZone, Estimator, Projection, Rls, RlsConfig};
use crate::{Command, Controller, ControllerError, Diagnostic, Measurement, PlantParams, Range, Reference};
use serde::{Deserialize, Serialize};

/// Configuration of [`Adaptive`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdaptiveConfig {
    /// The pole p of the error dynamics (1 − p·z⁻¹)² [-]. Default 0.9 (§7.2).
    pub error_pole: f64,
    /// The estimator. Default: square-root RLS, forgetting 0.98 (Fig. 7.5), P(0) = I, a trace
    /// limit of 30 = 10·tr P(0) (with 1 the slow first sine of Fig. 7.11 winds P up to 10⁴ and
    /// b̂ drifts to the projection bound at 20.4 kg), an absolute dead zone of Δ = 20 µm (about
    /// the position noise and quantization) and the projection box derived from the prior (when
    /// `projection` is `None` here).
    pub rls: RlsConfig,
    /// |u| below which no current is commanded [-]. Default 0.01.
    pub activation_threshold: f64,
}

impl Default for AdaptiveConfig {
    fn default() -> Self {
        Self {
            error_pole: 0.9,
            rls: RlsConfig {
                dead_zone: DeadZone::Absolute { delta: 2e-5 },
                initial_covariance: 1.0,
                covariance_bound: CovarianceBound::TraceLimit { max_trace: 30.0 },
                ..RlsConfig::default()
            },
            activation_threshold: 0.01,
        }
    }
}

/// The discrete adaptive controller of §7.2. The estimator starts at the first update, when
/// the control period (which θ̂(0) depends on) is known.
#[derive(Clone, Debug)]
pub struct Adaptive {
    config: AdaptiveConfig,
    prior: PlantParams,
    estimator: Option<Rls<3>>,
    dead_zone: DeadZoneInverse,
    /// y(k−1), y(k−2).
    past_y: [f64; 2],
    /// u(k−1) as applied (clamped).
    past_u: f64,
    /// e(k−1).
    past_error: f64,
    samples: usize,
    last_u: f64,
}

impl Adaptive {
    /// An `adaptive` controller for the nominal plant `prior`. The configuration is checked
    /// here (the estimator with a 50 Hz period) so that a bad one fails at construction: the
    /// error pole in [0, 1) (a stable error dynamics), the activation threshold in [0, 1) and
    /// the RLS options ([`Rls::from_config`]).
    pub fn new(config: AdaptiveConfig, prior: &PlantParams) -> Result<Self, ControllerError> {
        ControllerError::check(
            "adaptive",
            &[
                ("error_pole", config.error_pole, Range::Threshold),
                ("activation_threshold", config.activation_threshold, Range::Threshold),
            ],
        )?;
        estimator(&config, prior, 0.02)?;
        Ok(Self {
            dead_zone: DeadZoneInverse::from_prior(prior, config.activation_threshold),
            config,
            prior: *prior,
            estimator: None,
            past_y: [0.0; 2],
            past_u: 0.0,
            past_error: 0.0,
            samples: 0,
            last_u: 0.0,
        })
    }

    /// The current estimate θ̂ = [a1, a2, b] (the prior at 50 Hz before the first update).
    pub fn parameters(&self) -> [f64; 3] {
        self.estimator
            .as_ref()
            .map_or_else(|| prior_parameters(&self.prior, 0.02), |e| *e.parameters())
    }
}

/// The estimator for period `period_s`: θ̂(0) from the prior and, unless configured, a projection
/// box around it: â1, â2 within ±0.5, b̂ within a factor 4 (retracting moves the rod 1/α = 1.8×
/// faster than the prior's extension, and the shaft speed may rise 50%: 2.7× in all), which
/// keeps the law finite and its sign right.
fn estimator(config: &AdaptiveConfig, prior: &PlantParams, period_s: f64) -> Result<Rls<3>, ControllerError> {
    let theta = prior_parameters(prior, period_s);
    let mut rls = config.rls.clone();
    if rls.projection.is_none() {
        let [a1, a2, b] = theta;
        rls.projection = Some(Projection {
            lower: vec![a1 - 0.5, a2 - 0.5, b / 20.0],
            upper: vec![a1 + 0.5, a2 + 0.5, b * 20.0],
        });
    }
    Rls::from_config(&rls, theta).map_err(|e| ControllerError::InvalidConfig {
        controller: "adaptive".into(),
        message: e.to_string(),
    })
}

/// θ of model 7.11 for the nominal plant: the pump's first-order lag τ_p behind an integrator,
/// poles 1 and q = e^(−T/τ_p) (Eq. 7.10), and b such that a held u moves the rod at
/// v = u·D_max·n/60/A1 (in steady motion y(k) − y(k−1) = v·T, so b = v·T·(1 − q) per unit u).
pub fn prior_parameters(prior: &PlantParams, period_s: f64) -> [f64; 3] {
    let q = (-period_s / prior.pump.time_constant_s).exp();
    let speed =
        prior.pump.max_displacement_m3_per_rev * prior.pump.shaft_speed_rpm / 60.0 / prior.cylinder.piston_area_m2();
    [-(1.0 + q), q, speed * period_s * (1.0 - q)]
}

impl Controller for Adaptive {
    fn name(&self) -> String {
        "adaptive".into()
    }

    fn reset(&mut self) {
        self.estimator = None;
        self.past_y = [0.0; 2];
        self.past_u = 0.0;
        self.past_error = 0.0;
        self.samples = 0;
        self.last_u = 0.0;
    }

    fn update(&mut self, measurement: &Measurement, reference: &Reference, dt_s: f64) -> Command {
        let y = measurement.position_m;
        if self.samples == 0 {
            self.past_y = [y, y];
        }
        if self.estimator.is_none() {
            // Validated at construction for 50 Hz; another period only moves θ̂(0).
            self.estimator = estimator(&self.config, &self.prior, dt_s).ok();
        }
        let Some(estimator) = self.estimator.as_mut() else {
            return Command::default();
        };
        if self.samples >= 2 {
            let regressor = [-self.past_y[0], -self.past_y[1], self.past_u];
            // A rejected (non-finite) sample leaves the estimate as it was.
            let _ = estimator.update(&regressor, y);
        }
        let [a1, a2, b] = *estimator.parameters();
        let p = self.config.error_pole;
        let (lambda1, lambda2) = (-2.0 * p, p * p);
        let error = reference.position_m - y;
        let next_reference = reference.position_m
            + reference.velocity_m_per_s * dt_s
            + 0.5 * reference.acceleration_m_per_s2 * dt_s * dt_s;
        let demand = (next_reference + lambda1 * error + lambda2 * self.past_error + a1 * y + a2 * self.past_y[0]) / b;
        let u = if demand.is_finite() {
            demand.clamp(-1.0, 1.0)
        } else {
            0.0
        };
        self.past_y = [y, self.past_y[0]];
        self.past_u = u;
        self.past_error = error;
        self.samples += 1;
        self.last_u = u;
        Command {
            pump_current_ma: self.dead_zone.current_ma(u),
            ..Command::default()
        }
    }

    fn config(&self) -> serde_json::Value {
        serde_json::to_value(&self.config).unwrap_or_default()
    }

    fn diagnostics(&self, out: &mut Vec<Diagnostic>) {
        let [a1, a2, b] = self.parameters();
        out.push(("a1", a1));
        out.push(("a2", a2));
        out.push(("b", b));
        if let Some(e) = &self.estimator {
            let update = e.last_update();
            out.push(("covariance_trace", e.covariance_trace()));
            out.push(("prediction_error_m", update.prediction_error));
            out.push(("dead_zone_skipped", f64::from(u8::from(update.skipped))));
        }
        out.push(("displacement_demand", self.last_u));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use valveless_env::config;

    #[test]
    fn prior_model_moves_at_the_nominal_speed() {
        // Simulate model 7.11 with the prior θ and a held u = 0.5: the velocity settles at
        // 0.5·D_max·n/60/A1 = 0.5·45e-6·1000/60/1.1401e-3 ≈ 0.329 m/s.
        let prior = config::preset("testbed").unwrap();
        let [a1, a2, b] = prior_parameters(&prior, 0.02);
        let (mut y1, mut y2) = (0.0, 0.0);
        for _ in 0..500 {
            let y = -a1 * y1 - a2 * y2 + b * 0.5;
            (y2, y1) = (y1, y);
        }
        let speed = (y1 - y2) / 0.02;
        assert!((speed - 0.329).abs() < 0.002, "{speed}");
    }

    #[test]
    fn law_places_the_predicted_error_on_the_desired_dynamics() {
        // With the estimate equal to the prior and no saturation, the model's next output is
        // y_d(k+1) + λ1·e(k) + λ2·e(k−1) (Eq. 7.4 / Lemma 7.2).
        let prior = config::preset("testbed").unwrap();
        let mut c = Adaptive::new(AdaptiveConfig::default(), &prior).unwrap();
        let m = |y: f64| Measurement {
            position_m: y,
            ..Measurement::default()
        };
        let r = Reference {
            position_m: 0.2005,
            ..Reference::default()
        };
        for _ in 0..3 {
            c.update(&m(0.2), &r, 0.02);
        }
        let [a1, a2, b] = c.parameters();
        let u = c.last_u;
        let predicted = -a1 * 0.2 - a2 * 0.2 + b * u;
        let e = 0.0005;
        let wanted = 0.2005 - 1.8 * e + 0.81 * e;
        assert!((predicted - wanted).abs() < 1e-9, "{predicted} vs {wanted}");
    }

    #[test]
    fn an_error_pole_or_threshold_outside_0_to_1_and_a_bad_forgetting_factor_are_rejected_by_name() {
        let prior = config::preset("testbed").unwrap();
        let d = AdaptiveConfig::default();
        let mut bad_rls = d.clone();
        bad_rls.rls.forgetting = 0.0;
        let cases = [
            (
                AdaptiveConfig {
                    error_pole: 1.0,
                    ..d.clone()
                },
                "error_pole = 1: must be in [0, 1)",
            ),
            (
                AdaptiveConfig {
                    error_pole: f64::NAN,
                    ..d.clone()
                },
                "error_pole = NaN: must be in [0, 1)",
            ),
            (
                AdaptiveConfig {
                    activation_threshold: -0.01,
                    ..d.clone()
                },
                "activation_threshold = -0.01: must be in [0, 1)",
            ),
            (bad_rls, "forgetting"),
        ];
        for (config, expected) in cases {
            let e = Adaptive::new(config, &prior).expect_err("rejected").to_string();
            assert!(e.contains("controller `adaptive`") && e.contains(expected), "{e}");
        }
    }
}
