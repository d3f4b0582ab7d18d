//! Recursive least squares (RLS) estimators of §6.4–6.5: the standard form, the square-root
//! (QR) form, the dead zone and relative dead zone, parameter projection and a covariance bound.
//!
//! # Symbols
//!
//! Used throughout this module and its submodules, and nowhere else in the crate:
//!
//! | symbol | code | meaning |
//! |---|---|---|
//! | n | — | update index (one sample) |
//! | θ ∈ ℝᴺ | `parameters` | the parameter estimate θ̂(n) |
//! | φ ∈ ℝᴺ | `regressor` | the regressor, so that the model reads y(n) = φ(n)ᵀθ + disturbance |
//! | y | `measurement` | the measured output |
//! | e, ξ | `prediction_error` | the a-priori error e(n) = ξ(n) = y(n) − φ(n)ᵀθ̂(n−1) |
//! | P ∈ ℝᴺˣᴺ | `covariance` | the covariance P(n) (inverse of the weighted information) |
//! | S | `factor` | the lower-triangular square root of P with positive diagonal, P = S·Sᵀ (Eq. 6.19) |
//! | λ ∈ (0, 1] | `forgetting` | the forgetting factor |
//! | k ∈ ℝᴺ | — | the gain, θ̂(n) = θ̂(n−1) + k(n)·e(n) |
//! | w ≥ 0 | `weight` | the weight of a sample given by the dead zone (a(n−1) of Eq. 6.26, λ(n) of Eq. 6.30) |
//!
//! For model 7.11, `b z⁻¹/(1 + a1 z⁻¹ + a2 z⁻²)`, θ = [a1, a2, b] and
//! φ(n) = [−y(n−1), −y(n−2), u(n−1)].
//!
//! # Algorithms
//!
//! **Standard RLS** with exponential forgetting (§6.4, [`StandardRls`]), for a sample of weight w:
//!
//! ```text
//! k(n) = λ⁻¹·w·P(n−1)φ(n) / (1 + λ⁻¹·w·φ(n)ᵀP(n−1)φ(n))
//! ξ(n) = y(n) − θ̂(n−1)ᵀφ(n)
//! θ̂(n) = θ̂(n−1) + k(n)·ξ(n)
//! P(n) = λ⁻¹·P(n−1) − λ⁻¹·k(n)·φ(n)ᵀP(n−1)
//! ```
//!
//! With w = 1 these are the equations of §6.4 as printed; w ≠ 1 is the sample weighting of the
//! dead zones below. The P update is computed as printed, so round-off makes P asymmetric.
//!
//! **Square-root (QR) RLS** (Eqs. 6.19–6.21, 6.31–6.32, [`SquareRootRls`]) propagates S instead
//! of P. An orthogonal Θ(n) takes the pre-array to a lower-triangular post-array,
//!
//! ```text
//! [ 1   λ^(−1/2)·φ(n)ᵀS(n−1) ]           [ γ^(−1/2)(n)            0    ]
//! [ 0   λ^(−1/2)·S(n−1)      ] · Θ(n)  =  [ g(n)·γ^(−1/2)(n)     S(n)  ]
//! ```
//!
//! and θ̂(n) = θ̂(n−1) + [g(n)γ^(−1/2)(n)]·[γ^(−1/2)(n)]⁻¹·ξ(n) (Eq. 6.20). Equating the products of
//! each side with its own transpose gives γ⁻¹ = 1 + λ⁻¹φᵀPφ, gγ^(−1/2)·γ^(−1/2) = λ⁻¹Pφ and
//! S(n)S(n)ᵀ = P(n) of the standard form (Eq. 6.32), so both forms compute the same estimate in
//! exact arithmetic; the square-root form keeps P = SSᵀ symmetric and non-negative definite by
//! construction. Θ is a sequence of Givens rotations by default, or the Householder reflections
//! of Eq. 6.21 ([`Rotation`]); by Fact 1 of §6.4 the post-array (lower triangular, positive
//! diagonal) is unique, so both give the same S up to round-off.
//!
//! **Weighted samples** (Lemmas 6.2, 6.4): a sample of weight w enters the square-root form as
//! φ' = √w·φ, y' = √w·y, which reproduces the standard form's weighted update exactly. A sample
//! of weight 0 is skipped: θ̂ and P stay as they are and **no forgetting is applied**, so the
//! covariance does not wind up while the dead zone holds the estimate.
//!
//! **Dead zone** (Eqs. 6.25–6.26, [`DeadZone::Absolute`]): w = 1 if e²/(1 + φᵀP(n−1)φ) > Δ²,
//! else 0. Lemma 6.1: lim sup e²/(1 + φᵀPφ) ≤ Δ² when |disturbance| ≤ Δ.
//!
//! **Relative dead zone** (Eqs. 6.27–6.30, [`DeadZone::Relative`]):
//!
//! ```text
//! ρ(n) = max(σ0·ρ(n−1), |vᵀφ(n)|)                  (the decaying sup of Eq. 6.27, x = φ)
//! m(n) = β·(ε·ρ(n) + ε0)                            (6.28)
//! f(g, e) = e − g if e > g;  0 if |e| ≤ g;  e + g if e < −g      (6.29)
//! w(n) = α/(1 + φᵀP(n−1)φ) · f(√(1+α)·m(n), e)/e   (w = 0 if e = 0)   (6.30)
//! ```
//!
//! Lemma 6.3: θ̂ stays bounded and θ̂(n) − θ̂(n−1) → 0. The thesis states Lemmas 6.1 and 6.3
//! without forgetting (λ = 1), and their proofs do not carry over to λ < 1 as they stand; the test
//! `dead_zones_stop_parameter_drift_under_bounded_disturbance` shows both properties with
//! λ = 0.98, where plain RLS drifts without bound.
//!
//! **Covariance bound** ([`CovarianceBound`]): with λ < 1, a direction of the parameter space
//! that the regressor does not excite has its P eigenvalue multiplied by exactly 1/λ each update
//! (windup; 0.98⁻¹ per step is ×57 in 200 steps), until P overflows or the first excitation
//! causes a huge parameter jump. The default bound scales P (S by the square root) so that
//! tr P ≤ `max_trace`; covariance resetting (P ← P(0) when tr P exceeds the limit) is the
//! alternative. Both apply after the update and act identically in both forms.
//!
//! **Parameter projection** ([`Projection`], [`ProjectionNorm`]): after each update that leaves θ̂
//! outside the box lower ≤ θ ≤ upper, θ̂ is taken back onto it; P is left as is. By default
//! ([`ProjectionNorm::Euclidean`]) it is clamped component-wise, the Euclidean projection onto the
//! box. The projection that keeps the convergence properties of RLS is the one in the
//! P⁻¹-weighted norm ([`ProjectionNorm::InverseCovariance`]), argmin over the box of
//! (θ − θ̂)ᵀP⁻¹(θ − θ̂): it never increases the P⁻¹-weighted distance to a θ* inside the box, on
//! which the proofs rest. The two coincide when P is diagonal (or the clamped parameters are
//! uncorrelated with the others in P); otherwise the weighted projection also moves the correlated
//! parameters, and the clamp, which does not, can increase that distance (in 12% of random cases
//! of the test `weighted_projection_never_increases_the_weighted_distance_to_a_point_in_the_box`),
//! although never the Euclidean one.
//!
//! The weighted projection is a small quadratic program, solved by an active set C of
//! components held at a bound. With θ_C fixed, the minimizer over the free components F is
//!
//! ```text
//! θ_F = θ̂_F + P_FC·z,   P_CC·z = θ_C − θ̂_C
//! ```
//!
//! and z = P⁻¹(θ − θ̂) on C (zero on F) holds the Lagrange multipliers of the fixed bounds. C starts
//! as the components outside the box; each step adds the free components that left it, or else
//! releases the fixed one whose multiplier has the wrong sign (z < 0 at a lower bound, > 0 at an
//! upper one), until neither happens: the KKT point, the unique minimizer. The square-root form
//! forms P = S·Sᵀ for it (only when θ̂ left the box). If a P_CC is numerically singular (a Cholesky
//! pivot below 10⁻¹² of its largest diagonal entry) or C has not settled after 4N steps, the
//! clamp stands in. No allocation; at most 4N + 1 Cholesky factorizations of N × N (P_CC with the
//! identity on F).
//!
//! # Bad input and numerical breakdown
//!
//! An update with a non-finite φ or y returns [`RlsError::NonFinite`] and changes nothing. So does
//! an update in which e, φᵀPφ or the result overflows (|φ| beyond ~10¹⁵⁰ for P ~ 1; both forms
//! alike, although the square-root form alone could carry on). The standard form checks after
//! every update that the symmetric part of P has a Cholesky factor and returns
//! [`RlsError::CovarianceNotPositiveDefinite`] otherwise, again leaving the state unchanged; the
//! square-root form checks that S keeps a positive, finite diagonal.
//!
//! # Round-off over 10⁶ updates (measured)
//!
//! The test `round_off_over_a_million_updates` runs both forms side by side over 10⁶ updates with
//! λ = 0.98 and the default trace limit:
//!
//! - **Model 7.11 at rest** in SI units (y = 0.25 m ± 1 µm, u = 700 mA ± 1 µA): the standard form
//!   did **not** lose definiteness. Its smallest Cholesky pivot reached 4.0e-16 of max |P| (the
//!   data's conditioning) and its asymmetry stayed below 1.2e-18 of max |P|.
//! - **Large dynamic range** (nearly collinear φ of amplitude 10⁻³, with a burst of 10⁴ every
//!   1000 samples): the standard form's P first lost definiteness at update 692 342, and after that
//!   299 872 of the remaining 307 658 updates were rejected, with an asymmetry of up to 2.6e-5 of
//!   max |P|.
//!
//! In both cases the square-root form's P was exactly symmetric, S kept a positive diagonal,
//! a Cholesky factorization of S·Sᵀ succeeded on every update, and tr P stayed within the limit.
//! With bursts of 10⁶ and more, even forming S·Sᵀ in floating point can fail a Cholesky
//! factorization (cond P > 1/ε) while S itself stays valid, so anything downstream should use S.
//!
//! # Example
//!
//! ```
//! use valveless_controllers::rls::{Estimator, Rls, RlsConfig};
//! // Model 7.11 with θ* = [a1, a2, b] = [−1.6, 0.62, 0.05], identified from a square wave of
//! // period 20 samples with the defaults (square-root form, λ = 0.98). Without noise the error
//! // is the prior's, which fades as λⁿ: 2e-11 after 1000 samples.
//! let mut rls = Rls::<3>::from_config(&RlsConfig::default(), [0.0; 3]).unwrap();
//! let (mut y1, mut y2, mut u1) = (0.0, 0.0, 0.0);
//! for n in 0..1000 {
//!     let y = 1.6 * y1 - 0.62 * y2 + 0.05 * u1;
//!     rls.update(&[-y1, -y2, u1], y).unwrap();
//!     (y2, y1, u1) = (y1, y, if (n / 10) % 2 == 0 { 1.0 } else { -1.0 });
//! }
//! let [a1, a2, b] = *rls.parameters();
//! assert!((a1 + 1.6).abs() < 1e-6 && (a2 - 0.62).abs() < 1e-6 && (b - 0.05).abs() < 1e-6);
//! ```

// Index loops keep the matrix algebra reading like its equations (P[i][j], S[i][k]).
#![allow(clippy::needless_range_loop)]

mod square_root;
mod standard;
#[cfg(test)]
mod tests;

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

pub use square_root::SquareRootRls;
pub use standard::StandardRls;

/// What one call of [`Estimator::update`] did, for controller diagnostics.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Update {
    /// The a-priori error e(n) = y(n) − φ(n)ᵀθ̂(n−1) [unit of y].
    pub prediction_error: f64,
    /// e²/(1 + φᵀP(n−1)φ), the quantity the dead zone of Eq. 6.26 compares with Δ².
    pub normalized_error_sq: f64,
    /// The sample weight w: 1 without dead zone, 0 or 1 with the dead zone, in [0, α) with the
    /// relative dead zone.
    pub weight: f64,
    /// The dead zone held the estimate (w = 0): θ̂ and P did not change.
    pub skipped: bool,
    /// The covariance bound acted on this update (P scaled or reset).
    pub covariance_bounded: bool,
    /// θ̂ left the projection box on this update and was projected back onto it.
    pub projected: bool,
}

/// A recursive estimator of θ in y = φᵀθ, implemented by both RLS forms so that a controller can
/// switch between them by configuration.
pub trait Estimator<const N: usize> {
    /// Takes one sample (φ(n), y(n)). On error nothing changes, so the caller may carry on with
    /// the previous estimate.
    fn update(&mut self, regressor: &[f64; N], measurement: f64) -> Result<Update, RlsError>;
    /// θ̂(n).
    fn parameters(&self) -> &[f64; N];
    /// P(n) (the standard form's stored matrix, which round-off may have made asymmetric; S·Sᵀ for
    /// the square-root form).
    fn covariance(&self) -> [[f64; N]; N];
    /// tr P(n).
    fn covariance_trace(&self) -> f64;
    /// What the last successful update did (all zeros before the first).
    fn last_update(&self) -> &Update;
    /// Restarts from θ̂(0) = `parameters` and P(0) = `covariance` (symmetric positive definite);
    /// also clears the relative dead zone's ρ. The covariance bound's reset target becomes
    /// `covariance`.
    fn reset(&mut self, parameters: &[f64; N], covariance: &[[f64; N]; N]) -> Result<(), RlsError>;
    /// The prediction φᵀθ̂ of y for `regressor`.
    fn predict(&self, regressor: &[f64; N]) -> f64 {
        dot(regressor, self.parameters())
    }
}

/// Errors of the estimators. Every message names the offending quantity and its value.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RlsError {
    /// A non-finite input, or a result that overflowed; nothing was changed.
    #[error("{name}[{index}] = {value} is not finite; the RLS estimator was left unchanged")]
    NonFinite {
        /// Which quantity: "regressor φ", "measurement y", "prediction error e", "φᵀPφ",
        /// "updated parameter θ", "updated covariance P", "updated covariance factor S",
        /// "covariance trace tr P", "initial parameter θ(0)" or "initial covariance P(0)".
        name: &'static str,
        /// The component (0 for scalars; row·N + column for matrices).
        index: usize,
        /// The value.
        value: f64,
    },
    /// The covariance has no Cholesky factor: pivot `pivot` came out as `value` ≤ 0.
    #[error("{context}: covariance not positive definite (Cholesky pivot {pivot} = {value:e})")]
    CovarianceNotPositiveDefinite {
        /// Where: "after update" or "initial covariance".
        context: &'static str,
        /// The pivot (diagonal index) that failed.
        pivot: usize,
        /// Its value (≤ 0 or not finite).
        value: f64,
    },
    /// A covariance given to [`Estimator::reset`] that is not symmetric.
    #[error("initial covariance not symmetric: P[{row}][{column}] = {upper:e} but P[{column}][{row}] = {lower:e}")]
    CovarianceNotSymmetric {
        /// Row of the upper-triangle entry.
        row: usize,
        /// Column of the upper-triangle entry.
        column: usize,
        /// `P[row][column]`.
        upper: f64,
        /// `P[column][row]`.
        lower: f64,
    },
    /// A configuration value outside its domain.
    #[error("invalid RLS configuration: {field} = {value}: {reason}")]
    InvalidConfig {
        /// The field, e.g. `forgetting` or `projection.lower[2]`.
        field: String,
        /// Its value as given.
        value: String,
        /// What it must satisfy.
        reason: &'static str,
    },
}

/// Which form of RLS to run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RlsForm {
    /// [`SquareRootRls`], Eqs. 6.19–6.21 (default).
    #[default]
    SquareRoot,
    /// [`StandardRls`], the equations of §6.4.
    Standard,
}

/// The orthogonal transformation of the square-root form.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Rotation {
    /// N Givens rotations of the first column with columns N, N−1, …, 1: O(N²), keeps S
    /// triangular (default).
    #[default]
    Givens,
    /// Householder reflections I − 2ggᵀ/(gᵀg) (Eq. 6.21), one per row, triangularizing the whole
    /// pre-array: O(N³); the thesis' description.
    Householder,
}

/// The bound on P against windup under poor excitation with λ < 1.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum CovarianceBound {
    /// No bound: an unexcited direction of P grows by 1/λ per update without limit.
    None,
    /// After each update, if tr P > `max_trace`, scale P by `max_trace`/tr P (S by its square
    /// root), which keeps P's eigenvectors and the ratios of its eigenvalues (default,
    /// `max_trace` = 10⁴).
    TraceLimit {
        /// The largest tr P [unit of θ² per unit of y²]; at least tr P(0).
        max_trace: f64,
    },
    /// After each update, if tr P > `max_trace`, set P back to P(0): the estimator becomes as
    /// alert as at the start (covariance resetting).
    Reset {
        /// The tr P that triggers the reset; at least tr P(0).
        max_trace: f64,
    },
}

impl Default for CovarianceBound {
    fn default() -> Self {
        Self::TraceLimit { max_trace: 1e4 }
    }
}

impl CovarianceBound {
    fn max_trace(&self) -> Option<f64> {
        match *self {
            Self::None => None,
            Self::TraceLimit { max_trace } | Self::Reset { max_trace } => Some(max_trace),
        }
    }
}

/// The dead zone that decides the weight of each sample (§6.5).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum DeadZone {
    /// Every sample has weight 1 (default).
    #[default]
    None,
    /// Eqs. 6.25–6.26: skip the sample if e²/(1 + φᵀPφ) ≤ Δ².
    Absolute {
        /// Δ, the bound of the disturbance |η + δ| of Eq. 6.24 [unit of y].
        delta: f64,
    },
    /// Eqs. 6.27–6.30: weight w = α/(1 + φᵀPφ)·f(√(1+α)·m, e)/e with m = β(ερ + ε0).
    Relative {
        /// α ∈ (0, 1), the largest weight of a sample (default 0.5).
        #[serde(default = "default_alpha")]
        alpha: f64,
        /// β ≥ 1, the safety factor on the disturbance bound (default 1).
        #[serde(default = "default_beta")]
        beta: f64,
        /// ε ≥ 0, the disturbance per unit of ρ [unit of y per unit of vᵀφ].
        epsilon: f64,
        /// ε0 ≥ 0, the bounded part of the disturbance [unit of y].
        epsilon0: f64,
        /// σ0 ∈ (0, 1), the per-update decay of the sup ρ (default 0.9).
        #[serde(default = "default_sigma0")]
        sigma0: f64,
        /// v of Eq. 6.27 (length N), so that ρ tracks |vᵀφ|; `None` (default) uses the Euclidean
        /// norm ‖φ‖, the sup of |vᵀφ| over all unit v.
        #[serde(default)]
        v: Option<Vec<f64>>,
    },
}

fn default_alpha() -> f64 {
    0.5
}
fn default_beta() -> f64 {
    1.0
}
fn default_sigma0() -> f64 {
    0.9
}

/// A box of per-parameter bounds for the projection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Projection {
    /// Lower bounds, one per parameter (length N; −∞ allowed from Rust or TOML `-inf`).
    pub lower: Vec<f64>,
    /// Upper bounds, one per parameter (length N; ≥ the lower bound).
    pub upper: Vec<f64>,
}

/// The norm in which [`Projection`] takes θ̂ back onto its box (module doc, "Parameter
/// projection").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProjectionNorm {
    /// The Euclidean norm: each parameter clamped to its interval, the others untouched
    /// (default).
    #[default]
    Euclidean,
    /// The P⁻¹-weighted norm: argmin over the box of (θ − θ̂)ᵀP⁻¹(θ − θ̂), which also moves
    /// the parameters correlated in P with a clamped one, and never increases the P⁻¹-weighted
    /// distance to a θ* inside the box.
    InverseCovariance,
}

/// Configuration of an RLS estimator ([`Rls::from_config`], [`StandardRls::from_config`],
/// [`SquareRootRls::from_config`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RlsConfig {
    /// `"square-root"` (default) or `"standard"`; only [`Rls::from_config`] reads it.
    pub form: RlsForm,
    /// Orthogonal transformation of the square-root form: `"givens"` (default) or
    /// `"householder"`.
    pub rotation: Rotation,
    /// λ ∈ (0, 1]. Default 0.98, the identification of Fig. 7.5: a data window of about
    /// 1/(1 − λ) = 50 samples, 1 s at 50 Hz.
    pub forgetting: f64,
    /// δ⁻¹ of P(0) = δ⁻¹·I (§6.4: "a small positive δ") [unit of θ² per unit of y²]. Default 10³:
    /// model 7.11's parameters are O(1), so this prior is uninformative.
    pub initial_covariance: f64,
    /// Against windup; default a trace limit of 10⁴ (≥ 3.3·tr P(0) for N ≤ 3).
    pub covariance_bound: CovarianceBound,
    /// Sample weighting; default none.
    pub dead_zone: DeadZone,
    /// Box for θ̂; default none.
    pub projection: Option<Projection>,
    /// The norm of the projection onto `projection`'s box: `"euclidean"` (default, the clamp) or
    /// `"inverse-covariance"` (P⁻¹-weighted). Without `projection` it has no effect.
    pub projection_norm: ProjectionNorm,
}

impl Default for RlsConfig {
    fn default() -> Self {
        Self {
            form: RlsForm::SquareRoot,
            rotation: Rotation::Givens,
            forgetting: 0.98,
            initial_covariance: 1e3,
            covariance_bound: CovarianceBound::default(),
            dead_zone: DeadZone::None,
            projection: None,
            projection_norm: ProjectionNorm::Euclidean,
        }
    }
}

/// Either form behind one type, chosen by [`RlsConfig::form`]; no allocation, no dynamic dispatch.
#[derive(Clone, Debug)]
pub enum Rls<const N: usize> {
    /// The standard form.
    Standard(StandardRls<N>),
    /// The square-root form.
    SquareRoot(SquareRootRls<N>),
}

impl<const N: usize> Rls<N> {
    /// The estimator of `config.form`, starting at θ̂(0) = `initial_parameters`.
    pub fn from_config(config: &RlsConfig, initial_parameters: [f64; N]) -> Result<Self, RlsError> {
        Ok(match config.form {
            RlsForm::Standard => Self::Standard(StandardRls::from_config(config, initial_parameters)?),
            RlsForm::SquareRoot => Self::SquareRoot(SquareRootRls::from_config(config, initial_parameters)?),
        })
    }
}

impl<const N: usize> Estimator<N> for Rls<N> {
    fn update(&mut self, regressor: &[f64; N], measurement: f64) -> Result<Update, RlsError> {
        match self {
            Self::Standard(e) => e.update(regressor, measurement),
            Self::SquareRoot(e) => e.update(regressor, measurement),
        }
    }
    fn parameters(&self) -> &[f64; N] {
        match self {
            Self::Standard(e) => e.parameters(),
            Self::SquareRoot(e) => e.parameters(),
        }
    }
    fn covariance(&self) -> [[f64; N]; N] {
        match self {
            Self::Standard(e) => e.covariance(),
            Self::SquareRoot(e) => e.covariance(),
        }
    }
    fn covariance_trace(&self) -> f64 {
        match self {
            Self::Standard(e) => e.covariance_trace(),
            Self::SquareRoot(e) => e.covariance_trace(),
        }
    }
    fn last_update(&self) -> &Update {
        match self {
            Self::Standard(e) => e.last_update(),
            Self::SquareRoot(e) => e.last_update(),
        }
    }
    fn reset(&mut self, parameters: &[f64; N], covariance: &[[f64; N]; N]) -> Result<(), RlsError> {
        match self {
            Self::Standard(e) => e.reset(parameters, covariance),
            Self::SquareRoot(e) => e.reset(parameters, covariance),
        }
    }
}

// ------------------------------------------------------------------------------------------------
// Shared by both forms: the validated configuration and the sample weighting, bound, projection.

/// The dead zone in validated, allocation-free form.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Weighting<const N: usize> {
    None,
    Absolute {
        delta_sq: f64,
    },
    Relative {
        alpha: f64,
        beta: f64,
        epsilon: f64,
        epsilon0: f64,
        sigma0: f64,
        v: Option<[f64; N]>,
    },
}

/// State and settings common to both forms.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Common<const N: usize> {
    parameters: [f64; N],
    forgetting: f64,
    bound: CovarianceBound,
    weighting: Weighting<N>,
    /// (lower, upper).
    projection: Option<([f64; N], [f64; N])>,
    projection_norm: ProjectionNorm,
    /// ρ of the relative dead zone.
    rho: f64,
    last: Update,
}

/// The weight decided for one sample.
struct Weight {
    w: f64,
    rho: f64,
    normalized_error_sq: f64,
}

impl<const N: usize> Common<N> {
    fn from_config(config: &RlsConfig, initial_parameters: [f64; N]) -> Result<Self, RlsError> {
        let invalid = |field: &str, value: String, reason| RlsError::InvalidConfig {
            field: field.into(),
            value,
            reason,
        };
        let f = config.forgetting;
        if !(f > 0.0 && f <= 1.0) {
            return Err(invalid("forgetting", f.to_string(), "must be in (0, 1]"));
        }
        let p0 = config.initial_covariance;
        if !(p0 > 0.0 && p0.is_finite()) {
            return Err(invalid(
                "initial_covariance",
                p0.to_string(),
                "must be positive and finite",
            ));
        }
        if let Some(max_trace) = config.covariance_bound.max_trace() {
            if !(max_trace.is_finite() && max_trace >= N as f64 * p0) {
                return Err(invalid(
                    "covariance_bound.max_trace",
                    max_trace.to_string(),
                    "must be finite and at least tr P(0) = N·initial_covariance",
                ));
            }
        }
        let weighting = match &config.dead_zone {
            DeadZone::None => Weighting::None,
            &DeadZone::Absolute { delta } => {
                if !(delta >= 0.0 && delta.is_finite()) {
                    return Err(invalid("dead_zone.delta", delta.to_string(), "must be finite and ≥ 0"));
                }
                Weighting::Absolute {
                    delta_sq: delta * delta,
                }
            }
            DeadZone::Relative {
                alpha,
                beta,
                epsilon,
                epsilon0,
                sigma0,
                v,
            } => {
                let (alpha, beta, epsilon, epsilon0, sigma0) = (*alpha, *beta, *epsilon, *epsilon0, *sigma0);
                if !(alpha > 0.0 && alpha < 1.0) {
                    return Err(invalid("dead_zone.alpha", alpha.to_string(), "must be in (0, 1)"));
                }
                if !(beta >= 1.0 && beta.is_finite()) {
                    return Err(invalid("dead_zone.beta", beta.to_string(), "must be finite and ≥ 1"));
                }
                if !(epsilon >= 0.0 && epsilon.is_finite()) {
                    return Err(invalid(
                        "dead_zone.epsilon",
                        epsilon.to_string(),
                        "must be finite and ≥ 0",
                    ));
                }
                if !(epsilon0 >= 0.0 && epsilon0.is_finite()) {
                    return Err(invalid(
                        "dead_zone.epsilon0",
                        epsilon0.to_string(),
                        "must be finite and ≥ 0",
                    ));
                }
                if !(sigma0 > 0.0 && sigma0 < 1.0) {
                    return Err(invalid("dead_zone.sigma0", sigma0.to_string(), "must be in (0, 1)"));
                }
                let v = match v {
                    None => None,
                    Some(v) => Some(array_of(v, "dead_zone.v")?),
                };
                if let Some((i, x)) = v.iter().flatten().enumerate().find(|(_, x)| !x.is_finite()) {
                    return Err(invalid(&format!("dead_zone.v[{i}]"), x.to_string(), "must be finite"));
                }
                Weighting::Relative {
                    alpha,
                    beta,
                    epsilon,
                    epsilon0,
                    sigma0,
                    v,
                }
            }
        };
        let projection = match &config.projection {
            None => None,
            Some(p) => {
                let lower = array_of(&p.lower, "projection.lower")?;
                let upper = array_of(&p.upper, "projection.upper")?;
                for i in 0..N {
                    if lower[i].is_nan() {
                        return Err(invalid(
                            &format!("projection.lower[{i}]"),
                            "NaN".into(),
                            "must be a number",
                        ));
                    }
                    if upper[i].is_nan() || upper[i] < lower[i] {
                        return Err(invalid(
                            &format!("projection.upper[{i}]"),
                            upper[i].to_string(),
                            "must be a number ≥ projection.lower",
                        ));
                    }
                }
                Some((lower, upper))
            }
        };
        let common = Self {
            parameters: [0.0; N],
            forgetting: f,
            bound: config.covariance_bound,
            weighting,
            projection,
            projection_norm: config.projection_norm,
            rho: 0.0,
            last: Update::default(),
        };
        common.check_parameters(&initial_parameters)?;
        Ok(Self {
            parameters: initial_parameters,
            ..common
        })
    }

    /// θ̂(0) must be finite and inside the projection box.
    fn check_parameters(&self, parameters: &[f64; N]) -> Result<(), RlsError> {
        check_finite(parameters, "initial parameter θ(0)")?;
        if let Some((lower, upper)) = &self.projection {
            for i in 0..N {
                if !(lower[i] <= parameters[i] && parameters[i] <= upper[i]) {
                    return Err(RlsError::InvalidConfig {
                        field: format!("initial parameter θ(0)[{i}]"),
                        value: parameters[i].to_string(),
                        reason: "must lie inside the projection box",
                    });
                }
            }
        }
        Ok(())
    }

    /// A P(0) given to `reset` must not already exceed the covariance bound.
    fn check_initial_trace(&self, trace: f64) -> Result<(), RlsError> {
        match self.bound.max_trace() {
            Some(max_trace) if trace > max_trace => Err(RlsError::InvalidConfig {
                field: "initial covariance tr P(0)".into(),
                value: trace.to_string(),
                reason: "must not exceed covariance_bound.max_trace",
            }),
            _ => Ok(()),
        }
    }

    /// Checks the sample and returns e(n).
    fn prediction_error(&self, regressor: &[f64; N], measurement: f64) -> Result<f64, RlsError> {
        check_finite(regressor, "regressor φ")?;
        check_finite(&[measurement], "measurement y")?;
        let e = measurement - dot(regressor, &self.parameters);
        check_finite(&[e], "prediction error e")?;
        Ok(e)
    }

    /// The dead zone's decision for a sample with error `e` and q = φᵀP(n−1)φ (which must not
    /// have overflowed).
    fn weight(&self, regressor: &[f64; N], e: f64, q: f64) -> Result<Weight, RlsError> {
        check_finite(&[q], "φᵀPφ")?;
        let normalized_error_sq = e * e / (1.0 + q);
        let (w, rho) = match self.weighting {
            Weighting::None => (1.0, self.rho),
            Weighting::Absolute { delta_sq } => (if normalized_error_sq > delta_sq { 1.0 } else { 0.0 }, self.rho),
            Weighting::Relative {
                alpha,
                beta,
                epsilon,
                epsilon0,
                sigma0,
                v,
            } => {
                let x = match v {
                    Some(v) => dot(&v, regressor).abs(),
                    None => dot(regressor, regressor).sqrt(),
                };
                let rho = (sigma0 * self.rho).max(x);
                let g = (1.0 + alpha).sqrt() * beta * (epsilon * rho + epsilon0);
                let f = if e > g {
                    e - g
                } else if e < -g {
                    e + g
                } else {
                    0.0
                };
                let w = if f == 0.0 { 0.0 } else { alpha / (1.0 + q) * (f / e) };
                (w, rho)
            }
        };
        Ok(Weight {
            w,
            rho,
            normalized_error_sq,
        })
    }

    /// Projects `parameters` (θ̂ after the update) onto the box in the configured norm; for
    /// [`ProjectionNorm::InverseCovariance`], `covariance` gives the P(n) of the same update (its
    /// symmetric part is used; called only when θ̂ left the box), and the clamp stands in when
    /// [`weighted_projection`] gives up. True if θ̂ was outside the box.
    fn project(&self, parameters: &mut [f64; N], covariance: impl FnOnce() -> [[f64; N]; N]) -> bool {
        let Some((lower, upper)) = &self.projection else {
            return false;
        };
        if (0..N).all(|i| lower[i] <= parameters[i] && parameters[i] <= upper[i]) {
            return false;
        }
        *parameters = match self.projection_norm {
            ProjectionNorm::Euclidean => None,
            ProjectionNorm::InverseCovariance => weighted_projection(parameters, &covariance(), lower, upper),
        }
        .unwrap_or_else(|| clamp(parameters, lower, upper));
        true
    }
}

/// θ̂ clamped component-wise onto the box: the Euclidean projection.
fn clamp<const N: usize>(estimate: &[f64; N], lower: &[f64; N], upper: &[f64; N]) -> [f64; N] {
    let mut theta = *estimate;
    for i in 0..N {
        theta[i] = theta[i].clamp(lower[i], upper[i]);
    }
    theta
}

/// argmin over the box lower ≤ θ ≤ upper of (θ − θ̂)ᵀP⁻¹(θ − θ̂), by an active set C of
/// components held at a bound ("Parameter projection" in the module doc).
///
/// With θ_C fixed, the minimizer over the free components F is θ_F = θ̂_F + P_FC·z with
/// P_CC·z = θ_C − θ̂_C, and z is also the gradient P⁻¹(θ − θ̂) on C (it vanishes on F): the
/// Lagrange multiplier of each fixed bound, which must be ≥ 0 at a lower bound and ≤ 0 at an upper
/// one. Each step either adds the free components that left the box, at the bound they crossed,
/// or, when none did, releases the fixed component whose multiplier has the wrong sign by the
/// most; with none either, θ satisfies the KKT conditions of this strictly convex problem and is
/// its unique minimizer. `None` if a P_CC has a Cholesky pivot below 10⁻¹² of its largest diagonal
/// entry (numerically singular) or the set has not settled after 4N steps; the caller then clamps.
fn weighted_projection<const N: usize>(
    estimate: &[f64; N],
    p: &[[f64; N]; N],
    lower: &[f64; N],
    upper: &[f64; N],
) -> Option<[f64; N]> {
    // fixed[i]: the bound component i is held at, if it is in C.
    let mut fixed: [Option<f64>; N] = [None; N];
    let mut theta = *estimate;
    let mut z = [0.0f64; N];
    for _ in 0..=4 * N {
        let mut added = false;
        for i in 0..N {
            if fixed[i].is_none() {
                if theta[i] < lower[i] {
                    fixed[i] = Some(lower[i]);
                    added = true;
                } else if theta[i] > upper[i] {
                    fixed[i] = Some(upper[i]);
                    added = true;
                }
            }
        }
        if !added {
            // Round-off in z must not release a component that belongs in C.
            let tolerance = 1e-10 * z.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            let mut release = None;
            let mut worst = tolerance;
            for i in 0..N {
                let Some(bound) = fixed[i] else { continue };
                let wrong = if lower[i] == upper[i] {
                    0.0
                } else if bound == lower[i] {
                    -z[i]
                } else {
                    z[i]
                };
                if wrong > worst {
                    (release, worst) = (Some(i), wrong);
                }
            }
            match release {
                None => return Some(theta),
                Some(i) => fixed[i] = None,
            }
        }
        (theta, z) = fixed_minimizer(estimate, p, &fixed)?;
    }
    None
}

/// The minimizer θ of (θ − θ̂)ᵀP⁻¹(θ − θ̂) with the components of C (`fixed`) at their values,
/// and the multipliers z (zero off C); `None` if P_CC is numerically singular or θ not finite.
///
/// P_CC·z = θ_C − θ̂_C is solved as one N × N system that has P_CC on C and the identity on F,
/// so that z is zero on F without gathering C into a smaller matrix.
fn fixed_minimizer<const N: usize>(
    estimate: &[f64; N],
    p: &[[f64; N]; N],
    fixed: &[Option<f64>; N],
) -> Option<([f64; N], [f64; N])> {
    let p = matrix(p);
    let sym = (p + p.transpose()) * 0.5;
    let on_c = |i: usize| fixed[i].is_some();
    let system: Matrix<N> = Matrix::from_fn(|i, j| match (on_c(i) && on_c(j), i == j) {
        (true, _) => sym[(i, j)],
        (false, true) => 1.0,
        (false, false) => 0.0,
    });
    let cholesky = system.cholesky()?;
    let largest = (0..N).filter(|&i| on_c(i)).fold(0.0f64, |x, i| x.max(sym[(i, i)]));
    let l = cholesky.l_dirty();
    if (0..N).any(|i| on_c(i) && !(l[(i, i)] * l[(i, i)] > 1e-12 * largest && l[(i, i)].is_finite())) {
        return None;
    }
    let z = cholesky.solve(&Vector::from_fn(|i, _| {
        fixed[i].map_or(0.0, |bound| bound - estimate[i])
    }));
    // θ_F = θ̂_F + P_FC·z, accumulated onto θ̂.
    let mut free = Vector::from(*estimate);
    free.gemv(1.0, &sym, &z, 1.0);
    let theta: [f64; N] = std::array::from_fn(|i| fixed[i].unwrap_or(free[i]));
    theta.iter().all(|x| x.is_finite()).then_some((theta, z.into()))
}

fn array_of<const N: usize>(values: &[f64], field: &str) -> Result<[f64; N], RlsError> {
    values.try_into().map_err(|_| RlsError::InvalidConfig {
        field: field.into(),
        value: format!("{values:?}"),
        reason: "must have one entry per parameter (N)",
    })
}

fn check_finite(values: &[f64], name: &'static str) -> Result<(), RlsError> {
    match values.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(index) => Err(RlsError::NonFinite {
            name,
            index,
            value: values[index],
        }),
    }
}

fn check_finite_matrix<const N: usize>(m: &[[f64; N]; N], name: &'static str) -> Result<(), RlsError> {
    check_finite(m.as_flattened(), name)
}

/// Σ aᵢbᵢ in index order, as nalgebra's matrix products sum; its `dot` pairs the terms of a
/// 4-vector instead, which would move the N = 4 estimates by round-off.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |s, (x, y)| s + x * y)
}

/// The lower Cholesky factor L (L·Lᵀ = (P + Pᵀ)/2, positive diagonal) of the symmetric part of P.
fn cholesky<const N: usize>(p: &[[f64; N]; N], context: &'static str) -> Result<[[f64; N]; N], RlsError> {
    let mut l = [[0.0; N]; N];
    for j in 0..N {
        let mut d = p[j][j];
        for k in 0..j {
            d -= l[j][k] * l[j][k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return Err(RlsError::CovarianceNotPositiveDefinite {
                context,
                pivot: j,
                value: d,
            });
        }
        let ljj = d.sqrt();
        l[j][j] = ljj;
        for i in j + 1..N {
            let mut s = 0.5 * (p[i][j] + p[j][i]);
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            l[i][j] = s / ljj;
        }
    }
    Ok(l)
}

/// Checks a covariance handed to `reset`: finite, symmetric to 1e-12 relative, positive definite.
fn check_initial_covariance<const N: usize>(p: &[[f64; N]; N]) -> Result<[[f64; N]; N], RlsError> {
    check_finite_matrix(p, "initial covariance P(0)")?;
    for i in 0..N {
        for j in i + 1..N {
            let (upper, lower) = (p[i][j], p[j][i]);
            if (upper - lower).abs() > 1e-12 * upper.abs().max(lower.abs()) {
                return Err(RlsError::CovarianceNotSymmetric {
                    row: i,
                    column: j,
                    upper,
                    lower,
                });
            }
        }
    }
    cholesky(p, "initial covariance")
}

fn scaled_identity<const N: usize>(value: f64) -> [[f64; N]; N] {
    rows(&Matrix::from_diagonal_element(value))
}

/// N-vectors and N × N matrices on the stack.
type Vector<const N: usize> = SVector<f64, N>;
type Matrix<const N: usize> = SMatrix<f64, N, N>;

/// The matrix of the public row-major layout, `m[i][j]` in row i and column j (nalgebra reads a
/// `[[f64; N]; N]` as columns, hence the transpose).
fn matrix<const N: usize>(m: &[[f64; N]; N]) -> Matrix<N> {
    Matrix::from(*m).transpose()
}

/// The public row-major layout of a matrix.
fn rows<const N: usize>(m: &Matrix<N>) -> [[f64; N]; N] {
    m.transpose().into()
}
