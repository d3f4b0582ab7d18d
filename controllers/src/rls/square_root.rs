//! The square-root (QR) RLS of Eqs. 6.19–6.21 and 6.31–6.32, propagating S with P = S·Sᵀ.
//!
//! The (N+1)×(N+1) pre-array is held in four pieces (const generics cannot spell N + 1):
//!
//! ```text
//! [ top   row  ]     top = 1,  row = λ^(−1/2)·√w·φᵀS     (1 × N)
//! [ col   body ]     col = 0,  body = λ^(−1/2)·S         (N × 1, N × N lower triangular)
//! ```
//!
//! and transformed in place into the post-array: top = γ^(−1/2) > 0, row = 0, col = g·γ^(−1/2),
//! body = S(n), lower triangular with positive diagonal. Then k = col/top (Eq. 6.20).

use super::{
    Common, CovarianceBound, Estimator, Matrix, RlsConfig, RlsError, Rotation, Update, Vector, check_finite,
    check_finite_matrix, check_initial_covariance, dot, matrix, rows, scaled_identity,
};

/// Square-root RLS with forgetting (Eqs. 6.19–6.21), the dead zones (Lemmas 6.2, 6.4),
/// projection and a covariance bound.
///
/// P = S·Sᵀ is symmetric bit for bit and positive definite as long as the diagonal of S is
/// positive, which every update checks (a diagonal entry can only reach zero by underflow, and
/// the update is then rejected with [`RlsError::CovarianceNotPositiveDefinite`]). Cost per
/// update for N = 3 with Givens rotations: three `hypot`, one square root, about 50
/// multiply-adds; no allocation.
#[derive(Clone, Debug)]
pub struct SquareRootRls<const N: usize> {
    common: Common<N>,
    rotation: Rotation,
    factor: [[f64; N]; N],
    initial_factor: [[f64; N]; N],
}

impl<const N: usize> SquareRootRls<N> {
    /// The estimator of `config` (all fields but `form`), starting at θ̂(0) = `initial_parameters`
    /// and S(0) = √`config.initial_covariance`·I.
    pub fn from_config(config: &RlsConfig, initial_parameters: [f64; N]) -> Result<Self, RlsError> {
        let common = Common::from_config(config, initial_parameters)?;
        let s0 = scaled_identity(config.initial_covariance.sqrt());
        Ok(Self {
            common,
            rotation: config.rotation,
            factor: s0,
            initial_factor: s0,
        })
    }

    /// S(n): lower triangular, positive diagonal, S·Sᵀ = P(n).
    pub fn factor(&self) -> &[[f64; N]; N] {
        &self.factor
    }
}

impl<const N: usize> Estimator<N> for SquareRootRls<N> {
    fn update(&mut self, regressor: &[f64; N], measurement: f64) -> Result<Update, RlsError> {
        let c = &self.common;
        let e = c.prediction_error(regressor, measurement)?;
        // a = Sᵀφ, so φᵀPφ = ‖a‖² (nalgebra reads the rows of S as the columns of Sᵀ).
        let st = Matrix::from(self.factor);
        let a = st * Vector::from(*regressor);
        let q = dot(a.as_slice(), a.as_slice());
        let weight = c.weight(regressor, e, q)?;
        let mut update = Update {
            prediction_error: e,
            normalized_error_sq: weight.normalized_error_sq,
            weight: weight.w,
            skipped: weight.w == 0.0,
            ..Update::default()
        };
        if update.skipped {
            self.common.rho = weight.rho;
            self.common.last = update;
            return Ok(update);
        }

        // Pre-array with φ' = √w·φ (Lemma 6.4).
        let sqrt_w = weight.w.sqrt();
        let inv_sqrt_lambda = 1.0 / c.forgetting.sqrt();
        let mut top = 1.0;
        let mut row = a * (inv_sqrt_lambda * sqrt_w);
        let mut col = Vector::zeros();
        let mut body = st.transpose() * inv_sqrt_lambda;
        match self.rotation {
            Rotation::Givens => givens(&mut top, &mut row, &mut col, &mut body),
            Rotation::Householder => householder(&mut top, &mut row, &mut col, &mut body),
        }

        // Eq. 6.20 with y' − φ'ᵀθ = √w·e.
        let mut parameters: [f64; N] = (Vector::from(c.parameters) + col * (sqrt_w * e / top)).into();
        let mut factor = rows(&body);
        let trace = frobenius_sq(&factor);
        check_finite(&[trace], "covariance trace tr P")?;
        if let Some(max_trace) = c.bound.max_trace() {
            if trace > max_trace {
                update.covariance_bounded = true;
                match c.bound {
                    CovarianceBound::Reset { .. } => factor = self.initial_factor,
                    _ => {
                        let r = (max_trace / trace).sqrt();
                        factor.iter_mut().flatten().for_each(|x| *x *= r);
                    }
                }
            }
        }
        update.projected = c.project(&mut parameters, || product(&factor));

        check_finite(&parameters, "updated parameter θ")?;
        check_finite_matrix(&factor, "updated covariance factor S")?;
        if let Some(j) = (0..N).find(|&j| factor[j][j] <= 0.0) {
            return Err(RlsError::CovarianceNotPositiveDefinite {
                context: "after update",
                pivot: j,
                value: factor[j][j],
            });
        }
        self.common.parameters = parameters;
        self.common.rho = weight.rho;
        self.common.last = update;
        self.factor = factor;
        Ok(update)
    }

    fn parameters(&self) -> &[f64; N] {
        &self.common.parameters
    }

    fn covariance(&self) -> [[f64; N]; N] {
        product(&self.factor)
    }

    fn covariance_trace(&self) -> f64 {
        frobenius_sq(&self.factor)
    }

    fn last_update(&self) -> &Update {
        &self.common.last
    }

    fn reset(&mut self, parameters: &[f64; N], covariance: &[[f64; N]; N]) -> Result<(), RlsError> {
        self.common.check_parameters(parameters)?;
        let s0 = check_initial_covariance(covariance)?;
        self.common.check_initial_trace(frobenius_sq(&s0))?;
        self.common.parameters = *parameters;
        self.common.rho = 0.0;
        self.common.last = Update::default();
        self.factor = s0;
        self.initial_factor = s0;
        Ok(())
    }
}

/// P = S·Sᵀ.
fn product<const N: usize>(s: &[[f64; N]; N]) -> [[f64; N]; N] {
    let s = matrix(s);
    rows(&(s * s.transpose()))
}

/// ‖S‖_F² = tr(S·Sᵀ).
fn frobenius_sq<const N: usize>(s: &[[f64; N]; N]) -> f64 {
    s.iter().flatten().map(|x| x * x).sum()
}

/// Zeros `row` by Givens rotations of the first column with the columns N, N−1, …, 1 of the
/// pre-array. Going from the last column keeps `body` lower triangular: before column j + 1 of the
/// array is processed, `col` is non-zero only in rows ≥ j + 1 of `body`, so the rotation fills
/// nothing above the diagonal, and the new diagonal entry is c·body[j][j] with c = top/r ∈ (0, 1].
fn givens<const N: usize>(top: &mut f64, row: &mut Vector<N>, col: &mut Vector<N>, body: &mut Matrix<N>) {
    for j in (0..N).rev() {
        let z = row[j];
        if z == 0.0 {
            continue;
        }
        // r = hypot(top, z) without libm's hypot (slow); top ≥ 1 > 0, and for |t| ≥ 1e150 the
        // square root of 1 + t² is |t| in floating point, so nothing overflows.
        let t = z / *top;
        let root = if t.abs() < 1e150 { (1.0 + t * t).sqrt() } else { t.abs() };
        let c = 1.0 / root;
        let s = t * c;
        *top *= root;
        row[j] = 0.0;
        for i in j..N {
            let (u, v) = (col[i], body[(i, j)]);
            col[i] = c * u + s * v;
            body[(i, j)] = c * v - s * u;
        }
    }
}

/// Triangularizes the pre-array by Householder reflections Θ = I − 2ggᵀ/(gᵀg) applied from the
/// right (Eq. 6.21): the first maps the top row onto its first entry, the next ones restore the
/// triangle of `body` row by row (an LQ factorization); then columns with a negative diagonal are
/// negated, which is orthogonal too, to give the unique post-array of Fact 1.
fn householder<const N: usize>(top: &mut f64, row: &mut Vector<N>, col: &mut Vector<N>, body: &mut Matrix<N>) {
    // Reflection of the top row [top, row] (top = 1 > 0, so g = x + ‖x‖·e₁ has no cancellation).
    let row_sq = dot(row.as_slice(), row.as_slice());
    let norm = (*top * *top + row_sq).sqrt();
    let g0 = *top + norm;
    let gg = g0 * g0 + row_sq;
    let f = (*col * g0 + *body * *row).map(|x| 2.0 * x / gg);
    *col -= f * g0;
    *body -= f * row.transpose();
    *top = -norm;
    row.fill(0.0);

    // Reflections of the rows of body, on its columns i..N.
    for i in 0..N.saturating_sub(1) {
        let mut g = body.row(i).transpose();
        g.rows_mut(0, i).fill(0.0);
        let x_sq = dot(g.as_slice(), g.as_slice());
        if x_sq == 0.0 {
            continue;
        }
        let norm = x_sq.sqrt();
        let alpha = if g[i] >= 0.0 { -norm } else { norm };
        g[i] -= alpha;
        let gg = dot(g.as_slice(), g.as_slice());
        // The rows below i; row i itself becomes alpha on the diagonal and zeros right of it.
        let mut f = (*body * g).map(|x| 2.0 * x / gg);
        f.rows_mut(0, i + 1).fill(0.0);
        *body -= f * g.transpose();
        body[(i, i)] = alpha;
        body.view_mut((i, i + 1), (1, N - i - 1)).fill(0.0);
    }

    if *top < 0.0 {
        *top = -*top;
        col.neg_mut();
    }
    for c in 0..N {
        if body[(c, c)] < 0.0 {
            body.view_mut((c, c), (N - c, 1)).neg_mut();
        }
    }
}
