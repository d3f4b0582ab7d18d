//! The linear-in-parameters estimate (thesis §2.4, Ch. 6): the rod's force balance, Eq. 4.1,
//!
//! ```text
//! A1·p_a − A2·p_b = m·(ẍ + g) + b·ẋ + c(σ)·σ·(F_c + (F_s − F_c)·e^(−(ẋ/v_str)²)),   σ = sign ẋ
//! ```
//!
//! (c = 1 extending, the preset's `retraction_scale` retracting; end stops and external forces
//! left out by taking only samples away from the stops), is linear in θ = [m, b, F_c, F_s − F_c]
//! once v_str is fixed: y = φᵀθ with y the measured force and
//! φ = [ẍ + g, ẋ, c·σ, c·σ·e^(−(ẋ/v_str)²)]. The recursive least squares of §2.4 (the square-root
//! form of §6.4, `valveless_controllers::rls`, with λ = 1: every sample weighs alike) estimates θ
//! for each v_str of a grid, and the v_str of the smallest residual wins.
//!
//! Position and force are smoothed by one Gaussian kernel and velocity and acceleration are
//! central differences of the smoothed position ([`kinematics`]), so the linear terms of the
//! balance stay exact and the hydraulic mode (13–44 Hz on the testbed, above what 50 Hz samples
//! resolve) leaves both sides alike. The transport delay shifts position and pressures
//! together, so it does not bias this estimate.
//!
//! Only sliding samples enter: speed above [`MIN_SPEED_M_PER_S`] with one direction over the whole
//! window (at rest, stiction holds any force below breakaway and the balance says nothing).
//! The covariance is σ²·P with σ² the residual variance, inflated by (1 + ρ)/(1 − ρ) for the
//! lag-one correlation ρ of the residuals (neighbouring samples share their window).

use super::recording::Recording;
use crate::error::{BenchError, Result};
use valveless_controllers::rls::{CovarianceBound, Estimator, Rls, RlsConfig};
use valveless_env::params::PlantParams;

/// Samples either side of a sliding sample that must slide the same way (0.08 s at 50 Hz).
pub const WINDOW: usize = 4;

/// Slowest speed at which a sample enters the force balance [m/s] (the rod slides).
pub const MIN_SPEED_M_PER_S: f64 = 3e-3;

/// Distance from either end of the stroke within which samples are left out [m].
const END_STOP_MARGIN_M: f64 = 5e-3;

/// Stribeck velocities tried [m/s].
const STRIBECK_GRID_M_PER_S: [f64; 10] = [0.002, 0.003, 0.005, 0.007, 0.01, 0.014, 0.02, 0.03, 0.05, 0.08];

/// Fewest sliding samples the estimate accepts.
const MIN_SLIDING_SAMPLES: usize = 100;

/// A value with its standard uncertainty (1σ).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Estimate {
    /// The value.
    pub value: f64,
    /// Its standard uncertainty.
    pub sigma: f64,
}

/// What the force balance gives.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ForceBalance {
    /// Total moving mass m [kg].
    pub moving_mass_kg: Estimate,
    /// Viscous coefficient b [N·s/m].
    pub viscous_friction_n_s_per_m: Estimate,
    /// Coulomb friction F_c (extending) [N].
    pub coulomb_friction_n: Estimate,
    /// Breakaway friction F_s (extending) [N].
    pub static_friction_n: Estimate,
    /// Stribeck velocity v_str [m/s] (the grid's best; the uncertainty spans the grid points
    /// whose residual is within one σ² of the best).
    pub stribeck_velocity_m_per_s: Estimate,
    /// RMS of the force residual [N].
    pub rms_residual_n: f64,
    /// Sliding samples used.
    pub samples: usize,
}

/// The smoothed position, velocity, acceleration and force at one sample.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Kinematics {
    pub position_m: f64,
    pub velocity_m_per_s: f64,
    pub acceleration_m_per_s2: f64,
    pub force_n: f64,
}

/// Standard deviation of the Gaussian smoothing kernel [samples] and its half-width.
const KERNEL_SIGMA: f64 = 2.5;
const KERNEL_RADIUS: usize = 3 * WINDOW;

/// The normalized Gaussian kernel over −[`KERNEL_RADIUS`]…[`KERNEL_RADIUS`].
fn kernel() -> Vec<f64> {
    let r = KERNEL_RADIUS as f64;
    let raw: Vec<f64> = (0..=2 * KERNEL_RADIUS)
        .map(|j| (-0.5 * ((j as f64 - r) / KERNEL_SIGMA).powi(2)).exp())
        .collect();
    let sum: f64 = raw.iter().sum();
    raw.into_iter().map(|w| w / sum).collect()
}

/// The smoothed kinematics and force of every sample far enough from the ends (`None` there).
///
/// Position and force are smoothed by one Gaussian kernel (σ = 2.5 samples: above 8 Hz at
/// 50 Hz nothing is left, where the hydraulic mode aliases), and velocity and acceleration are
/// central differences of the smoothed position, so both sides of the balance see the same
/// filter and its linear terms stay exact.
pub(crate) fn kinematics(recording: &Recording, params: &PlantParams) -> Vec<Option<Kinematics>> {
    let h = kernel();
    let t = recording.period_s;
    let a1 = params.cylinder.piston_area_m2();
    let a2 = params.cylinder.annulus_area_m2();
    let s = &recording.samples;
    let r = KERNEL_RADIUS;
    let smooth = |k: usize, read: &dyn Fn(usize) -> f64| -> Option<f64> {
        if k < r || k + r >= s.len() {
            return None;
        }
        Some(h.iter().enumerate().map(|(j, w)| w * read(k + j - r)).sum())
    };
    let x = |i: usize| s[i].sensed.position_m;
    let force = |i: usize| a1 * s[i].sensed.pressure_a_pa - a2 * s[i].sensed.pressure_b_pa;
    let xs: Vec<Option<f64>> = (0..s.len()).map(|k| smooth(k, &x)).collect();
    (0..s.len())
        .map(|k| {
            let (prev, here, next) = (xs.get(k.checked_sub(1)?)?.as_ref()?, xs[k]?, xs.get(k + 1)?.as_ref()?);
            Some(Kinematics {
                position_m: here,
                velocity_m_per_s: (next - prev) / (2.0 * t),
                acceleration_m_per_s2: (next - 2.0 * here + prev) / (t * t),
                force_n: smooth(k, &force)?,
            })
        })
        .collect()
}

/// One regression row: φ and y.
struct Row {
    regressor: [f64; 4],
    measurement: f64,
}

/// The sliding samples' rows for Stribeck velocity `v_str`.
fn rows(kin: &[Option<Kinematics>], params: &PlantParams, v_str: f64) -> Vec<Row> {
    let g = params.load.gravity_m_per_s2;
    let r = params.friction.retraction_scale;
    let stroke = params.cylinder.stroke_m;
    let sliding = |k: usize| {
        kin.get(k)
            .copied()
            .flatten()
            .filter(|q| q.velocity_m_per_s.abs() > MIN_SPEED_M_PER_S)
    };
    (0..kin.len())
        .filter_map(|k| {
            let q = sliding(k)?;
            let sigma = q.velocity_m_per_s.signum();
            let steady = (k.saturating_sub(KERNEL_RADIUS)..=k + KERNEL_RADIUS)
                .all(|i| sliding(i).is_some_and(|p| p.velocity_m_per_s.signum() == sigma));
            let inside = q.position_m > END_STOP_MARGIN_M && q.position_m < stroke - END_STOP_MARGIN_M;
            (steady && inside).then(|| {
                let c = if sigma > 0.0 { 1.0 } else { r };
                let stribeck = (-(q.velocity_m_per_s / v_str).powi(2)).exp();
                Row {
                    regressor: [
                        q.acceleration_m_per_s2 + g,
                        q.velocity_m_per_s,
                        c * sigma,
                        c * sigma * stribeck,
                    ],
                    measurement: q.force_n,
                }
            })
        })
        .collect()
}

/// θ, P and the residuals of one regression.
struct Fit {
    theta: [f64; 4],
    covariance: [[f64; 4]; 4],
    residuals: Vec<f64>,
}

/// θ, P and the residuals of the RLS over `rows`.
fn fit(rows: &[Row], prior: [f64; 4]) -> Result<Fit> {
    let config = RlsConfig {
        forgetting: 1.0,
        // An uninformative prior: θ's entries are O(10…1000) in kg, N·s/m and N.
        initial_covariance: 1e10,
        covariance_bound: CovarianceBound::None,
        ..RlsConfig::default()
    };
    let fail = |e: valveless_controllers::rls::RlsError| BenchError::Identify {
        origin: "force balance".to_owned(),
        reason: e.to_string(),
    };
    let mut rls = Rls::<4>::from_config(&config, prior).map_err(fail)?;
    for row in rows {
        rls.update(&row.regressor, row.measurement).map_err(fail)?;
    }
    let theta = *rls.parameters();
    let residuals = rows
        .iter()
        .map(|row| row.measurement - rls.predict(&row.regressor))
        .collect();
    Ok(Fit {
        theta,
        covariance: rls.covariance(),
        residuals,
    })
}

/// (1 + ρ)/(1 − ρ) for the lag-one autocorrelation ρ ≥ 0 of `residuals`: how much fewer
/// independent samples there are than samples.
pub(crate) fn correlation_inflation(residuals: &[f64]) -> f64 {
    let n = residuals.len();
    if n < 3 {
        return 1.0;
    }
    let mean = residuals.iter().sum::<f64>() / n as f64;
    let var: f64 = residuals.iter().map(|e| (e - mean).powi(2)).sum();
    let lag: f64 = residuals.windows(2).map(|w| (w[0] - mean) * (w[1] - mean)).sum();
    let rho = if var > 0.0 { (lag / var).clamp(0.0, 0.98) } else { 0.0 };
    (1.0 + rho) / (1.0 - rho)
}

/// The force-balance estimate of `recording` around the preset `params` (module doc), with the
/// Stribeck velocity from the grid, or fixed at `stribeck_velocity_m_per_s`.
pub fn estimate(
    recording: &Recording,
    params: &PlantParams,
    stribeck_velocity_m_per_s: Option<f64>,
) -> Result<ForceBalance> {
    let kin = kinematics(recording, params);
    let f = &params.friction;
    let prior = [
        params.load.moving_mass_kg(),
        f.viscous_friction_n_s_per_m,
        f.coulomb_friction_n,
        f.static_friction_n - f.coulomb_friction_n,
    ];
    let mut fits = Vec::new();
    let grid = match stribeck_velocity_m_per_s {
        Some(v) => vec![v],
        None => STRIBECK_GRID_M_PER_S.to_vec(),
    };
    for v_str in grid {
        let rows = rows(&kin, params, v_str);
        if rows.len() < MIN_SLIDING_SAMPLES {
            return Err(BenchError::Identify {
                origin: recording.origin.clone(),
                reason: format!(
                    "{} sliding samples (speed above {} mm/s in one direction, away from the end stops): the \
                     force balance needs at least {MIN_SLIDING_SAMPLES}; the rod hardly moved (mass and friction \
                     cannot be identified; record the `identify-excitation` scenario)",
                    rows.len(),
                    MIN_SPEED_M_PER_S * 1e3
                ),
            });
        }
        let Fit {
            theta,
            covariance: p,
            residuals,
        } = fit(&rows, prior)?;
        let rss: f64 = residuals.iter().map(|e| e * e).sum();
        fits.push((v_str, theta, p, residuals, rss));
    }
    let best = fits
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.4.total_cmp(&b.1.4))
        .map(|(i, _)| i)
        .unwrap_or_default();
    let (v_str, theta, p, residuals, rss) = &fits[best];
    let n = residuals.len();
    let inflation = correlation_inflation(residuals);
    let variance = rss / (n - 4) as f64 * inflation;
    let sigma = |i: usize| (variance * p[i][i]).max(0.0).sqrt();
    // v_str: the grid points whose residual is within one σ² (inflated) of the best.
    let within: Vec<f64> = fits
        .iter()
        .filter(|fit| fit.4 - rss <= variance)
        .map(|fit| fit.0)
        .collect();
    let (lo, hi) = within.iter().fold((*v_str, *v_str), |(l, h), v| (l.min(*v), h.max(*v)));
    let spacing = match stribeck_velocity_m_per_s {
        Some(_) => 0.0,
        None => STRIBECK_GRID_M_PER_S
            .get(best + 1)
            .map_or(v_str * 0.5, |next| next - v_str),
    };
    let drop = theta[3].max(0.0);
    let drop_sigma = sigma(3);
    let coulomb_sigma = sigma(2);
    Ok(ForceBalance {
        moving_mass_kg: Estimate {
            value: theta[0],
            sigma: sigma(0),
        },
        viscous_friction_n_s_per_m: Estimate {
            value: theta[1].max(0.0),
            sigma: sigma(1),
        },
        coulomb_friction_n: Estimate {
            value: theta[2].max(0.0),
            sigma: coulomb_sigma,
        },
        static_friction_n: Estimate {
            value: theta[2].max(0.0) + drop,
            sigma: (coulomb_sigma.powi(2) + drop_sigma.powi(2) + 2.0 * variance * p[2][3])
                .max(0.0)
                .sqrt(),
        },
        stribeck_velocity_m_per_s: Estimate {
            value: *v_str,
            sigma: (0.5 * (hi - lo)).max(0.5 * spacing),
        },
        rms_residual_n: (rss / n as f64).sqrt(),
        samples: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kernel_is_normalized_and_symmetric() {
        let h = kernel();
        assert_eq!(h.len(), 2 * KERNEL_RADIUS + 1);
        assert!((h.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!((0..h.len()).all(|j| (h[j] - h[h.len() - 1 - j]).abs() < 1e-15));
    }
}
