//! `hybrid`: the hybrid adaptive controller of §7.4 (Fig. 7.16): a continuous-time
//! certainty-equivalence tracking law whose parameters come from a **discrete** RLS on
//! **filtered regressors**, sampled at the control rate.
//!
//! # Model
//!
//! The plant from the displacement demand u = δ ∈ [−1, 1] (before the dead-zone inverse of §7.1,
//! [`crate::dead_zone`]) to the rod position y (m) is Eq. 7.30,
//!
//! ```text
//! s(s + a)·y = b·u + f                                   (7.30, model_order = 2, default)
//! s(s² + a1·s + a0)·y = b·u + f                          (7.31, model_order = 3)
//! ```
//!
//! with f the gravity/Coulomb disturbance (a constant of the model). Generically
//! A(s) = sⁿ + Σ_{k=1}^{n−1} a_k s^k (no s⁰ term: the cylinder integrates flow), so a = a_1 of
//! 7.30 and (a1, a0) of 7.31 are (a_2, a_1) here.
//!
//! # Identification (Eqs. 7.18–7.21, Thm 7.2)
//!
//! Both sides pass the Hurwitz filter λ_0/Λ(s), Λ(s) = (s + λ_f)ⁿ = sⁿ + Σ λ_k s^k (Eq. 7.18,
//! normalised to unit DC gain so that the regressors carry the units of y^(k), u and 1). Writing
//! ȳ_k = λ_0·s^k y/Λ, ū = λ_0·u/Λ, Eq. 7.19 with the known a_0 = 0 moved to the left as in 7.21
//! reads
//!
//! ```text
//! z = λ_0·(y − ȳ_0) = φᵀθ,
//! φ = [ȳ_{n−1}, …, ȳ_1, ū, 1],        θ = [λ_{n−1} − a_{n−1}, …, λ_1 − a_1, b, f]     (7.21)
//! ```
//!
//! so θ = [2λ_f − a, b, f] for model 7.30 and θ = [3λ_f − a1, 3λ_f² − a0, b, f] for 7.31. The
//! entry 1 is λ_0/Λ applied to the constant 1 from a filter at rest, i.e. as if the disturbance
//! had acted forever (gravity has). The filter states (companion form, one set for y and one for
//! u) are integrated **exactly** over each control period: u is held (ZOH, as the pump current
//! is) and y is interpolated linearly between the two samples (first-order hold), both through
//! the matrix exponential of the augmented system, computed once per period length. At each
//! sample the square-root RLS ([`crate::rls`]) takes (φ, z): the discrete least squares of
//! Eq. 7.24 that Thm 7.2 equates with the continuous one of Eq. 7.22 when f_s > 4·f_0.
//!
//! **The f_s > 4·f_0 check.** The regressors carry the reference's content, the designed closed
//! loop (pole p) and, through the filter, content up to about its corner λ_f; we take the
//! conservative f_0 = max(f_ref, p/2π, λ_f/2π), where f_ref = √(mean ÿ_d² / mean ẏ_d²)/2π is the
//! reference's frequency (exact for a sinusoid) over a 10 s exponential window. With the defaults
//! λ_f = 10 rad/s dominates: f_0 = 1.59 Hz, and 50 Hz gives f_s/f_0 = 31 ≫ 4 (the two-sine
//! reference of Fig. 7.19 is at most 0.24 Hz). The diagnostic `sampling_ratio` is f_s/f_0 and
//! `sampling_ok` is 1 when it exceeds 4.
//!
//! # Control law
//!
//! Certainty equivalence with the tracking-error dynamics (s + p)ⁿ·e = 0, e = y_d − y, p = 3 rad/s
//! as in the experiments of Figs. 7.18–7.19 ("(s + 3)²"). With (s + p)ⁿ = sⁿ + Σ c_k s^k:
//!
//! ```text
//! u = ( y_d⁽ⁿ⁾ + Σ_{k<n} c_k·(y_d⁽ᵏ⁾ − y⁽ᵏ⁾) + Σ_{k≥1} â_k·y⁽ᵏ⁾ − f̂ ) / b̂
//! n = 2:  u = (ÿ_d + 2p(ẏ_d − ẏ) + p²(y_d − y) + â·ẏ − f̂) / b̂,   p = 3: 6 and 9
//! ```
//!
//! then δ = clamp(u, −1, 1) and the current from the dead-zone inverse. y is the measured
//! position; ẏ (and ÿ for n = 3) come "by differentiating the filtered displacement" (§7.4, last
//! paragraph): a second state-variable filter ω_vⁿ/(s + ω_v)ⁿ on y, integrated exactly like the
//! identification filter, whose states are ω_vⁿ·s^k y/(s + ω_v)ⁿ, the k-th derivative of the
//! filtered position. It is separate from 1/Λ because the identification filter is slow
//! (lag n/λ_f = 0.2 s) while the loop needs a short lag (n/ω_v = 50 ms at the default 40 rad/s).
//! The reference jerk of the third-order law is the backward difference of ÿ_d. b̂ stays positive
//! through the RLS projection (below), so the division is safe.
//!
//! # Nominal prior (the initial θ; never the randomized plant)
//!
//! - K = D_max·n/60 / A1: rod speed per unit δ through the cap side [m/s].
//! - Second order: the first-order pump τ_p·δ̇ + δ = u (§7.1) gives s(s + 1/τ_p)·y = (K/τ_p)·u,
//!   so a = 1/τ_p and b = K/τ_p (testbed: 4 1/s and 2.63 m/s²).
//! - Third order (the pump as second order, Figs. 7.25–7.26): the critically damped
//!   ω_p²/(s + ω_p)² with the same low-frequency lag 2/ω_p = τ_p, i.e. ω_p = 2/τ_p, gives
//!   a1 = 2ω_p, a0 = ω_p², b = K·ω_p².
//! - f: holding the load leaks C_ip·Δp across the pump and cylinder (Eq. 3.3b), which the pump
//!   must make up; the rod sinks at v_leak = C_ip·Δp/A1 when δ = 0. In the model's steady state
//!   a_1·ẏ = b·u + f, so f = −a_1·v_leak. Δp is the load pressure with the low side at charge
//!   pressure P0: Δp = (m·g − (A1 − A2)·P0)/A1 above the critical mass, (m·g − (A1 − A2)·P0)/A2
//!   below (m the nominal moving mass). Testbed at 142.8 kg added: Δp = 0.90 MPa,
//!   v_leak = 7.5 mm/s, f = −0.030 m/s² (the pump holds with δ = −f/b = 1.1%). Coulomb
//!   friction is left out of the prior: its sign follows the motion, so its mean is zero; the
//!   RLS picks up what remains.
//!
//! The projection box (unless `rls.projection` is given): each of a_k and b within
//! [nominal/F, nominal·F] with F = `projection_factor` (default 4, so b̂ ≥ b/4 > 0), and
//! |f| ≤ b_nominal/2, a disturbance that needs at most half of the displacement to hold.
//!
//! The RLS starts (n + 5)/λ_f after the filters (0.7 s by default), once their start-up
//! transient has left the regression ([`FilteredRegressorIdentifier::is_warming_up`]); until
//! then the law runs on the prior.
//!
//! # On the testbed (benchmarks/tests/thesis_hybrid.rs)
//!
//! On the Fig. 7.19 episode (142.8 kg added, 50 Hz, sensor noise) the RMS tracking error is
//! 3.0 mm against 41.6 mm for `p`; over the last 20 s â, b̂, f̂ settle at 3.94 1/s, 2.56 m/s²,
//! −0.029 m/s² (within 3% of the plant's 1/τ_p, K/τ_p, −a·v_leak, and the same to four digits
//! from a prior off by 2× in a and 2.5× in b) with spreads of 1%, 1% and 5%
//! (Figs. 7.22–7.23). The third-order model does not settle (spreads 12–18%, Figs. 7.25–7.26;
//! 35–50% with the clamp instead of the default projection); its errors, like the
//! second-order model's, gather at velocity reversals, and without the plant's static and
//! Coulomb friction both effects vanish.
//!
//! # Near the critical mass with `vl`
//!
//! On the plant s(s + a)·y = b·u + f the law of the estimate (â, b̂) leaves the error
//! polynomial s² + c1·s + c0 with c1 = a + (b/b̂)·(2p − â) and c0 = (b/b̂)·p²: the loop is stable
//! only while â < 2p + a·b̂/b, for the law's term â·ẏ/b̂ feeds the velocity back positively.
//!
//! With the clamp (`rls.projection_norm = "euclidean"`), on `critical-mass-68kg` (83.2 kg
//! total) `hybrid+vl` reaches the top end stop on 2 of the noise seeds 1–20 (2 and 11). The
//! RLS starts at 0.7 s while its filters still hold the start of the extension, where the rod
//! sticks until 0.62 s and the pump's flow leaves through the flow valves `vl` holds open at
//! rest, and at 0.86 s f̂ reaches the bound −b/2 of the prior box. On the constant-speed
//! extension that follows, ẏ, u and 1 are nearly collinear. The clamp sets f̂ on its bound and
//! leaves P as it is, so every update moves â and b̂ by what f̂ cannot take, instead of to the
//! constrained least-squares fit of the P⁻¹-weighted projection ([`crate::rls`], "Parameter
//! projection"). â runs up to its bound 16 1/s and b̂ down to its bound 0.66 m/s²; at
//! â = 12.6 1/s, c1 = −22 1/s (seed 11: −31 1/s), a closed-loop pole at +20 1/s (+30 1/s) on
//! the nominal model. The demand goes to full displacement and the rod hits the stop 0.3 s
//! after c1 turned negative. `hybrid` alone passes all 20 seeds there (it oscillates: the limit
//! cycle near the critical mass that `vl` removes).
//!
//! The default is therefore the P⁻¹-weighted projection (`"inverse-covariance"`), the thesis'
//! parameter projection of §8.3 (3) in the norm of the least-squares fit: f̂ still reaches its
//! bound on seeds 2, 11 and 16, but the projection moves â and b̂ with it to the constrained
//! fit: no seed of 1–20 hits an end stop and c1 stays ≥ 4.7 1/s on all of them. Both checked in
//! `benchmarks/tests/controller_failures.rs`.
//!
//! # Diagnostics
//!
//! `a_hat` (7.30) or `a1_hat`, `a0_hat` (7.31), `b_hat`, `f_hat`, `covariance_trace`,
//! `regression_target` (z, m/s² for n = 2: the filtered ÿ + λ_1·ẏ), `prediction_error`
//! (a-priori RLS error in z; Figs. 7.23, 7.26 compare the two), `rls_weight`, `rls_skipped`
//! (the RLS dead zone held the estimate), `rls_projected`, `rls_failures` (updates the estimator
//! rejected; the estimate was kept), `rls_active` (0 during the filters' warm-up,
//! [`FilteredRegressorIdentifier::is_warming_up`]), `velocity_m_per_s` (ẏ),
//! `acceleration_m_per_s2` (ÿ, n = 3),
//! `error_m`, `unsaturated_demand` (u), `displacement_demand` (δ after saturation and the
//! activation threshold: what the pump is asked for), `sampling_ratio`, `sampling_ok`,
//! `reference_bandwidth_hz`.

use crate::dead_zone::DeadZoneInverse;
use crate::rls::{Estimator, Projection, ProjectionNorm, Rls, RlsConfig, RlsError, Update};
use crate::{Command, Controller, ControllerError, Diagnostic, Measurement, PlantParams, Reference};
use nalgebra::{Matrix3, Matrix5, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// The model order n: 2 for Eq. 7.30 (default), 3 for Eq. 7.31 (the pump as second order).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "u8", into = "u8")]
pub enum ModelOrder {
    /// s(s + a)·y = b·u + f (Eq. 7.30).
    #[default]
    Second,
    /// s(s² + a1·s + a0)·y = b·u + f (Eq. 7.31).
    Third,
}

impl ModelOrder {
    /// n.
    pub fn n(self) -> usize {
        match self {
            Self::Second => 2,
            Self::Third => 3,
        }
    }

    /// Number of RLS parameters, n + 1.
    pub fn parameter_count(self) -> usize {
        self.n() + 1
    }
}

impl TryFrom<u8> for ModelOrder {
    type Error = String;
    fn try_from(n: u8) -> Result<Self, String> {
        match n {
            2 => Ok(Self::Second),
            3 => Ok(Self::Third),
            _ => Err(format!("model_order = {n}: must be 2 (Eq. 7.30) or 3 (Eq. 7.31)")),
        }
    }
}

impl From<ModelOrder> for u8 {
    fn from(m: ModelOrder) -> u8 {
        m.n() as u8
    }
}

/// Configuration of [`Hybrid`].
///
/// Fields missing from `rls` take hybrid's default estimator: [`RlsConfig`]'s own defaults
/// (square-root form, λ = 0.98, P(0) = 10³·I, trace limit 10⁴, no dead zone) except
/// `projection_norm`, which is `"inverse-covariance"` (the P⁻¹-weighted projection, module docs
/// "Near the critical mass with `vl`"), and `projection`, which, when absent, is the prior's box
/// described in the module docs. An `rls` table that sets some fields keeps these for the others.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HybridConfig {
    /// n = 2 (Eq. 7.30) or 3 (Eq. 7.31). Default 2, the model of Figs. 7.18–7.23.
    pub model_order: ModelOrder,
    /// p of the tracking-error dynamics (s + p)ⁿ·e = 0 [rad/s]. Default 3, "(s + 3)²" of §7.4.
    pub error_pole_rad_per_s: f64,
    /// λ_f of the identification filter Λ(s) = (s + λ_f)ⁿ (Eq. 7.18) [rad/s]. Default 10: about
    /// three times p and 2.5 times the nominal pump pole 1/τ_p = 4 rad/s, so the filter passes
    /// the band where a and b show while it removes the sensor noise (5 µm at 50 Hz) above it.
    pub filter_pole_rad_per_s: f64,
    /// ω_v of the state-variable filter ω_vⁿ/(s + ω_v)ⁿ that differentiates the measured
    /// position for the control law [rad/s]. Default 40: lag n/ω_v = 50 ms (2.5 periods at 50 Hz),
    /// 8° at p = 3 rad/s, while the 5 µm position noise of the testbed at 50 Hz leaves 0.06 mm/s
    /// of velocity noise (0.3% of the 0.05 m/s peak of the slow sine).
    pub velocity_filter_pole_rad_per_s: f64,
    /// The estimator ([`crate::rls`]): form, forgetting, P(0), covariance bound, dead zone,
    /// projection (default: the prior's box, in the P⁻¹-weighted norm). Default
    /// [`RlsConfig::default`] (λ = 0.98, 1 s of data at 50 Hz, the forgetting of the §7.2
    /// identification) with `projection_norm = "inverse-covariance"`; the fields given are
    /// read over that default.
    #[serde(deserialize_with = "rls_over_default")]
    pub rls: RlsConfig,
    /// F of the default projection box [nominal/F, nominal·F] for a_k and b [-]. Default 4.
    pub projection_factor: f64,
    /// |δ| below which no current is commanded [-] (see [`crate::dead_zone`]). Default 0.01.
    pub activation_threshold: f64,
}

impl HybridConfig {
    /// The identifier that [`Hybrid`] runs with this configuration for the nominal plant
    /// `prior`: model order, filter pole, RLS settings, θ̂(0) from the prior and (unless
    /// `rls.projection` is given) the prior's projection box. Running it beside another loop
    /// on the same data reproduces the identification of a `hybrid` of this configuration.
    pub fn identifier(&self, prior: &PlantParams) -> Result<FilteredRegressorIdentifier, ControllerError> {
        let factor = self.projection_factor;
        if !(factor > 1.0 && factor.is_finite()) {
            return Err(ControllerError::InvalidConfig {
                controller: "hybrid".into(),
                message: format!("projection_factor = {factor}: must be finite and greater than 1"),
            });
        }
        let nominal = ModelEstimate::nominal(prior, self.model_order)?;
        let mut rls = self.rls.clone();
        if rls.projection.is_none() {
            rls.projection = Some(prior_box(&nominal, factor, self.filter_pole_rad_per_s));
        }
        FilteredRegressorIdentifier::new(self.model_order, self.filter_pole_rad_per_s, &rls, &nominal)
    }
}

/// Hybrid's default estimator: the thesis' parameter projection (§8.3 (3)) in the
/// P⁻¹-weighted norm, which moves the parameters correlated with a clamped one to the
/// constrained least-squares fit (module docs, "Near the critical mass with `vl`").
fn default_rls() -> RlsConfig {
    RlsConfig {
        projection_norm: ProjectionNorm::InverseCovariance,
        ..RlsConfig::default()
    }
}

/// The `rls` table read over [`default_rls`], so that a table setting some fields keeps
/// hybrid's projection norm for the others.
fn rls_over_default<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<RlsConfig, D::Error> {
    use serde::de::Error;
    let given = serde_json::Value::deserialize(deserializer)?;
    let serde_json::Value::Object(given) = given else {
        return Err(D::Error::custom(format!(
            "rls: expected a table of RLS settings, got {given}"
        )));
    };
    let mut merged = serde_json::to_value(default_rls()).map_err(D::Error::custom)?;
    if let Some(fields) = merged.as_object_mut() {
        fields.extend(given);
    }
    serde_json::from_value(merged).map_err(D::Error::custom)
}

impl Default for HybridConfig {
    fn default() -> Self {
        Self {
            model_order: ModelOrder::Second,
            error_pole_rad_per_s: 3.0,
            filter_pole_rad_per_s: 10.0,
            velocity_filter_pole_rad_per_s: 40.0,
            rls: default_rls(),
            projection_factor: 4.0,
            activation_threshold: 0.01,
        }
    }
}

/// Model parameters (Eq. 7.30 or 7.31).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ModelEstimate {
    /// n.
    pub order: ModelOrder,
    /// (a_1, a_2): the coefficients of s·y and s²·y below the leading sⁿ. Eq. 7.30: a is
    /// `a[0]` (1/s), `a[1]` is unused (0). Eq. 7.31: a0 is `a[0]` (1/s²), a1 is `a[1]` (1/s).
    pub a: [f64; 2],
    /// b: gain from δ to y⁽ⁿ⁾ [m/sⁿ].
    pub b: f64,
    /// f: the constant disturbance [m/sⁿ].
    pub f: f64,
}

impl ModelEstimate {
    /// The nominal model of the prior (module docs, "Nominal prior").
    pub fn nominal(prior: &PlantParams, order: ModelOrder) -> Result<Self, ControllerError> {
        let invalid = |message: String| ControllerError::InvalidConfig {
            controller: "hybrid".into(),
            message,
        };
        let a1 = prior.cylinder.piston_area_m2();
        let a2 = prior.cylinder.annulus_area_m2();
        let tau = prior.pump.time_constant_s;
        let speed = prior.pump.max_displacement_m3_per_rev * prior.pump.shaft_speed_rpm / 60.0 / a1;
        if !(speed > 0.0 && speed.is_finite()) {
            return Err(invalid(format!(
                "prior: full-displacement rod speed D_max·n/60/A1 = {speed} m/s must be positive and finite"
            )));
        }
        if !(tau > 0.0 && tau.is_finite()) {
            return Err(invalid(format!(
                "prior: pump.time_constant_s = {tau} must be positive and finite"
            )));
        }
        let load =
            prior.load.moving_mass_kg() * prior.load.gravity_m_per_s2 - (a1 - a2) * prior.valves.charge_pressure_pa;
        let load_pressure = if load >= 0.0 { load / a1 } else { load / a2 };
        let leak_speed = prior.pump.cross_port_leakage_m3_per_s_pa * load_pressure / a1;
        Ok(match order {
            ModelOrder::Second => {
                let a = 1.0 / tau;
                Self {
                    order,
                    a: [a, 0.0],
                    b: speed * a,
                    f: -a * leak_speed,
                }
            }
            ModelOrder::Third => {
                let w = 2.0 / tau;
                Self {
                    order,
                    a: [w * w, 2.0 * w],
                    b: speed * w * w,
                    f: -w * w * leak_speed,
                }
            }
        })
    }

    /// The RLS parameters θ = [λ_{n−1} − a_{n−1}, …, λ_1 − a_1, b, f] for the filter of pole
    /// `filter_pole` (length n + 1, padded with 0 to 4).
    pub fn to_theta(&self, filter_pole: f64) -> [f64; 4] {
        let l = filter_coefficients(self.order.n(), filter_pole);
        match self.order {
            ModelOrder::Second => [l[1] - self.a[0], self.b, self.f, 0.0],
            ModelOrder::Third => [l[2] - self.a[1], l[1] - self.a[0], self.b, self.f],
        }
    }

    /// The model of RLS parameters `theta` (as [`Self::to_theta`] lays them out).
    pub fn from_theta(order: ModelOrder, theta: &[f64], filter_pole: f64) -> Self {
        let l = filter_coefficients(order.n(), filter_pole);
        match order {
            ModelOrder::Second => Self {
                order,
                a: [l[1] - theta[0], 0.0],
                b: theta[1],
                f: theta[2],
            },
            ModelOrder::Third => Self {
                order,
                a: [l[1] - theta[1], l[2] - theta[0]],
                b: theta[2],
                f: theta[3],
            },
        }
    }
}

/// [λ_0, λ_1, λ_2] of (s + pole)ⁿ = sⁿ + Σ λ_k s^k (unused entries 0).
fn filter_coefficients(n: usize, pole: f64) -> [f64; 3] {
    match n {
        2 => [pole * pole, 2.0 * pole, 0.0],
        _ => [pole * pole * pole, 3.0 * pole * pole, 3.0 * pole],
    }
}

/// (s + pole)ⁿ in companion form, with its exact discretization for a first-order-hold input.
///
/// States x = [w/Λ, s·w/Λ, …, s^(n−1)·w/Λ]: ẋ_i = x_{i+1}, ẋ_{n−1} = w − Σ λ_k x_k. Over a
/// period h with w(τ) = w0 + (w1 − w0)·τ/h, x(h) = Φ·x(0) + Γ0·w0 + Γ1·(w1 − w0), where
/// exp(h·[[A, B, 0], [0, 0, 1], [0, 0, 0]]) = [[Φ, Γ0, h·Γ1], …].
#[derive(Clone, Copy, Debug)]
struct StateVariableFilter {
    n: usize,
    lambda: [f64; 3],
    period_s: f64,
    /// Φ, Γ0 and Γ1, zero outside the first n rows and columns.
    phi: Matrix3<f64>,
    gamma0: Vector3<f64>,
    gamma1: Vector3<f64>,
}

impl StateVariableFilter {
    fn new(n: usize, pole: f64) -> Self {
        Self {
            n,
            lambda: filter_coefficients(n, pole),
            period_s: f64::NAN,
            phi: Matrix3::zeros(),
            gamma0: Vector3::zeros(),
            gamma1: Vector3::zeros(),
        }
    }

    /// λ_0, the DC gain of Λ.
    fn dc(&self) -> f64 {
        self.lambda[0]
    }

    /// Discretizes for period `h` (only when it changed).
    fn prepare(&mut self, h: f64) {
        if h == self.period_s {
            return;
        }
        let n = self.n;
        let mut m = Matrix5::zeros();
        for i in 0..n - 1 {
            m[(i, i + 1)] = h;
        }
        for k in 0..n {
            m[(n - 1, k)] = -self.lambda[k] * h;
        }
        m[(n - 1, n)] = h;
        m[(n, n + 1)] = h;
        let e = expm(&m);
        self.phi = Matrix3::from_fn(|i, j| if i < n && j < n { e[(i, j)] } else { 0.0 });
        self.gamma0 = Vector3::from_fn(|i, _| if i < n { e[(i, n)] } else { 0.0 });
        self.gamma1 = Vector3::from_fn(|i, _| if i < n { e[(i, n + 1)] / h } else { 0.0 });
        self.period_s = h;
    }

    /// The state of a filter that has seen the constant `w` forever.
    fn at_rest(&self, w: f64) -> [f64; 3] {
        [w / self.lambda[0], 0.0, 0.0]
    }

    /// Advances `x` over the prepared period with the input going linearly from `w0` to `w1`.
    fn step(&self, x: &mut [f64; 3], w0: f64, w1: f64) {
        // Γ0·w0 + Γ1·(w1 − w0), then Φ·x added onto it term by term.
        let mut next = self.gamma0 * w0 + self.gamma1 * (w1 - w0);
        next.gemv(1.0, &self.phi, &Vector3::from(*x), 1.0);
        *x = next.into();
    }
}

/// exp(M) of a 5×5 matrix by scaling and squaring with a degree-16 Taylor series (‖M/2^s‖ ≤ ½,
/// truncation below 1e-20).
fn expm(m: &Matrix5<f64>) -> Matrix5<f64> {
    // ‖M‖∞: the largest absolute row sum.
    let norm = m.abs().column_sum().max();
    let mut squarings = 0;
    let mut scale = 1.0;
    while norm * scale > 0.5 {
        scale *= 0.5;
        squarings += 1;
    }
    let a = m * scale;
    let (mut result, mut term) = (Matrix5::identity(), Matrix5::identity());
    for k in 1..=16 {
        term = term * a / k as f64;
        result += term;
    }
    for _ in 0..squarings {
        result = result * result;
    }
    result
}

/// The RLS of either model order (N = 3 or 4, no allocation, no dynamic dispatch).
#[derive(Clone, Debug)]
enum ModelRls {
    Second(Rls<3>),
    Third(Rls<4>),
}

impl ModelRls {
    fn update(&mut self, regressor: &[f64; 4], z: f64) -> Result<Update, RlsError> {
        match self {
            Self::Second(r) => r.update(&[regressor[0], regressor[1], regressor[2]], z),
            Self::Third(r) => r.update(regressor, z),
        }
    }
    fn parameters(&self) -> [f64; 4] {
        match self {
            Self::Second(r) => {
                let p = r.parameters();
                [p[0], p[1], p[2], 0.0]
            }
            Self::Third(r) => *r.parameters(),
        }
    }
    fn covariance_trace(&self) -> f64 {
        match self {
            Self::Second(r) => r.covariance_trace(),
            Self::Third(r) => r.covariance_trace(),
        }
    }
    fn last_update(&self) -> &Update {
        match self {
            Self::Second(r) => r.last_update(),
            Self::Third(r) => r.last_update(),
        }
    }
}

/// The identification part of §7.4 on its own: the filtered regressors of Eqs. 7.18–7.21 fed to
/// a sampled RLS (module docs). [`Hybrid`] runs one; it can also run beside any controller on the
/// same data (e.g. a third-order identifier on a loop closed with the second-order law).
#[derive(Clone, Debug)]
pub struct FilteredRegressorIdentifier {
    order: ModelOrder,
    filter_pole: f64,
    filter: StateVariableFilter,
    y_state: [f64; 3],
    u_state: [f64; 3],
    last_y: f64,
    started: bool,
    /// Time since the filters started [s].
    elapsed_s: f64,
    initial: ModelRls,
    rls: ModelRls,
    regressor: [f64; 4],
    target: f64,
    failures: u64,
    last_error: Option<RlsError>,
}

impl FilteredRegressorIdentifier {
    /// An identifier of model `order` with filter pole λ_f = `filter_pole_rad_per_s`, estimator
    /// `rls` and θ̂(0) from `initial` (projection box, if any, in `rls.projection`).
    pub fn new(
        order: ModelOrder,
        filter_pole_rad_per_s: f64,
        rls: &RlsConfig,
        initial: &ModelEstimate,
    ) -> Result<Self, ControllerError> {
        let invalid = |message: String| ControllerError::InvalidConfig {
            controller: "hybrid".into(),
            message,
        };
        if !(filter_pole_rad_per_s > 0.0 && filter_pole_rad_per_s.is_finite()) {
            return Err(invalid(format!(
                "filter_pole_rad_per_s = {filter_pole_rad_per_s}: must be positive and finite"
            )));
        }
        if initial.order != order {
            return Err(invalid(format!(
                "initial model of order {} for an identifier of order {}",
                initial.order.n(),
                order.n()
            )));
        }
        let theta = initial.to_theta(filter_pole_rad_per_s);
        let rls_error = |e: RlsError| invalid(format!("rls: {e}"));
        let estimator = match order {
            ModelOrder::Second => {
                ModelRls::Second(Rls::from_config(rls, [theta[0], theta[1], theta[2]]).map_err(rls_error)?)
            }
            ModelOrder::Third => ModelRls::Third(Rls::from_config(rls, theta).map_err(rls_error)?),
        };
        Ok(Self {
            order,
            filter_pole: filter_pole_rad_per_s,
            filter: StateVariableFilter::new(order.n(), filter_pole_rad_per_s),
            y_state: [0.0; 3],
            u_state: [0.0; 3],
            last_y: 0.0,
            started: false,
            elapsed_s: 0.0,
            initial: estimator.clone(),
            rls: estimator,
            regressor: [0.0; 4],
            target: 0.0,
            failures: 0,
            last_error: None,
        })
    }

    /// Back to θ̂(0), P(0) and filters that wait for their first sample.
    pub fn reset(&mut self) {
        self.rls = self.initial.clone();
        self.started = false;
        self.regressor = [0.0; 4];
        self.target = 0.0;
        self.failures = 0;
        self.last_error = None;
    }

    /// Takes the sample `y_m` of the position at the end of a period of length `dt_s` over which
    /// the demand `u_held` was applied (ZOH). The first call only starts the filters at rest
    /// (as if y had been at `y_m` and u at `u_held` forever) and returns `None`; later calls
    /// advance them exactly, update the RLS and return what it did (`None` while
    /// [`Self::is_warming_up`]; on an estimator error the estimate is kept and the error is
    /// counted, see [`Self::failures`]).
    pub fn update(&mut self, y_m: f64, u_held: f64, dt_s: f64) -> Option<Update> {
        if !self.started || dt_s.is_nan() || dt_s <= 0.0 {
            self.y_state = self.filter.at_rest(y_m);
            self.u_state = self.filter.at_rest(u_held);
            self.last_y = y_m;
            self.started = true;
            self.elapsed_s = 0.0;
            return None;
        }
        self.filter.prepare(dt_s);
        self.filter.step(&mut self.y_state, self.last_y, y_m);
        // ZOH: u_held over the whole period (not a ramp from the previous demand).
        self.filter.step(&mut self.u_state, u_held, u_held);
        self.last_y = y_m;
        let dc = self.filter.dc();
        let n = self.order.n();
        // φ = [ȳ_{n−1}, …, ȳ_1, ū, 1], z = λ_0·(y − ȳ_0) (Eq. 7.21, a_0 = 0 moved left).
        for k in 1..n {
            self.regressor[n - 1 - k] = dc * self.y_state[k];
        }
        self.regressor[n - 1] = dc * self.u_state[0];
        self.regressor[n] = 1.0;
        self.target = dc * (y_m - dc * self.y_state[0]);
        self.elapsed_s += dt_s;
        if self.is_warming_up() {
            return None;
        }
        match self.rls.update(&self.regressor, self.target) {
            Ok(u) => Some(u),
            Err(e) => {
                self.failures += 1;
                self.last_error = Some(e);
                None
            }
        }
    }

    /// The filters started less than (n + 5)/λ_f ago (0.7 s for n = 2 and λ_f = 10 rad/s): the
    /// RLS waits while the filters' start-up transient, which decays like tⁿ⁻¹·e^(−λ_f·t), is
    /// still in the regression. (The filters start at rest, as if y and u had always been
    /// constant; a plant that is not at equilibrium then, like the rod sinking under gravity
    /// at δ = 0, breaks the identity 7.19 for that long, and an alert P(0) would fold the
    /// transient into f̂.)
    pub fn is_warming_up(&self) -> bool {
        self.elapsed_s * self.filter_pole < (self.order.n() + 5) as f64
    }

    /// The current estimate as model parameters.
    pub fn estimate(&self) -> ModelEstimate {
        ModelEstimate::from_theta(self.order, &self.rls.parameters(), self.filter_pole)
    }

    /// θ̂ (length n + 1, padded with 0 to 4).
    pub fn parameters(&self) -> [f64; 4] {
        self.rls.parameters()
    }

    /// tr P.
    pub fn covariance_trace(&self) -> f64 {
        self.rls.covariance_trace()
    }

    /// What the last successful RLS update did.
    pub fn last_update(&self) -> &Update {
        self.rls.last_update()
    }

    /// The last regressor φ (padded with 0 to 4) and target z.
    pub fn regression(&self) -> ([f64; 4], f64) {
        (self.regressor, self.target)
    }

    /// Updates the estimator rejected since the reset, and the last such error.
    pub fn failures(&self) -> (u64, Option<&RlsError>) {
        (self.failures, self.last_error.as_ref())
    }
}

/// The hybrid adaptive controller of §7.4.
#[derive(Clone, Debug)]
pub struct Hybrid {
    config: HybridConfig,
    dead_zone: DeadZoneInverse,
    identifier: FilteredRegressorIdentifier,
    differentiator: StateVariableFilter,
    differentiator_state: [f64; 3],
    last_position_m: f64,
    /// δ applied over the period that ends at the next update.
    applied_fraction: f64,
    last_reference_acceleration: Option<f64>,
    /// Exponential means of ẏ_d² and ÿ_d² (reference bandwidth).
    reference_power: [f64; 2],
    started: bool,
    terms: Terms,
}

/// The terms of the last update.
#[derive(Clone, Copy, Debug, Default)]
struct Terms {
    estimate: ModelEstimate,
    velocity: f64,
    acceleration: f64,
    error_m: f64,
    unsaturated: f64,
    fraction: f64,
    sampling_ratio: f64,
    reference_bandwidth_hz: f64,
}

/// Window of the reference-bandwidth estimate [s].
const REFERENCE_WINDOW_S: f64 = 10.0;

impl Hybrid {
    /// A `hybrid` controller for the nominal plant `prior`.
    pub fn new(config: HybridConfig, prior: &PlantParams) -> Result<Self, ControllerError> {
        let invalid = |message: String| ControllerError::InvalidConfig {
            controller: "hybrid".into(),
            message,
        };
        for (field, value) in [
            ("error_pole_rad_per_s", config.error_pole_rad_per_s),
            ("velocity_filter_pole_rad_per_s", config.velocity_filter_pole_rad_per_s),
        ] {
            if !(value > 0.0 && value.is_finite()) {
                return Err(invalid(format!("{field} = {value}: must be positive and finite")));
            }
        }
        let threshold = config.activation_threshold;
        if !(0.0..1.0).contains(&threshold) {
            return Err(invalid(format!(
                "activation_threshold = {threshold}: must be in [0, 1)"
            )));
        }
        let order = config.model_order;
        let nominal = ModelEstimate::nominal(prior, order)?;
        let identifier = config.identifier(prior)?;
        Ok(Self {
            dead_zone: DeadZoneInverse::from_prior(prior, threshold),
            identifier,
            differentiator: StateVariableFilter::new(order.n(), config.velocity_filter_pole_rad_per_s),
            differentiator_state: [0.0; 3],
            last_position_m: 0.0,
            applied_fraction: 0.0,
            last_reference_acceleration: None,
            reference_power: [0.0; 2],
            started: false,
            terms: Terms {
                estimate: nominal,
                ..Terms::default()
            },
            config,
        })
    }

    /// The current model estimate.
    pub fn estimate(&self) -> ModelEstimate {
        self.identifier.estimate()
    }

    /// The identifier (regression, covariance, failures).
    pub fn identifier(&self) -> &FilteredRegressorIdentifier {
        &self.identifier
    }
}

/// The default projection box around the nominal model (module docs).
fn prior_box(nominal: &ModelEstimate, factor: f64, filter_pole: f64) -> Projection {
    let lo = |x: f64| (x / factor).min(x * factor);
    let hi = |x: f64| (x / factor).max(x * factor);
    let f_max = 0.5 * nominal.b.abs();
    let l = filter_coefficients(nominal.order.n(), filter_pole);
    // θ_a = λ − a is decreasing in a.
    let (lower, upper) = match nominal.order {
        ModelOrder::Second => (
            vec![l[1] - hi(nominal.a[0]), lo(nominal.b), -f_max],
            vec![l[1] - lo(nominal.a[0]), hi(nominal.b), f_max],
        ),
        ModelOrder::Third => (
            vec![l[2] - hi(nominal.a[1]), l[1] - hi(nominal.a[0]), lo(nominal.b), -f_max],
            vec![l[2] - lo(nominal.a[1]), l[1] - lo(nominal.a[0]), hi(nominal.b), f_max],
        ),
    };
    Projection { lower, upper }
}

impl Controller for Hybrid {
    fn name(&self) -> String {
        "hybrid".into()
    }

    fn reset(&mut self) {
        self.identifier.reset();
        self.differentiator_state = [0.0; 3];
        self.applied_fraction = 0.0;
        self.last_reference_acceleration = None;
        self.reference_power = [0.0; 2];
        self.started = false;
        self.terms = Terms {
            estimate: self.identifier.estimate(),
            ..Terms::default()
        };
    }

    fn update(&mut self, measurement: &Measurement, reference: &Reference, dt_s: f64) -> Command {
        let y = measurement.position_m;
        let n = self.config.model_order.n();
        // Identification on the period that just ended (u held over it), then the derivatives.
        self.identifier.update(y, self.applied_fraction, dt_s);
        if self.started && dt_s > 0.0 {
            self.differentiator.prepare(dt_s);
            self.differentiator
                .step(&mut self.differentiator_state, self.last_position_m, y);
        } else {
            self.differentiator_state = self.differentiator.at_rest(y);
        }
        self.last_position_m = y;
        let dc = self.differentiator.dc();
        let velocity = dc * self.differentiator_state[1];
        let acceleration = if n == 3 { dc * self.differentiator_state[2] } else { 0.0 };

        // Reference bandwidth for the Thm 7.2 check.
        let jerk = match self.last_reference_acceleration {
            Some(last) if dt_s > 0.0 => (reference.acceleration_m_per_s2 - last) / dt_s,
            _ => 0.0,
        };
        self.last_reference_acceleration = Some(reference.acceleration_m_per_s2);
        let w = if dt_s > 0.0 {
            -(-dt_s / REFERENCE_WINDOW_S).exp_m1()
        } else {
            0.0
        };
        self.reference_power[0] += w * (reference.velocity_m_per_s.powi(2) - self.reference_power[0]);
        self.reference_power[1] += w * (reference.acceleration_m_per_s2.powi(2) - self.reference_power[1]);
        let reference_bandwidth_hz = if self.reference_power[0] > 1e-12 {
            (self.reference_power[1] / self.reference_power[0]).sqrt() / TAU
        } else {
            0.0
        };
        let f0 = reference_bandwidth_hz
            .max(self.config.error_pole_rad_per_s / TAU)
            .max(self.config.filter_pole_rad_per_s / TAU);
        let sampling_ratio = if dt_s > 0.0 { 1.0 / (dt_s * f0) } else { 0.0 };

        // Certainty-equivalence law with (s + p)ⁿ e = 0.
        let est = self.identifier.estimate();
        let p = self.config.error_pole_rad_per_s;
        let error = reference.position_m - y;
        let unsaturated = match n {
            2 => {
                (reference.acceleration_m_per_s2
                    + 2.0 * p * (reference.velocity_m_per_s - velocity)
                    + p * p * error
                    + est.a[0] * velocity
                    - est.f)
                    / est.b
            }
            _ => {
                (jerk
                    + 3.0 * p * (reference.acceleration_m_per_s2 - acceleration)
                    + 3.0 * p * p * (reference.velocity_m_per_s - velocity)
                    + p * p * p * error
                    + est.a[1] * acceleration
                    + est.a[0] * velocity
                    - est.f)
                    / est.b
            }
        };
        let unsaturated = if unsaturated.is_finite() { unsaturated } else { 0.0 };
        let clamped = unsaturated.clamp(-1.0, 1.0);
        let current = self.dead_zone.current_ma(clamped);
        self.applied_fraction = if current == 0.0 { 0.0 } else { clamped };
        self.started = true;
        self.terms = Terms {
            estimate: est,
            velocity,
            acceleration,
            error_m: error,
            unsaturated,
            fraction: self.applied_fraction,
            sampling_ratio,
            reference_bandwidth_hz,
        };
        Command {
            pump_current_ma: current,
            ..Command::default()
        }
    }

    fn config(&self) -> serde_json::Value {
        serde_json::to_value(&self.config).unwrap_or_default()
    }

    fn diagnostics(&self, out: &mut Vec<Diagnostic>) {
        let t = &self.terms;
        match t.estimate.order {
            ModelOrder::Second => out.push(("a_hat", t.estimate.a[0])),
            ModelOrder::Third => {
                out.push(("a1_hat", t.estimate.a[1]));
                out.push(("a0_hat", t.estimate.a[0]));
            }
        }
        out.push(("b_hat", t.estimate.b));
        out.push(("f_hat", t.estimate.f));
        let update = self.identifier.last_update();
        out.push(("covariance_trace", self.identifier.covariance_trace()));
        out.push(("regression_target", self.identifier.regression().1));
        out.push(("prediction_error", update.prediction_error));
        out.push(("rls_weight", update.weight));
        out.push(("rls_skipped", f64::from(u8::from(update.skipped))));
        out.push(("rls_projected", f64::from(u8::from(update.projected))));
        out.push(("rls_failures", self.identifier.failures().0 as f64));
        out.push(("rls_active", f64::from(u8::from(!self.identifier.is_warming_up()))));
        out.push(("velocity_m_per_s", t.velocity));
        if t.estimate.order == ModelOrder::Third {
            out.push(("acceleration_m_per_s2", t.acceleration));
        }
        out.push(("error_m", t.error_m));
        out.push(("unsaturated_demand", t.unsaturated));
        out.push(("displacement_demand", t.fraction));
        out.push(("sampling_ratio", t.sampling_ratio));
        out.push(("sampling_ok", f64::from(u8::from(t.sampling_ratio > 4.0))));
        out.push(("reference_bandwidth_hz", t.reference_bandwidth_hz));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use valveless_env::config;

    /// RK4 on ẋ = f(x, t) from t0 over h in `steps` substeps.
    fn rk4<const M: usize>(x: &mut [f64; M], t0: f64, h: f64, steps: usize, f: impl Fn(&[f64; M], f64) -> [f64; M]) {
        let dt = h / steps as f64;
        for k in 0..steps {
            let t = t0 + k as f64 * dt;
            let add = |x: &[f64; M], d: &[f64; M], s: f64| {
                let mut y = *x;
                y.iter_mut().zip(d).for_each(|(y, d)| *y += s * d);
                y
            };
            let k1 = f(x, t);
            let k2 = f(&add(x, &k1, dt / 2.0), t + dt / 2.0);
            let k3 = f(&add(x, &k2, dt / 2.0), t + dt / 2.0);
            let k4 = f(&add(x, &k3, dt), t + dt);
            for i in 0..M {
                x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
    }

    #[test]
    fn discretization_is_exact_for_a_ramp_input() {
        // (s + 10)³ with w going 0.3 → −0.7 over 20 ms, from a non-rest state: the matrix
        // exponential agrees with 10⁴ RK4 steps to round-off.
        let mut f = StateVariableFilter::new(3, 10.0);
        f.prepare(0.02);
        let mut x = [1e-3, -2e-2, 0.5];
        let mut reference = x;
        f.step(&mut x, 0.3, -0.7);
        let l = f.lambda;
        let mut r3 = [reference[0], reference[1], reference[2]];
        rk4(&mut r3, 0.0, 0.02, 10_000, |x, t| {
            let w = 0.3 + (-0.7 - 0.3) * t / 0.02;
            [x[1], x[2], w - l[0] * x[0] - l[1] * x[1] - l[2] * x[2]]
        });
        reference = r3;
        for i in 0..3 {
            assert!(
                (x[i] - reference[i]).abs() < 1e-12 * (1.0 + reference[i].abs()),
                "{x:?} vs {reference:?}"
            );
        }
    }

    /// Samples of a linear plant of model `order` with parameters `truth`, driven by a two-level
    /// two-frequency demand at 50 Hz; returns the identifier after `seconds`.
    fn identify(order: ModelOrder, truth: ModelEstimate, seconds: f64) -> FilteredRegressorIdentifier {
        let prior = config::preset("testbed").unwrap();
        let nominal = ModelEstimate::nominal(&prior, order).unwrap();
        let mut id = FilteredRegressorIdentifier::new(order, 10.0, &RlsConfig::default(), &nominal).unwrap();
        let dt = 0.02;
        let hold = -truth.f / truth.b;
        let demand = |k: usize| {
            let t = k as f64 * dt;
            let s1 = if (t / 1.3).fract() < 0.5 { 0.1 } else { -0.1 };
            let s2 = if (t / 0.37).fract() < 0.5 { 0.05 } else { -0.05 };
            hold + s1 + s2
        };
        // State [y, ẏ, ÿ]; ÿ unused for the second order.
        let mut x = [0.25, 0.0, 0.0];
        let mut u = 0.0;
        for k in 0..(seconds / dt) as usize {
            id.update(x[0], u, dt);
            u = demand(k);
            let (a, b, f) = (truth.a, truth.b, truth.f);
            rk4(&mut x, 0.0, dt, 50, |x, _| match order {
                ModelOrder::Second => [x[1], -a[0] * x[1] + b * u + f, 0.0],
                ModelOrder::Third => [x[1], x[2], -a[1] * x[2] - a[0] * x[1] + b * u + f],
            });
        }
        id
    }

    #[test]
    fn identifier_recovers_model_7_30() {
        let truth = ModelEstimate {
            order: ModelOrder::Second,
            a: [5.0, 0.0],
            b: 2.0,
            f: -0.05,
        };
        let est = identify(ModelOrder::Second, truth, 30.0).estimate();
        println!("{est:?}");
        assert!((est.a[0] - truth.a[0]).abs() < 0.02 * truth.a[0], "{est:?}");
        assert!((est.b - truth.b).abs() < 0.02 * truth.b, "{est:?}");
        assert!((est.f - truth.f).abs() < 0.03 * truth.f.abs(), "{est:?}");
    }

    #[test]
    fn identifier_recovers_model_7_31() {
        // The third-order identification is sound on a third-order plant: its failure on the
        // testbed (Figs. 7.25–7.26, benchmarks/tests/thesis_hybrid.rs) is not the algorithm's.
        let truth = ModelEstimate {
            order: ModelOrder::Third,
            a: [50.0, 14.0],
            b: 33.0,
            f: -0.5,
        };
        let est = identify(ModelOrder::Third, truth, 30.0).estimate();
        println!("{est:?}");
        assert!((est.a[0] - truth.a[0]).abs() < 0.02 * truth.a[0], "{est:?}");
        assert!((est.a[1] - truth.a[1]).abs() < 0.02 * truth.a[1], "{est:?}");
        assert!((est.b - truth.b).abs() < 0.02 * truth.b, "{est:?}");
        assert!((est.f - truth.f).abs() < 0.03 * truth.f.abs(), "{est:?}");
    }

    #[test]
    fn hybrid_nominal_prior_of_the_testbed() {
        // Module docs: a = 1/τ_p, b = K/τ_p, f = −a·C_ip·Δp/A1 at 142.8 kg added.
        let mut prior = config::preset("testbed").unwrap();
        prior.load.added_mass_kg = 142.8;
        let m = ModelEstimate::nominal(&prior, ModelOrder::Second).unwrap();
        let speed = 45e-6 * 1000.0 / 60.0 / prior.cylinder.piston_area_m2();
        assert!(
            (m.a[0] - 4.0).abs() < 1e-12 && (m.b - speed * 4.0).abs() < 1e-12,
            "{m:?}"
        );
        assert!((m.b - 2.632).abs() < 1e-3, "{m:?}");
        assert!((m.f + 0.0299).abs() < 5e-4, "{m:?}");
        assert!((-m.f / m.b - 0.0114).abs() < 2e-4, "holding demand {}", -m.f / m.b);
        let m3 = ModelEstimate::nominal(&prior, ModelOrder::Third).unwrap();
        assert_eq!((m3.a[1], m3.a[0]), (16.0, 64.0));
        // Same static gain b/a_1 and the same holding demand −f/b.
        assert!((m3.b / m3.a[0] - m.b / m.a[0]).abs() < 1e-12);
        assert!((m3.f / m3.b - m.f / m.b).abs() < 1e-12);
        let theta = m.to_theta(10.0);
        assert_eq!(theta[0], 20.0 - 4.0);
        assert_eq!(ModelEstimate::from_theta(ModelOrder::Second, &theta, 10.0), m);
        let theta3 = m3.to_theta(10.0);
        assert_eq!((theta3[0], theta3[1]), (30.0 - 16.0, 300.0 - 64.0));
        assert_eq!(ModelEstimate::from_theta(ModelOrder::Third, &theta3, 10.0), m3);
    }

    #[test]
    fn hybrid_config_defaults_round_trip_and_bad_input_is_named() {
        let prior = config::preset("testbed").unwrap();
        let c: HybridConfig = serde_json::from_value(serde_json::json!({})).unwrap();
        assert_eq!(c, HybridConfig::default());
        let json = serde_json::to_value(&c).unwrap();
        assert_eq!(json["model_order"], 2);
        assert_eq!(serde_json::from_value::<HybridConfig>(json).unwrap(), c);
        let c: HybridConfig = serde_json::from_value(serde_json::json!({"model_order": 3})).unwrap();
        assert_eq!(c.model_order, ModelOrder::Third);
        let err = serde_json::from_value::<HybridConfig>(serde_json::json!({"model_order": 4}))
            .unwrap_err()
            .to_string();
        assert!(err.contains("model_order = 4"), "{err}");
        let err = serde_json::from_value::<HybridConfig>(serde_json::json!({"pole": 3}))
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown field `pole`"), "{err}");
        for (field, value) in [
            ("error_pole_rad_per_s", -1.0),
            ("filter_pole_rad_per_s", 0.0),
            ("velocity_filter_pole_rad_per_s", -5.0),
            ("projection_factor", 1.0),
            ("activation_threshold", 1.0),
        ] {
            let mut json = serde_json::to_value(HybridConfig::default()).unwrap();
            json[field] = serde_json::json!(value);
            let config: HybridConfig = serde_json::from_value(json).unwrap();
            let err = Hybrid::new(config, &prior).unwrap_err().to_string();
            assert!(err.contains(field), "{field}: {err}");
        }
        let err = crate::make("hybrid", &prior, &serde_json::json!({"rls": {"forgetting": 1.5}}))
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("forgetting"), "{err}");
        // A partial `rls` table keeps hybrid's projection norm; an explicit one is taken.
        let c: HybridConfig = serde_json::from_value(serde_json::json!({"rls": {"forgetting": 0.99}})).unwrap();
        assert_eq!(
            (c.rls.forgetting, c.rls.projection_norm),
            (0.99, ProjectionNorm::InverseCovariance)
        );
        let c: HybridConfig =
            serde_json::from_value(serde_json::json!({"rls": {"projection_norm": "euclidean"}})).unwrap();
        assert_eq!(c.rls.projection_norm, ProjectionNorm::Euclidean);
        let err = serde_json::from_value::<HybridConfig>(serde_json::json!({"rls": {"forgeting": 0.99}}))
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown field `forgeting`"), "{err}");
        let err = serde_json::from_value::<HybridConfig>(serde_json::json!({"rls": 3}))
            .unwrap_err()
            .to_string();
        assert!(err.contains("rls: expected a table"), "{err}");
        let c = crate::make("hybrid+vl", &prior, &serde_json::json!({"hybrid": {"model_order": 3}})).unwrap();
        assert_eq!(c.name(), "hybrid+vl");
        assert_eq!(c.config()["hybrid"]["model_order"], 3);
    }

    #[test]
    fn hybrid_error_decays_as_s_plus_3_squared_on_model_7_30() {
        // On the plant 7.30 itself (the prior's model, no noise), the closed loop from an initial
        // error of 10 mm follows (s + 3)²·e = 0, e(t) = (1 + 3t)·e^(−3t)·e(0), up to the ZOH,
        // the 50 ms lag of the differentiating filter and the identification's ~1% bias.
        let prior = config::preset("testbed").unwrap();
        let config = HybridConfig {
            activation_threshold: 0.0,
            ..HybridConfig::default()
        };
        let mut c = Hybrid::new(config, &prior).unwrap();
        let m = ModelEstimate::nominal(&prior, ModelOrder::Second).unwrap();
        let dt = 0.02;
        let target = 0.26;
        let reference = Reference {
            position_m: target,
            ..Reference::default()
        };
        let mut x = [0.25, 0.0];
        let mut worst: f64 = 0.0;
        let mut diagnostics = Vec::new();
        for k in 0..=150 {
            let t = k as f64 * dt;
            let e = target - x[0];
            let ideal = (1.0 + 3.0 * t) * (-3.0 * t).exp() * 0.01;
            worst = worst.max((e - ideal).abs());
            let measurement = Measurement {
                time_s: t,
                position_m: x[0],
                ..Measurement::default()
            };
            let u = prior.pump_dead_zone(c.update(&measurement, &reference, dt).pump_current_ma);
            rk4(&mut x, 0.0, dt, 20, |x, _| [x[1], -m.a[0] * x[1] + m.b * u + m.f]);
        }
        println!(
            "largest deviation from (1 + 3t)·e^(−3t)·e(0) over 3 s: {:.3} mm",
            worst * 1e3
        );
        assert!(worst < 5e-4, "{worst}");
        assert!((target - x[0]).abs() < 3e-4, "error after 3 s {}", target - x[0]);
        diagnostics.clear();
        c.diagnostics(&mut diagnostics);
        let get = |name: &str| diagnostics.iter().find(|(n, _)| *n == name).unwrap().1;
        assert_eq!(get("sampling_ok"), 1.0);
        assert!((get("sampling_ratio") - 50.0 * TAU / 10.0).abs() < 1e-9);
        assert!(get("b_hat") > 0.0);
    }
}
