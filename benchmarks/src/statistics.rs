//! Interval estimates of the leaderboard: how sure a score is, and how likely one controller
//! beats another (Agarwal et al., "Deep Reinforcement Learning at the Edge of the Statistical
//! Precipice", NeurIPS 2021; the definitions of their reference package `rliable` 1.2.0).
//!
//! A controller's runs form a score matrix: one **stratum** per scenario, holding its scores
//! over the seeds (a failed run scores 0 and stays in). Every estimate below is a function of
//! that matrix, and every interval is a **stratified bootstrap**: each of
//! [`BOOTSTRAP_RESAMPLES`] resamples draws, within every scenario independently, as many seeds
//! as it ran, with replacement (so each scenario keeps its weight), and computes the estimate on
//! the resample. The 95% interval is the **percentile interval** of those resampled estimates:
//! their 2.5th and 97.5th percentiles, interpolated linearly between order statistics (NumPy's
//! default `percentile`, as `scipy.stats.bootstrap(method="percentile")` computes it).
//!
//! - **score**: the mean over all runs (the leaderboard's score); `score_ci95` its interval.
//! - **IQM**, the interquartile mean: the mean of the middle half of all runs' scores, pooled
//!   over scenarios and sorted, after cutting ⌊n/4⌋ from each end (`scipy.stats.trim_mean(x,
//!   0.25)`, as `rliable` computes it). It ignores the best and worst quarter, so one lucky or
//!   one failed run moves it less than the mean; `iqm_ci95` its interval.
//! - **probability of improvement** P(X > Y) of controller X over Y: the mean over the
//!   scenarios both ran of the probability that a run of X on that scenario scores higher than
//!   a run of Y (a tie counts 1/2): the Mann–Whitney U statistic over all seed pairs divided by
//!   their number. 0.5 means neither is better; its interval resamples X's and Y's seeds
//!   independently within each scenario.
//!
//! Seeds within a scenario are sorted before resampling and each estimate draws from its own
//! generator (PCG-64, seeded from [`BOOTSTRAP_SEED`] and the controller specs it concerns), so
//! the numbers are reproducible from the runs alone: the same runs give the same intervals in
//! any order, on any thread count, and whatever else the results file holds.

use rand::{RngCore, SeedableRng};
use rand_pcg::Pcg64;

/// Bootstrap resamples per interval (SciPy's default is 9 999).
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;
/// Base seed of the bootstrap generators.
pub const BOOTSTRAP_SEED: u64 = 2021;
/// Coverage of the intervals.
pub const CONFIDENCE: f64 = 0.95;

/// A controller's scores: one stratum (scenario) per entry, each holding its runs' scores in
/// seed order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScoreMatrix {
    /// (scenario, scores over its seeds).
    pub strata: Vec<(String, Vec<f64>)>,
}

impl ScoreMatrix {
    /// The matrix of `(scenario, seed, score)` triples in any order: strata in the order of
    /// `scenario_order` (scenarios not in it after, by name), seeds sorted within each.
    pub fn of<'a>(runs: impl IntoIterator<Item = (&'a str, u64, f64)>, scenario_order: &[String]) -> Self {
        let mut cells: Vec<(&str, u64, f64)> = runs.into_iter().collect();
        let position = |s: &str| scenario_order.iter().position(|o| o == s).unwrap_or(usize::MAX);
        cells.sort_by(|a, b| (position(a.0), a.0, a.1).cmp(&(position(b.0), b.0, b.1)));
        let mut strata: Vec<(String, Vec<f64>)> = Vec::new();
        for (scenario, _, score) in cells {
            match strata.last_mut() {
                Some((s, scores)) if s == scenario => scores.push(score),
                _ => strata.push((scenario.to_owned(), vec![score])),
            }
        }
        Self { strata }
    }

    /// Every score, strata in order.
    pub fn pooled(&self) -> Vec<f64> {
        self.strata.iter().flat_map(|(_, s)| s.iter().copied()).collect()
    }

    /// The scores of `scenario`, if it ran.
    pub fn stratum(&self, scenario: &str) -> Option<&[f64]> {
        self.strata
            .iter()
            .find(|(s, _)| s == scenario)
            .map(|(_, v)| v.as_slice())
    }

    /// One stratified resample drawn with `rng`, written into `out` (pooled, strata in order).
    fn resample_into(&self, rng: &mut Pcg64, out: &mut Vec<f64>) {
        out.clear();
        for (_, scores) in &self.strata {
            for _ in 0..scores.len() {
                out.push(scores[index_below(rng, scores.len())]);
            }
        }
    }
}

/// The mean of `values` (NaN for none).
pub fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len() as f64
}

/// The interquartile mean of `values` (module docs); NaN for none.
pub fn iqm(values: &[f64]) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    iqm_of_sorted(&sorted)
}

fn iqm_of_sorted(sorted: &[f64]) -> f64 {
    let cut = sorted.len() / 4;
    mean(&sorted[cut..sorted.len() - cut])
}

/// The interval estimates of one controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimates {
    /// Mean score over all runs.
    pub score: f64,
    /// Its 95% stratified-bootstrap percentile interval.
    pub score_ci95: [f64; 2],
    /// Interquartile mean of all runs' scores.
    pub iqm: f64,
    /// Its 95% interval.
    pub iqm_ci95: [f64; 2],
}

/// The score and IQM of `matrix` with their intervals; `key` names the controller and seeds its
/// generator (module docs).
pub fn estimates(matrix: &ScoreMatrix, key: &str) -> Estimates {
    let pooled = matrix.pooled();
    let mut rng = generator(&[key]);
    let mut means = Vec::with_capacity(BOOTSTRAP_RESAMPLES);
    let mut iqms = Vec::with_capacity(BOOTSTRAP_RESAMPLES);
    let mut sample = Vec::with_capacity(pooled.len());
    if !pooled.is_empty() {
        for _ in 0..BOOTSTRAP_RESAMPLES {
            matrix.resample_into(&mut rng, &mut sample);
            means.push(mean(&sample));
            sample.sort_by(f64::total_cmp);
            iqms.push(iqm_of_sorted(&sample));
        }
    }
    Estimates {
        score: mean(&pooled),
        score_ci95: percentile_interval(&mut means),
        iqm: iqm(&pooled),
        iqm_ci95: percentile_interval(&mut iqms),
    }
}

/// P(X > Y) on the scenarios both ran (module docs); `None` if they share none.
pub fn probability_of_improvement(x: &ScoreMatrix, y: &ScoreMatrix) -> Option<f64> {
    let pairs = common_strata(x, y);
    (!pairs.is_empty()).then(|| mean(&pairs.iter().map(|(a, b)| mann_whitney(a, b)).collect::<Vec<_>>()))
}

/// P(X > Y) with its 95% interval (X's and Y's seeds resampled independently within each
/// scenario); `keys` name X and Y and seed the generator. `None` if they share no scenario.
pub fn probability_of_improvement_ci95(x: &ScoreMatrix, y: &ScoreMatrix, keys: [&str; 2]) -> Option<(f64, [f64; 2])> {
    let point = probability_of_improvement(x, y)?;
    let pairs = common_strata(x, y);
    let mut rng = generator(&keys);
    let (mut a, mut b) = (Vec::new(), Vec::new());
    let mut estimates = Vec::with_capacity(BOOTSTRAP_RESAMPLES);
    for _ in 0..BOOTSTRAP_RESAMPLES {
        let mut total = 0.0;
        for (xs, ys) in &pairs {
            a.clear();
            a.extend((0..xs.len()).map(|_| xs[index_below(&mut rng, xs.len())]));
            b.clear();
            b.extend((0..ys.len()).map(|_| ys[index_below(&mut rng, ys.len())]));
            total += mann_whitney(&a, &b);
        }
        estimates.push(total / pairs.len() as f64);
    }
    Some((point, percentile_interval(&mut estimates)))
}

fn common_strata<'a>(x: &'a ScoreMatrix, y: &'a ScoreMatrix) -> Vec<(&'a [f64], &'a [f64])> {
    x.strata
        .iter()
        .filter_map(|(s, xs)| y.stratum(s).map(|ys| (xs.as_slice(), ys)))
        .filter(|(xs, ys)| !xs.is_empty() && !ys.is_empty())
        .collect()
}

/// The share of pairs (x, y) with x > y, a tie counting 1/2: U / (n·m).
fn mann_whitney(xs: &[f64], ys: &[f64]) -> f64 {
    let mut wins = 0.0;
    for &x in xs {
        for &y in ys {
            wins += if x > y {
                1.0
            } else if x == y {
                0.5
            } else {
                0.0
            };
        }
    }
    wins / (xs.len() * ys.len()) as f64
}

/// The [`CONFIDENCE`] percentile interval of `samples` (sorted in place); NaNs for none.
fn percentile_interval(samples: &mut [f64]) -> [f64; 2] {
    samples.sort_by(f64::total_cmp);
    let alpha = (1.0 - CONFIDENCE) / 2.0;
    [percentile(samples, alpha), percentile(samples, 1.0 - alpha)]
}

/// The `q`-quantile of sorted `samples`, linear between order statistics (NumPy's default).
fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// The generator of the estimates concerning the controllers `keys` (module docs).
fn generator(keys: &[&str]) -> Pcg64 {
    // FNV-1a over the keys, each followed by a 0 byte: stable across platforms and Rust versions.
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for byte in keys.iter().flat_map(|k| k.bytes().chain([0])) {
        hash = (hash ^ u64::from(byte)).wrapping_mul(0x0000_0100_0000_01b3);
    }
    Pcg64::seed_from_u64(BOOTSTRAP_SEED ^ hash)
}

/// A uniform index below `n` (multiply-shift of a 64-bit draw; the bias, below n/2⁶⁴, is nil for
/// any number of seeds).
fn index_below(rng: &mut Pcg64, n: usize) -> usize {
    ((u128::from(rng.next_u64()) * n as u128) >> 64) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    fn matrix(strata: &[&[f64]]) -> ScoreMatrix {
        ScoreMatrix {
            strata: strata
                .iter()
                .enumerate()
                .map(|(i, s)| (format!("s{i}"), s.to_vec()))
                .collect(),
        }
    }

    #[test]
    fn iqm_cuts_a_quarter_from_each_end_as_scipy_trim_mean() {
        // n = 8: cut 2 from each end, mean of 3, 4, 5, 6.
        assert_eq!(iqm(&[8.0, 1.0, 7.0, 2.0, 6.0, 3.0, 5.0, 4.0]), 4.5);
        // n = 5: cut 1 from each end (⌊5/4⌋).
        assert_eq!(iqm(&[0.0, 10.0, 11.0, 12.0, 100.0]), 11.0);
        // n = 3: nothing cut.
        assert_eq!(iqm(&[1.0, 2.0, 6.0]), 3.0);
        assert!(iqm(&[]).is_nan());
    }

    #[test]
    fn percentiles_interpolate_linearly_as_numpy() {
        let sorted: Vec<f64> = (0..=10).map(f64::from).collect();
        assert_eq!(percentile(&sorted, 0.025), 0.25);
        assert_eq!(percentile(&sorted, 0.975), 9.75);
        assert_eq!(percentile(&[3.0], 0.975), 3.0);
    }

    #[test]
    fn probability_of_improvement_counts_ties_half_and_averages_over_scenarios() {
        let x = matrix(&[&[3.0, 3.0], &[1.0, 1.0]]);
        let y = matrix(&[&[1.0, 3.0], &[2.0, 2.0]]);
        // s0: pairs (3>1, 3=3, 3>1, 3=3) = 3/4; s1: 0.
        assert_eq!(probability_of_improvement(&x, &y), Some(0.375));
        assert_eq!(probability_of_improvement(&x, &x), Some(0.5));
        assert_eq!(probability_of_improvement(&x, &ScoreMatrix::default()), None);
    }

    #[test]
    fn intervals_are_reproducible_and_hold_the_estimate() {
        let m = matrix(&[&[10.0, 20.0, 30.0, 25.0, 15.0], &[80.0, 70.0, 90.0, 0.0, 85.0]]);
        let e = estimates(&m, "a");
        assert_eq!(e, estimates(&m, "a"), "deterministic");
        assert_ne!(
            e.score_ci95,
            estimates(&m, "b").score_ci95,
            "each controller its own stream"
        );
        assert!(e.score_ci95[0] < e.score && e.score < e.score_ci95[1], "{e:?}");
        assert!(e.iqm_ci95[0] <= e.iqm && e.iqm <= e.iqm_ci95[1], "{e:?}");
        // Strata keep their weight: a resample never mixes scenarios, so a scenario of identical
        // scores contributes no spread at all.
        let constant = matrix(&[&[50.0; 5], &[10.0; 5]]);
        assert_eq!(estimates(&constant, "c").score_ci95, [30.0, 30.0]);
    }

    #[test]
    fn the_matrix_orders_strata_by_the_suite_and_seeds_by_number() {
        let runs = [
            ("b", 2, 4.0),
            ("a", 2, 2.0),
            ("b", 1, 3.0),
            ("a", 1, 1.0),
            ("z", 1, 9.0),
        ];
        let m = ScoreMatrix::of(runs, &["b".into(), "a".into()]);
        assert_eq!(m.pooled(), [3.0, 4.0, 1.0, 2.0, 9.0]);
        let shuffled = ScoreMatrix::of(runs.iter().rev().copied(), &["b".into(), "a".into()]);
        assert_eq!(m, shuffled);
    }
}
