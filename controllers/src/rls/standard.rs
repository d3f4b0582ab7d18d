//! The standard exponentially weighted RLS of §6.4, propagating P itself.

use super::{
    Common, CovarianceBound, Estimator, RlsConfig, RlsError, Update, Vector, check_finite, check_finite_matrix,
    check_initial_covariance, cholesky, dot, matrix, rows, scaled_identity,
};

/// Standard RLS with forgetting (§6.4), the dead zones, projection and a covariance bound.
///
/// The covariance update P(n) = λ⁻¹P(n−1) − λ⁻¹k(n)φ(n)ᵀP(n−1) is evaluated as printed, with
/// P(n−1)φ and φᵀP(n−1) computed separately, so P does not stay exactly symmetric; after each
/// update the symmetric part of P must pass a Cholesky factorization, or the update is rejected
/// with [`RlsError::CovarianceNotPositiveDefinite`]. Cost per update for N = 3: about 60
/// multiply-adds, one division, three square roots (the check); no allocation.
#[derive(Clone, Debug)]
pub struct StandardRls<const N: usize> {
    common: Common<N>,
    covariance: [[f64; N]; N],
    initial_covariance: [[f64; N]; N],
}

impl<const N: usize> StandardRls<N> {
    /// The estimator of `config` (all fields but `form` and `rotation`), starting at θ̂(0) =
    /// `initial_parameters` and P(0) = `config.initial_covariance`·I.
    pub fn from_config(config: &RlsConfig, initial_parameters: [f64; N]) -> Result<Self, RlsError> {
        let common = Common::from_config(config, initial_parameters)?;
        let p0 = scaled_identity(config.initial_covariance);
        Ok(Self {
            common,
            covariance: p0,
            initial_covariance: p0,
        })
    }

    /// The largest `|P[i][j] − P[j][i]|`: the asymmetry round-off has accumulated.
    pub fn asymmetry(&self) -> f64 {
        let p = matrix(&self.covariance);
        (p - p.transpose()).abs().max()
    }
}

impl<const N: usize> Estimator<N> for StandardRls<N> {
    fn update(&mut self, regressor: &[f64; N], measurement: f64) -> Result<Update, RlsError> {
        let c = &self.common;
        let e = c.prediction_error(regressor, measurement)?;
        let (p, phi) = (matrix(&self.covariance), Vector::from(*regressor));
        // h = Pφ and r = φᵀP (as the column Pᵀφ), separately, as in the printed equations.
        let (h, r) = (p * phi, p.transpose() * phi);
        let q = dot(regressor, h.as_slice());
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

        let inv_lambda = 1.0 / c.forgetting;
        let k = h * (inv_lambda * weight.w / (1.0 + inv_lambda * weight.w * q));
        let mut parameters: [f64; N] = (Vector::from(c.parameters) + k * e).into();
        let mut covariance = rows(&(p * inv_lambda - (k * inv_lambda) * r.transpose()));
        let trace: f64 = (0..N).map(|i| covariance[i][i]).sum();

        if let Some(max_trace) = c.bound.max_trace() {
            if trace > max_trace {
                update.covariance_bounded = true;
                match c.bound {
                    CovarianceBound::Reset { .. } => covariance = self.initial_covariance,
                    _ => {
                        let s = max_trace / trace;
                        covariance.iter_mut().flatten().for_each(|x| *x *= s);
                    }
                }
            }
        }
        update.projected = c.project(&mut parameters, || covariance);

        check_finite(&parameters, "updated parameter θ")?;
        check_finite_matrix(&covariance, "updated covariance P")?;
        cholesky(&covariance, "after update")?;
        self.common.parameters = parameters;
        self.common.rho = weight.rho;
        self.common.last = update;
        self.covariance = covariance;
        Ok(update)
    }

    fn parameters(&self) -> &[f64; N] {
        &self.common.parameters
    }

    fn covariance(&self) -> [[f64; N]; N] {
        self.covariance
    }

    fn covariance_trace(&self) -> f64 {
        (0..N).map(|i| self.covariance[i][i]).sum()
    }

    fn last_update(&self) -> &Update {
        &self.common.last
    }

    fn reset(&mut self, parameters: &[f64; N], covariance: &[[f64; N]; N]) -> Result<(), RlsError> {
        self.common.check_parameters(parameters)?;
        check_initial_covariance(covariance)?;
        self.common
            .check_initial_trace((0..N).map(|i| covariance[i][i]).sum())?;
        self.common.parameters = *parameters;
        self.common.rho = 0.0;
        self.common.last = Update::default();
        self.covariance = *covariance;
        self.initial_covariance = *covariance;
        Ok(())
    }
}
