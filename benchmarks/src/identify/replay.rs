//! Simulation-error refinement: the recorded commands replayed through the plant of
//! `valveless-env` (the simulation the benchmark runs), compared with the recorded position and
//! pressures, and the parameters that the force balance cannot see moved until they agree.
//!
//! **Replay** (multiple shooting). The pump integrates into the position, so one open-loop
//! simulation of a whole minute drifts away from the record on any small flow error and its cost
//! says little about each parameter. The record is cut into segments of [`SEGMENT_S`]; at the
//! start of each, the simulated rod is put where the record says it was (position, velocity from
//! the smoothed position, pressures from the three samples around it; a rod slower than
//! [`STICK_SPEED_M_PER_S`] is put at rest, stuck), while the pump displacement, the shuttle spool
//! and the valve openings run on from the simulation: they are not measured, and the commands
//! decide them. Each segment then runs open loop on the recorded commands and shaft speed.
//!
//! **Delay.** With a transport delay of d periods the sample k shows the plant d periods late, so
//! the state at period k is compared with sample k + d; d is a whole number, fitted by refining
//! the parameters for every d up to [`MAX_DELAY_PERIODS`] and keeping the best.
//!
//! **Cost**: the mean of (Δx/1 mm)² + (Δp_a/1 bar)² + (Δp_b/1 bar)² over the samples, minimized
//! over the logarithms of the parameters (each stays positive, and a step is relative) by the
//! Nelder–Mead simplex of `argmin`.
//!
//! **Uncertainty**: the Gauss–Newton covariance σ²·(JᵀJ)⁻¹ at the optimum, J the central-difference
//! Jacobian of the scaled residuals, σ² their variance inflated by (1 + ρ)/(1 − ρ) for their
//! lag-one correlation ρ (a segment's errors are far from independent).

use super::force_balance::{Estimate, correlation_inflation};
use super::recording::Recording;
use crate::error::{BenchError, Result};
use argmin::core::{CostFunction, Executor, State};
use argmin::solver::neldermead::NelderMead;
use nalgebra::DMatrix;
use valveless_env::params::PlantParams;
use valveless_env::plant::Plant;

/// Length of a replay segment [s].
pub const SEGMENT_S: f64 = 1.0;

/// Below this smoothed speed a segment starts with the rod stuck [m/s].
pub const STICK_SPEED_M_PER_S: f64 = 5e-4;

/// Largest transport delay tried [control periods].
pub const MAX_DELAY_PERIODS: u32 = 4;

/// Scale of a position error in the cost [m].
const POSITION_SCALE_M: f64 = 1e-3;

/// Scale of a pressure error in the cost [Pa].
const PRESSURE_SCALE_PA: f64 = 1e5;

/// The parameters the replay refines, in the order of [`Candidate::values`].
pub const REFINED: [&str; 7] = [
    "moving_mass_kg",
    "bulk_modulus_scale",
    "friction_scale",
    "breakaway_ratio",
    "pump_time_constant_s",
    "dead_zone_scale",
    "leakage_scale",
];

/// Number of refined parameters.
pub const N: usize = REFINED.len();

/// A candidate for the refined parameters ([`REFINED`]), applied on a base parameter set by
/// [`apply`]: total moving mass [kg]; factors on the base's bulk modulus and on its F_c and b;
/// the breakaway ratio F_s/F_c; the pump time constant τ_p [s]; factors on the base's dead-zone
/// currents i_a, i_b and on its cross-port leakage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    /// The values, in the order of [`REFINED`].
    pub values: [f64; N],
}

impl Candidate {
    /// The value named `name` (one of [`REFINED`]).
    pub fn get(&self, name: &str) -> f64 {
        REFINED
            .iter()
            .position(|n| *n == name)
            .map_or(f64::NAN, |i| self.values[i])
    }
}

/// `base` with `candidate` and `delay_periods` applied (the mass goes to the added mass, or to
/// the platform if it is lighter than the base's platform).
pub fn apply(base: &PlantParams, candidate: &Candidate, delay_periods: u32) -> PlantParams {
    let [m, bulk, friction, breakaway, tau, dead_zone, leakage] = candidate.values;
    let mut p = *base;
    if m >= base.load.platform_mass_kg {
        p.load.added_mass_kg = m - base.load.platform_mass_kg;
    } else {
        p.load.platform_mass_kg = m;
        p.load.added_mass_kg = 0.0;
    }
    p.fluid.bulk_modulus_pa = base.fluid.bulk_modulus_pa * bulk;
    p.friction.coulomb_friction_n = base.friction.coulomb_friction_n * friction;
    p.friction.static_friction_n = p.friction.coulomb_friction_n * breakaway.max(1.0);
    p.friction.viscous_friction_n_s_per_m = base.friction.viscous_friction_n_s_per_m * friction;
    p.pump.time_constant_s = tau;
    p.pump.dead_zone_start_ma = base.pump.dead_zone_start_ma * dead_zone;
    p.pump.full_displacement_current_ma = base.pump.full_displacement_current_ma * dead_zone;
    p.pump.cross_port_leakage_m3_per_s_pa = base.pump.cross_port_leakage_m3_per_s_pa * leakage;
    p.sensors.delay_periods = delay_periods;
    p
}

/// The record's quantities at each sample that anchor a segment.
#[derive(Clone, Debug)]
pub(crate) struct Anchors {
    velocity_m_per_s: Vec<f64>,
    pressure_a_pa: Vec<f64>,
    pressure_b_pa: Vec<f64>,
}

impl Anchors {
    pub(crate) fn new(recording: &Recording) -> Self {
        let s = &recording.samples;
        let t = recording.period_s;
        let x = |k: usize| s[k.min(s.len() - 1)].sensed.position_m;
        // The five-point central difference: its error is O(T⁴·x⁽⁵⁾), where a smoothing fit
        // would lag the fast steps and the chirp by whole percent of their speed.
        let velocity = |k: usize| {
            if k < 2 || k + 2 >= s.len() {
                return 0.0;
            }
            (x(k - 2) - 8.0 * x(k - 1) + 8.0 * x(k + 1) - x(k + 2)) / (12.0 * t)
        };
        Self {
            velocity_m_per_s: (0..s.len())
                .map(velocity)
                .map(|v| if v.abs() < STICK_SPEED_M_PER_S { 0.0 } else { v })
                .collect(),
            // The samples as they are: the hydraulic mode swings the pressures within a period,
            // and an average would put the rod's fluid volumes off by the swing.
            pressure_a_pa: s.iter().map(|m| m.sensed.pressure_a_pa).collect(),
            pressure_b_pa: s.iter().map(|m| m.sensed.pressure_b_pa).collect(),
        }
    }
}

/// A replay: the simulated position and pressures beside the recorded ones.
#[derive(Clone, Debug, Default)]
pub struct Replay {
    /// Times of the compared samples [s].
    pub time_s: Vec<f64>,
    /// Recorded and simulated position [m].
    pub position_m: [Vec<f64>; 2],
    /// Recorded and simulated p_a [Pa].
    pub pressure_a_pa: [Vec<f64>; 2],
    /// Recorded and simulated p_b [Pa].
    pub pressure_b_pa: [Vec<f64>; 2],
    /// The segment each compared sample belongs to.
    pub segment: Vec<usize>,
    /// The simulation left the finite numbers (a candidate far off).
    pub diverged: bool,
}

/// RMS of the difference between two series.
fn rms(pair: &[Vec<f64>; 2]) -> f64 {
    let n = pair[0].len().max(1) as f64;
    (pair[0].iter().zip(&pair[1]).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / n).sqrt()
}

impl Replay {
    /// RMS position error [m].
    pub fn rms_position_m(&self) -> f64 {
        rms(&self.position_m)
    }
    /// RMS p_a error [Pa].
    pub fn rms_pressure_a_pa(&self) -> f64 {
        rms(&self.pressure_a_pa)
    }
    /// RMS p_b error [Pa].
    pub fn rms_pressure_b_pa(&self) -> f64 {
        rms(&self.pressure_b_pa)
    }

    /// The scaled residuals, three per sample.
    fn residuals(&self) -> Vec<f64> {
        let mut r = Vec::with_capacity(3 * self.time_s.len());
        for k in 0..self.time_s.len() {
            r.push((self.position_m[1][k] - self.position_m[0][k]) / POSITION_SCALE_M);
            r.push((self.pressure_a_pa[1][k] - self.pressure_a_pa[0][k]) / PRESSURE_SCALE_PA);
            r.push((self.pressure_b_pa[1][k] - self.pressure_b_pa[0][k]) / PRESSURE_SCALE_PA);
        }
        r
    }

    /// The cost the refinement minimizes (module doc).
    pub fn cost(&self) -> f64 {
        self.cost_without(None)
    }

    /// The cost over the samples outside block `left_out` (of [`JACKKNIFE_BLOCKS`] blocks of
    /// whole segments, in time order), or over all.
    pub fn cost_without(&self, left_out: Option<usize>) -> f64 {
        if self.diverged || self.time_s.is_empty() {
            return f64::MAX;
        }
        let segments = self.segment.last().map_or(1, |s| s + 1);
        let r = self.residuals();
        let mut sum = 0.0;
        let mut count = 0;
        for (k, seg) in self.segment.iter().enumerate() {
            if left_out.is_some_and(|b| seg * JACKKNIFE_BLOCKS / segments == b) {
                continue;
            }
            sum += r[3 * k].powi(2) + r[3 * k + 1].powi(2) + r[3 * k + 2].powi(2);
            count += 1;
        }
        if count == 0 { f64::MAX } else { sum / count as f64 }
    }
}

/// Replays `recording` through a plant of `params` with its `sensors.delay_periods` (module doc).
pub(crate) fn replay(recording: &Recording, params: &PlantParams, anchors: &Anchors) -> Replay {
    let s = &recording.samples;
    let d = params.sensors.delay_periods as usize;
    let t = recording.period_s;
    let segment = ((SEGMENT_S / t).round() as usize).max(1);
    let mut out = Replay::default();
    if s.len() <= d + 1 {
        return out;
    }
    let mut plant = Plant::new(*params, s[d].sensed.position_m);
    // State k is compared with sample k + d; the last state is s.len() − 1 − d.
    let last_state = s.len() - 1 - d;
    let mut start = 0;
    let mut index = 0;
    while start < last_state {
        let mut state = *plant.state();
        let a = start + d;
        state.position_m = s[a].sensed.position_m;
        state.velocity_m_per_s = anchors.velocity_m_per_s[a];
        state.pressure_a_pa = anchors.pressure_a_pa[a];
        state.pressure_b_pa = anchors.pressure_b_pa[a];
        state.filtered_pressure_a_pa = state.pressure_a_pa;
        state.filtered_pressure_b_pa = state.pressure_b_pa;
        plant.set_state(state);
        let end = (start + segment).min(last_state);
        for k in start..end {
            plant.set_shaft_speed_rpm(s[k + d].sensed.shaft_speed_rpm.max(0.0));
            plant.advance(&s[k].command, t);
            let now = plant.state();
            let seen = &s[k + 1 + d].sensed;
            if !(now.position_m.is_finite() && now.filtered_pressure_a_pa.is_finite()) {
                out.diverged = true;
                return out;
            }
            out.time_s.push((k + 1 + d) as f64 * t);
            out.segment.push(index);
            out.position_m[0].push(seen.position_m);
            out.position_m[1].push(now.position_m);
            out.pressure_a_pa[0].push(seen.pressure_a_pa);
            out.pressure_a_pa[1].push(now.filtered_pressure_a_pa);
            out.pressure_b_pa[0].push(seen.pressure_b_pa);
            out.pressure_b_pa[1].push(now.filtered_pressure_b_pa);
        }
        start = end;
        index += 1;
    }
    out
}

/// The replay cost of a point of the optimizer's (logarithmic) space.
struct Problem<'a> {
    recording: &'a Recording,
    base: &'a PlantParams,
    start: [f64; N],
    delay_periods: u32,
    anchors: &'a Anchors,
    left_out: Option<usize>,
}

impl Problem<'_> {
    fn candidate(&self, u: &[f64]) -> Candidate {
        let mut v = self.start;
        for (x, ui) in v.iter_mut().zip(u) {
            *x *= ui.clamp(-3.0, 3.0).exp();
        }
        Candidate { values: v }
    }

    fn replay_at(&self, u: &[f64]) -> Replay {
        let params = apply(self.base, &self.candidate(u), self.delay_periods);
        replay(self.recording, &params, self.anchors)
    }
}

impl CostFunction for Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, u: &Self::Param) -> std::result::Result<f64, argmin::core::Error> {
        Ok(self.replay_at(u).cost_without(self.left_out))
    }
}

/// The refined parameters of one delay, with the cost and the optimizer's work.
#[derive(Clone, Debug)]
pub struct Refinement {
    /// The best candidate.
    pub candidate: Candidate,
    /// The delay it was fitted with [periods].
    pub delay_periods: u32,
    /// The replay cost there.
    pub cost: f64,
    /// Replays the optimizer ran.
    pub evaluations: u64,
}

/// Where [`scan`] looks for each refined parameter: the lowest and highest value (a factor on
/// the current value for the mass, absolute otherwise) and the number of points, log-spaced.
const SCAN_RANGES: [(f64, f64, usize, bool); N] = [
    (0.8, 1.25, 19, true),  // mass, × the force balance's
    (0.3, 2.0, 25, false),  // β scale (Fig. 3.11: −50%; entrained air more)
    (0.5, 2.0, 15, true),   // friction, × the force balance's
    (1.0, 5.0, 15, false),  // breakaway ratio F_s/F_c
    (0.05, 0.8, 25, false), // τ_p [s]: 0.2…3 Hz
    (0.7, 1.4, 36, false),  // dead-zone scale
    (0.1, 10.0, 15, true),  // leakage, × the preset's
];

/// The order of the scans: the pump's gain and lag first (they move the position the most),
/// then the bulk modulus, the mass and the rest.
const SCAN_ORDER: [usize; N] = [5, 4, 1, 0, 2, 3, 6];

/// Coordinate scans: each parameter in [`SCAN_ORDER`] in turn set to the best of its
/// [`SCAN_RANGES`] grid with the others held, `sweeps` times; `only` limits the scans to the
/// first parameters of the order. The replay cost is rugged (stick-slip and the lightly damped
/// hydraulic mode make it jump once a parameter is a few percent off), so the simplex starts
/// from the grid's best instead of from the preset.
pub fn scan(
    recording: &Recording,
    base: &PlantParams,
    start: &Candidate,
    delay_periods: u32,
    sweeps: usize,
    only: usize,
) -> Refinement {
    let anchors = Anchors::new(recording);
    let mut current = *start;
    let mut cost = replay(recording, &apply(base, &current, delay_periods), &anchors).cost();
    let mut evaluations = 1;
    for _ in 0..sweeps {
        for &i in SCAN_ORDER.iter().take(only) {
            let (lo, hi, points, relative) = SCAN_RANGES[i];
            let (lo, hi) = if relative {
                (lo * start.values[i], hi * start.values[i])
            } else {
                (lo, hi)
            };
            for j in 0..points {
                let mut trial = current;
                trial.values[i] = lo * (hi / lo).powf(j as f64 / (points - 1) as f64);
                let c = replay(recording, &apply(base, &trial, delay_periods), &anchors).cost();
                evaluations += 1;
                if c < cost {
                    cost = c;
                    current = trial;
                }
            }
        }
    }
    Refinement {
        candidate: current,
        delay_periods,
        cost,
        evaluations,
    }
}

/// Minimizes the replay cost over the refined parameters from `start` at a fixed delay.
pub fn refine(
    recording: &Recording,
    base: &PlantParams,
    start: &Candidate,
    delay_periods: u32,
    max_iterations: u64,
    left_out: Option<usize>,
) -> Result<Refinement> {
    let anchors = Anchors::new(recording);
    let problem = Problem {
        recording,
        base,
        start: start.values,
        delay_periods,
        anchors: &anchors,
        left_out,
    };
    // A simplex of relative steps of 3% around the start (a scan's best).
    let mut simplex = vec![vec![0.0; N]];
    for i in 0..N {
        let mut v = vec![0.0; N];
        v[i] = 0.03;
        simplex.push(v);
    }
    let fail = |e: argmin::core::Error| BenchError::Identify {
        origin: recording.origin.clone(),
        reason: format!("the simulation-error fit failed: {e}"),
    };
    let solver = NelderMead::new(simplex).with_sd_tolerance(1e-7).map_err(fail)?;
    let result = Executor::new(problem, solver)
        .configure(|state| state.max_iters(max_iterations))
        .run()
        .map_err(fail)?;
    let state = result.state();
    let u = state.get_best_param().cloned().unwrap_or_else(|| vec![0.0; N]);
    let evaluations = state.get_func_counts().values().sum();
    let problem = result.problem.problem.as_ref();
    let candidate = problem.map_or(*start, |p| p.candidate(&u));
    Ok(Refinement {
        candidate,
        delay_periods,
        cost: state.get_best_cost(),
        evaluations,
    })
}

/// The standard uncertainty of each refined parameter and the pairs the record cannot tell
/// apart, from the Gauss–Newton covariance at `refinement` (module doc).
pub struct Covariance {
    /// 1σ of each of [`REFINED`], in its own unit.
    pub sigma: [f64; N],
    /// Correlation coefficients between the refined parameters.
    pub correlation: [[f64; N]; N],
}

/// The covariance of `refinement` (module doc).
pub fn covariance(recording: &Recording, base: &PlantParams, refinement: &Refinement) -> Covariance {
    let anchors = Anchors::new(recording);
    let problem = Problem {
        recording,
        base,
        start: refinement.candidate.values,
        delay_periods: refinement.delay_periods,
        anchors: &anchors,
        left_out: None,
    };
    let centre = problem.replay_at(&[0.0; N]).residuals();
    let h = 0.02;
    let mut jacobian = DMatrix::<f64>::zeros(centre.len(), N);
    for i in 0..N {
        let mut up = [0.0; N];
        up[i] = h;
        let mut down = [0.0; N];
        down[i] = -h;
        let (a, b) = (problem.replay_at(&up).residuals(), problem.replay_at(&down).residuals());
        for (r, (x, y)) in a.iter().zip(&b).enumerate().take(centre.len()) {
            jacobian[(r, i)] = (x - y) / (2.0 * h);
        }
    }
    let n = centre.len();
    let rss: f64 = centre.iter().map(|e| e * e).sum();
    let variance = rss / (n.saturating_sub(N).max(1)) as f64 * correlation_inflation(&centre);
    let information = jacobian.transpose() * &jacobian;
    let inverse = information
        .clone()
        .try_inverse()
        .or_else(|| information.pseudo_inverse(1e-12).ok())
        .unwrap_or_else(|| DMatrix::from_element(N, N, f64::INFINITY));
    let values = refinement.candidate.values;
    let mut sigma = [0.0; N];
    let mut correlation = [[0.0; N]; N];
    for i in 0..N {
        // A relative σ in the logarithmic space is a relative σ of the value.
        sigma[i] = values[i] * (variance * inverse[(i, i)]).max(0.0).sqrt();
        for j in 0..N {
            let denominator = (inverse[(i, i)] * inverse[(j, j)]).sqrt();
            correlation[i][j] = if denominator > 0.0 {
                inverse[(i, j)] / denominator
            } else {
                0.0
            };
        }
    }
    Covariance { sigma, correlation }
}

/// Blocks of the delete-one jackknife over segments.
pub const JACKKNIFE_BLOCKS: usize = 5;

/// Simplex iterations of each jackknife refit (from the full fit's optimum).
const JACKKNIFE_ITERATIONS: u64 = 120;

/// The delete-one jackknife over [`JACKKNIFE_BLOCKS`] blocks of segments: the fit repeated with
/// each block left out of the cost, and the spread of the refits,
/// σ² = (B − 1)/B·Σ (θ_b − θ̄)², per refined parameter. Unlike the Gauss–Newton covariance it
/// sees how much the answer depends on which part of the record it came from.
pub fn jackknife(recording: &Recording, base: &PlantParams, refinement: &Refinement) -> Result<[f64; N]> {
    let mut refits = Vec::with_capacity(JACKKNIFE_BLOCKS);
    for block in 0..JACKKNIFE_BLOCKS {
        let r = refine(
            recording,
            base,
            &refinement.candidate,
            refinement.delay_periods,
            JACKKNIFE_ITERATIONS,
            Some(block),
        )?;
        refits.push(r.candidate.values);
    }
    let b = JACKKNIFE_BLOCKS as f64;
    let mut sigma = [0.0; N];
    for (i, s) in sigma.iter_mut().enumerate() {
        let mean = refits.iter().map(|v| v[i]).sum::<f64>() / b;
        *s = ((b - 1.0) / b * refits.iter().map(|v| (v[i] - mean).powi(2)).sum::<f64>()).sqrt();
    }
    Ok(sigma)
}

/// The replay of `recording` under `params` (for the fit report and the held-out check).
pub fn replay_with(recording: &Recording, params: &PlantParams) -> Replay {
    replay(recording, params, &Anchors::new(recording))
}

/// An [`Estimate`] of a candidate's entry `i` with its σ.
pub fn estimate_of(candidate: &Candidate, cov: &Covariance, i: usize) -> Estimate {
    Estimate {
        value: candidate.values[i],
        sigma: cov.sigma[i],
    }
}
