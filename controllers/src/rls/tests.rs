//! Behaviour of both RLS forms (DESIGN §3). Every experiment uses a fixed seed of
//! a tiny xorshift generator, so it is deterministic and needs no `rand`.

use super::*;

/// xorshift64* (Vigna 2016): enough randomness for regressors and disturbances.
struct XorShift(u64);

impl XorShift {
    fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// Uniform in [−1, 1).
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    /// ±1 with equal probability.
    fn sign(&mut self) -> f64 {
        if self.next_u64() >> 63 == 0 { 1.0 } else { -1.0 }
    }
}

/// Model 7.11 of the testbed-like example: θ* = [a1, a2, b], poles 0.941 and 0.659, DC gain
/// b/(1 + a1 + a2) = 2.5.
const THETA_711: [f64; 3] = [-1.6, 0.62, 0.05];

fn config(form: RlsForm, forgetting: f64) -> RlsConfig {
    RlsConfig {
        form,
        forgetting,
        ..RlsConfig::default()
    }
}

fn max_abs<const N: usize>(m: &[[f64; N]; N]) -> f64 {
    m.iter().flatten().fold(0.0, |a: f64, x| a.max(x.abs()))
}

fn max_abs_diff<const N: usize>(a: &[[f64; N]; N], b: &[[f64; N]; N]) -> f64 {
    let mut d: f64 = 0.0;
    for i in 0..N {
        for j in 0..N {
            d = d.max((a[i][j] - b[i][j]).abs());
        }
    }
    d
}

fn asymmetry<const N: usize>(p: &[[f64; N]; N]) -> f64 {
    let mut w: f64 = 0.0;
    for i in 0..N {
        for j in 0..N {
            w = w.max((p[i][j] - p[j][i]).abs());
        }
    }
    w
}

/// vᵀPv.
fn quadratic<const N: usize>(p: &[[f64; N]; N], v: &[f64; N]) -> f64 {
    let mut s = 0.0;
    for i in 0..N {
        for j in 0..N {
            s += v[i] * p[i][j] * v[j];
        }
    }
    s
}

fn in_box<const N: usize>(theta: &[f64; N], lower: &[f64], upper: &[f64]) -> bool {
    (0..N).all(|i| lower[i] <= theta[i] && theta[i] <= upper[i])
}

/// Runs the same samples through a standard and a square-root estimator of `cfg` and returns
/// the largest relative parameter difference and the largest covariance difference relative to
/// max |P|, over all updates.
fn compare_forms(cfg: &RlsConfig, seed: u64, updates: usize) -> (f64, f64) {
    let mut standard = StandardRls::<3>::from_config(cfg, [0.0; 3]).unwrap();
    let mut square_root = SquareRootRls::<3>::from_config(cfg, [0.0; 3]).unwrap();
    let mut rng = XorShift(seed);
    let (mut worst_theta, mut worst_p): (f64, f64) = (0.0, 0.0);
    for _ in 0..updates {
        let phi = [rng.uniform(), rng.uniform(), rng.uniform()];
        let y = dot(&phi, &THETA_711) + 0.1 * rng.uniform();
        let a = standard.update(&phi, y).unwrap();
        let b = square_root.update(&phi, y).unwrap();
        assert_eq!(a.skipped, b.skipped, "the forms took different dead-zone decisions");
        for (x, z) in standard.parameters().iter().zip(square_root.parameters()) {
            worst_theta = worst_theta.max((x - z).abs() / x.abs().max(z.abs()).max(1e-300));
        }
        let (p, q) = (standard.covariance(), square_root.covariance());
        worst_p = worst_p.max(max_abs_diff(&p, &q) / max_abs(&p));
    }
    (worst_theta, worst_p)
}

/// Test 1 (DESIGN §3: "the square-root form must equal the standard form numerically where both
/// are well conditioned"). Regressors uniform in [−1, 1]³ (condition of E[φφᵀ] = 1), noise 0.1,
/// 1000 updates, λ = 0.98 and 1, with and without the dead zones (Lemmas 6.2 and 6.4: the
/// weighted sample √w·φ, √w·y in the square-root form is the standard form's weighted update).
/// Measured over the 12 combinations (λ, rotation, dead zone): θ within 6.0e-13 relative, P within
/// 8.2e-14 relative to max |P| (λ = 0.98: P ≈ 0.06; λ = 1: P ≈ 3e-3 after 1000 samples), and the
/// same dead-zone decision on every sample; the bound asked for is 1e-9.
#[test]
fn square_root_equals_standard_where_well_conditioned() {
    let dead_zones = [
        DeadZone::None,
        DeadZone::Absolute { delta: 0.05 },
        DeadZone::Relative {
            alpha: 0.5,
            beta: 1.0,
            epsilon: 0.01,
            epsilon0: 0.05,
            sigma0: 0.9,
            v: None,
        },
    ];
    for forgetting in [0.98, 1.0] {
        for rotation in [Rotation::Givens, Rotation::Householder] {
            for dead_zone in &dead_zones {
                let cfg = RlsConfig {
                    rotation,
                    dead_zone: dead_zone.clone(),
                    ..config(RlsForm::SquareRoot, forgetting)
                };
                let (d_theta, d_p) = compare_forms(&cfg, 0x5eed_0001, 1000);
                let label = format!("λ = {forgetting}, {rotation:?}, {dead_zone:?}");
                eprintln!("{label}: θ within {d_theta:.1e} relative, P within {d_p:.1e} of max |P|");
                assert!(d_theta < 1e-9, "{label}: θ differs by {d_theta:e} relative");
                assert!(d_p < 1e-9, "{label}: P differs by {d_p:e} relative to max |P|");
            }
        }
    }
}

/// Fact 1 of §6.4: the lower-triangular post-array with positive diagonal is unique, so the
/// Givens rotations and the Householder reflections of Eq. 6.21 give the same S. Measured over
/// 1000 updates with regressor components of scale 1, 10 and 0.1: S within 8.8e-15 of max |S|,
/// i.e. round-off (asserted: 1e-12).
#[test]
fn givens_and_householder_give_the_same_factor() {
    let make = |rotation| {
        let cfg = RlsConfig {
            rotation,
            ..config(RlsForm::SquareRoot, 0.98)
        };
        SquareRootRls::<3>::from_config(&cfg, [0.0; 3]).unwrap()
    };
    let (mut givens, mut householder) = (make(Rotation::Givens), make(Rotation::Householder));
    let mut rng = XorShift(7);
    let mut worst: f64 = 0.0;
    for _ in 0..1000 {
        let phi = [rng.uniform(), 10.0 * rng.uniform(), 0.1 * rng.uniform()];
        let y = dot(&phi, &THETA_711) + 0.01 * rng.uniform();
        givens.update(&phi, y).unwrap();
        householder.update(&phi, y).unwrap();
        worst = worst.max(max_abs_diff(givens.factor(), householder.factor()) / max_abs(givens.factor()));
        let s = householder.factor();
        assert!((0..3).all(|j| s[j][j] > 0.0) && s[0][1] == 0.0 && s[0][2] == 0.0 && s[1][2] == 0.0);
    }
    eprintln!("Givens vs Householder: S within {worst:.1e} relative");
    assert!(worst < 1e-12, "S differs by {worst:e} relative");
}

/// Test 2 (Figs. 7.5–7.6 without noise): model 7.11, y(n) = −a1·y(n−1) − a2·y(n−2) + b·u(n−1),
/// driven by a random ±1 input held for 1–8 samples (persistently exciting of every order we
/// need), default configuration (λ = 0.98). After 2000 samples both forms are within 1e-6 of θ*;
/// measured: within 3.3e-16. Without noise the only error left is the prior's,
/// (Σλⁿ⁻ⁱφφᵀ + λⁿP(0)⁻¹)⁻¹·λⁿP(0)⁻¹·(θ(0) − θ*), which fades as λⁿ (0.98²⁰⁰⁰ = 3e-18).
#[test]
fn identifies_model_7_11_from_noise_free_data() {
    for form in [RlsForm::SquareRoot, RlsForm::Standard] {
        let mut rls = Rls::<3>::from_config(&config(form, 0.98), [0.0; 3]).unwrap();
        let mut rng = XorShift(42);
        let (mut y1, mut y2, mut u, mut hold) = (0.0, 0.0, 1.0, 0u64);
        for _ in 0..2000 {
            let phi = [-y1, -y2, u];
            let y = dot(&phi, &THETA_711);
            rls.update(&phi, y).unwrap();
            (y2, y1) = (y1, y);
            if hold == 0 {
                u = rng.sign();
                hold = rng.next_u64() % 8;
            } else {
                hold -= 1;
            }
        }
        let error = (0..3)
            .map(|i| (rls.parameters()[i] - THETA_711[i]).abs())
            .fold(0.0, f64::max);
        eprintln!("{form:?}: max |θ − θ*| = {error:.1e}");
        assert!(error < 1e-6, "{form:?}: θ = {:?}, error {error:e}", rls.parameters());
    }
}

/// Test 3 (windup). The regressor only excites d = [1, 2, −1]/√6 (φ = u·d with
/// random |u| ∈ [0.5, 1.5]); then P = α(I − ddᵀ) + β·ddᵀ and the unexcited eigenvalue α is vᵀPv
/// for any unit v ⊥ d. Without a bound, α grows by exactly 1/λ = 1.0204 per update (checked to
/// 1e-12 relative on each of 200 updates, measured ≤ 1e-15) to 10³·0.98⁻²⁰⁰ = 5.7e4 from
/// P(0) = 10³·I. With the default trace limit (10⁴), tr P never exceeds 10⁴ over 10⁴ updates,
/// whereas unbounded α would reach 10³·0.98⁻¹⁰⁰⁰⁰ ≈ 5e90.
#[test]
fn covariance_winds_up_by_one_over_lambda_without_a_bound() {
    let s6 = 6f64.sqrt();
    let d = [1.0 / s6, 2.0 / s6, -1.0 / s6];
    let v1 = [1.0 / 2f64.sqrt(), 0.0, 1.0 / 2f64.sqrt()];
    // v2 = d × v1, unit because d ⊥ v1.
    let v2 = [
        d[1] * v1[2] - d[2] * v1[1],
        d[2] * v1[0] - d[0] * v1[2],
        d[0] * v1[1] - d[1] * v1[0],
    ];
    for form in [RlsForm::SquareRoot, RlsForm::Standard] {
        let unbounded = RlsConfig {
            covariance_bound: CovarianceBound::None,
            ..config(form, 0.98)
        };
        let mut rls = Rls::<3>::from_config(&unbounded, [0.0; 3]).unwrap();
        let mut rng = XorShift(3);
        let mut worst_ratio: f64 = 0.0;
        let mut previous = [quadratic(&rls.covariance(), &v1), quadratic(&rls.covariance(), &v2)];
        for n in 0..200 {
            let u = rng.sign() * (1.0 + 0.5 * rng.uniform());
            rls.update(&d.map(|x| u * x), u).unwrap();
            let p = rls.covariance();
            for (k, v) in [v1, v2].iter().enumerate() {
                let now = quadratic(&p, v);
                let ratio = now / previous[k];
                worst_ratio = worst_ratio.max((ratio * 0.98 - 1.0).abs());
                assert!((ratio * 0.98 - 1.0).abs() < 1e-12, "{form:?} n = {n}: ratio {ratio}");
                previous[k] = now;
            }
        }
        eprintln!("{form:?}: largest |ratio·λ − 1| = {worst_ratio:.1e}");
        let grown = previous[0] / (1e3 * 0.98f64.powi(-200));
        assert!((grown - 1.0).abs() < 1e-12, "{form:?}: {grown}");

        let mut bounded = Rls::<3>::from_config(&config(form, 0.98), [0.0; 3]).unwrap();
        let mut bound_acted = 0;
        for _ in 0..10_000 {
            let u = rng.sign() * (1.0 + 0.5 * rng.uniform());
            let update = bounded.update(&d.map(|x| u * x), u).unwrap();
            bound_acted += usize::from(update.covariance_bounded);
            assert!(bounded.covariance_trace() <= 1e4 * (1.0 + 1e-12));
        }
        // tr P = 2α + β with β → 0 reaches 10⁴ when α = 10³·0.98⁻ⁿ = 5·10³, after
        // ln 5/ln(1/0.98) ≈ 80 updates; from then on the limit acts on every update.
        assert!(bound_acted > 9_900, "{form:?}: bound acted {bound_acted} times");
    }
}

/// Covariance resetting: P returns to P(0) whenever tr P exceeds the limit.
#[test]
fn covariance_reset_returns_to_the_initial_covariance() {
    for form in [RlsForm::SquareRoot, RlsForm::Standard] {
        let cfg = RlsConfig {
            covariance_bound: CovarianceBound::Reset { max_trace: 4e3 },
            ..config(form, 0.98)
        };
        let mut rls = Rls::<3>::from_config(&cfg, [0.0; 3]).unwrap();
        // No excitation at all (φ = 0): tr P = 3e3·0.98⁻ⁿ passes 4e3 at n = 15.
        let mut resets = vec![];
        for n in 1..=40 {
            if rls.update(&[0.0; 3], 0.0).unwrap().covariance_bounded {
                resets.push(n);
                assert_eq!(rls.covariance(), scaled_identity::<3>(1e3));
            }
        }
        assert_eq!(resets, [15, 30], "{form:?}");
    }
}

/// One run of the round-off experiment of test 4 over `UPDATES` samples.
#[derive(Debug)]
struct RoundOff {
    /// Standard-form updates rejected because P lost definiteness.
    standard_rejected: usize,
    /// The first of them, with its failed Cholesky pivot.
    standard_first_rejection: Option<(usize, f64)>,
    /// The largest φᵀPφ seen by the standard form.
    standard_max_phi_p_phi: f64,
    /// The largest asymmetry of the standard form's P relative to max |P|.
    standard_asymmetry: f64,
    /// The smallest Cholesky pivot of the standard form's accepted P relative to max |P|: its
    /// margin of definiteness (≈ the smallest over the largest eigenvalue).
    standard_min_pivot: f64,
    /// Updates after which S had a non-positive diagonal (must be 0).
    square_root_bad_diagonal: usize,
    /// Updates after which a Cholesky factorization of the formed S·Sᵀ failed.
    square_root_cholesky_failures: usize,
    /// The largest asymmetry of S·Sᵀ.
    square_root_asymmetry: f64,
    /// The largest tr P of the square-root form.
    square_root_max_trace: f64,
}

const UPDATES: usize = 1_000_000;

fn round_off_run(mut regressor: impl FnMut(usize, &mut XorShift) -> ([f64; 3], f64)) -> RoundOff {
    let cfg = config(RlsForm::SquareRoot, 0.98);
    let mut standard = StandardRls::<3>::from_config(&cfg, [0.0; 3]).unwrap();
    let mut square_root = SquareRootRls::<3>::from_config(&cfg, [0.0; 3]).unwrap();
    let mut rng = XorShift(0x9e37_79b9_7f4a_7c15);
    let mut run = RoundOff {
        standard_rejected: 0,
        standard_first_rejection: None,
        standard_max_phi_p_phi: 0.0,
        standard_asymmetry: 0.0,
        standard_min_pivot: f64::INFINITY,
        square_root_bad_diagonal: 0,
        square_root_cholesky_failures: 0,
        square_root_asymmetry: 0.0,
        square_root_max_trace: 0.0,
    };
    for n in 0..UPDATES {
        let (phi, y) = regressor(n, &mut rng);
        run.standard_max_phi_p_phi = run.standard_max_phi_p_phi.max(quadratic(&standard.covariance(), &phi));
        match standard.update(&phi, y) {
            Ok(_) => {}
            Err(RlsError::CovarianceNotPositiveDefinite { value, .. }) => {
                run.standard_rejected += 1;
                run.standard_first_rejection.get_or_insert((n, value));
            }
            Err(e) => panic!("standard form, update {n}: {e}"),
        }
        square_root.update(&phi, y).unwrap();
        let s = square_root.factor();
        run.square_root_bad_diagonal += usize::from((0..3).any(|j| s[j][j] <= 0.0 || s[j][j].is_nan()));
        let p = square_root.covariance();
        run.square_root_cholesky_failures += usize::from(cholesky(&p, "test").is_err());
        run.square_root_asymmetry = run.square_root_asymmetry.max(asymmetry(&p));
        run.square_root_max_trace = run.square_root_max_trace.max(square_root.covariance_trace());
        let q = standard.covariance();
        run.standard_asymmetry = run.standard_asymmetry.max(standard.asymmetry() / max_abs(&q));
        let l = cholesky(&q, "test").expect("the standard form only accepts definite updates");
        let pivot = (0..3).map(|j| l[j][j] * l[j][j]).fold(f64::INFINITY, f64::min);
        run.standard_min_pivot = run.standard_min_pivot.min(pivot / max_abs(&q));
    }
    run
}

/// Test 4 (DESIGN §3: "keep the covariance positive definite where the standard form loses
/// it"), 10⁶ updates with λ = 0.98 and the default trace limit 10⁴, two experiments.
///
/// **(a) Model 7.11 at rest**, SI units: y = 0.25 m ± 1 µm, u = 700 mA ± 1 µA and
/// φ(n) = [−y(n−1), −y(n−2), u(n−1)], so the first two components agree to 8e-6 and the third is
/// 2800 times larger. Measured: the standard form did **not** lose definiteness — 0 rejected
/// updates; its smallest Cholesky pivot came down to 4.0e-16 of max |P| (a condition number of
/// about 2.5e15, the data's, not round-off's) and its asymmetry stayed below 1.2e-18 of max |P|.
/// The square-root form: exactly symmetric, positive diagonal, Cholesky of S·Sᵀ succeeds on every
/// update, tr P ≤ 10⁴·(1 + 7e-16). Asserted as measured.
///
/// **(b) Large dynamic range**: φ = a·[1, 1 + 1e-6·r1, 1 + 1e-6·r2] (collinear to 1e-6), amplitude
/// a = 10⁻³ for 999 samples and 10⁴ on every 1000th (a range of 10⁷), y = φᵀθ* ± 1e-6. Between
/// bursts P winds up to the trace limit; a burst then has φᵀPφ up to 1.0e11 and the printed update
/// P − kφᵀP cancels to round-off level. Measured: the standard form's P first loses definiteness at
/// update 692 342 (Cholesky pivot −2.3e-13), and from then on on 299 872 of the remaining 307 658
/// updates, all rejected (so it has in effect stopped learning), with an asymmetry of up to 2.6e-5
/// of max |P|. The square-root form: positive diagonal on every update, P = S·Sᵀ exactly symmetric,
/// Cholesky of S·Sᵀ succeeds on all 10⁶ updates, tr P ≤ 10⁴·(1 + 7e-16).
///
/// (With bursts of 10⁶ or more, found while designing this test, S still keeps its positive
/// diagonal, but even forming S·Sᵀ in floating point can then fail a Cholesky factorization, since
/// P's condition number exceeds 1/ε: consumers should use S rather than refactorize P.)
#[test]
fn round_off_over_a_million_updates() {
    // y(n) = 0.25 m ± 1 µm, u(n) = 700 mA ± 1 µA; φ(n) = [−y(n−1), −y(n−2), u(n−1)].
    let (mut y1, mut y2, mut u1) = (0.25, 0.25, 700.0);
    let at_rest = round_off_run(|_, rng| {
        let phi = [-y1, -y2, u1];
        let y = 0.25 + 1e-6 * rng.uniform();
        (y2, y1, u1) = (y1, y, 700.0 + 1e-3 * rng.uniform());
        (phi, y)
    });
    eprintln!("(a) at rest: {at_rest:?}");
    assert_eq!(
        at_rest.standard_rejected, 0,
        "(a) the standard form now loses definiteness: update the docs"
    );
    assert!(at_rest.standard_asymmetry > 0.0 && at_rest.standard_asymmetry < 1e-15);
    // The experiment is ill-conditioned: the margin was 4.0e-16 of max |P|.
    assert!(at_rest.standard_min_pivot < 1e-14);
    assert_eq!(at_rest.square_root_bad_diagonal, 0);
    assert_eq!(at_rest.square_root_cholesky_failures, 0);
    assert_eq!(at_rest.square_root_asymmetry, 0.0);
    assert!(at_rest.square_root_max_trace <= 1e4 * (1.0 + 1e-12));

    let bursts = round_off_run(|n, rng| {
        let a = if n % 1000 == 999 { 1e4 } else { 1e-3 };
        let phi = [a, a * (1.0 + 1e-6 * rng.uniform()), a * (1.0 + 1e-6 * rng.uniform())];
        (phi, dot(&phi, &THETA_711) + 1e-6 * rng.uniform())
    });
    eprintln!("(b) bursts: {bursts:?}");
    assert!(
        bursts.standard_rejected > 100_000,
        "(b) standard form rejected {} updates",
        bursts.standard_rejected
    );
    assert!(bursts.standard_first_rejection.is_some_and(|(n, _)| n > 1000));
    assert!(bursts.standard_asymmetry > 1e-6, "{}", bursts.standard_asymmetry);
    assert_eq!(bursts.square_root_bad_diagonal, 0);
    assert_eq!(bursts.square_root_cholesky_failures, 0);
    assert_eq!(bursts.square_root_asymmetry, 0.0);
    assert!(bursts.square_root_max_trace <= 1e4 * (1.0 + 1e-12));
}

/// Drift experiment of test 5: N = 2, θ* = [0.5, 2], disturbance |d| ≤ Δ = 0.01, λ = 0.98.
/// For n < 1000 the regressor is rich (φ = [1, r], r uniform in [−1, 1], d uniform in [−Δ, Δ]);
/// then it is poor and the disturbance adversarial: φ = [1, ε(n)·s], d = Δ·s with a random sign s
/// and ε(n) = 0.01/√(1 + (n − 1000)/100) → 0. Least squares then explains d by θ2 = θ2* + Δ/ε(n),
/// which grows without bound (the parameter drift of §6.5). Returns θ at n = 999, 10⁴, 10⁵ and
/// 2·10⁵ − 1, the index of the last update that was not skipped, and the largest
/// |θ(n) − θ(n−1)| over the second half.
fn drift_run(form: RlsForm, dead_zone: DeadZone) -> ([[f64; 2]; 4], usize, f64) {
    const DELTA: f64 = 0.01;
    const TRUTH: [f64; 2] = [0.5, 2.0];
    let cfg = RlsConfig {
        dead_zone,
        ..config(form, 0.98)
    };
    let mut rls = Rls::<2>::from_config(&cfg, [0.0; 2]).unwrap();
    let mut rng = XorShift(11);
    let (mut snapshots, mut snapshot) = ([[0.0; 2]; 4], 0);
    let (mut last_update, mut late_step): (usize, f64) = (0, 0.0);
    for n in 0..200_000usize {
        let (phi, d) = if n < 1000 {
            ([1.0, rng.uniform()], DELTA * rng.uniform())
        } else {
            let s = rng.sign();
            let eps = 0.01 / (1.0 + (n - 1000) as f64 / 100.0).sqrt();
            ([1.0, eps * s], DELTA * s)
        };
        let before = *rls.parameters();
        let update = rls.update(&phi, dot(&phi, &TRUTH) + d).unwrap();
        if !update.skipped {
            last_update = n;
        }
        let theta = rls.parameters();
        if n >= 100_000 {
            late_step = late_step.max((theta[0] - before[0]).abs().max((theta[1] - before[1]).abs()));
        }
        if [999, 10_000, 100_000, 199_999].contains(&n) {
            snapshots[snapshot] = *theta;
            snapshot += 1;
        }
    }
    (snapshots, last_update, late_step)
}

/// Test 5 (Lemmas 6.1 and 6.3). In the experiment of [`drift_run`], measured (both forms alike):
/// - plain RLS drifts: θ2 = 2.00 at n = 999, then 11.5, 33.3 and 46.4 at n = 10⁴, 10⁵, 2·10⁵
///   (the least-squares drift θ2* + √(1 + (n − 1000)/100) predicts 11.0, 33.5, 46.6), and it
///   still moves by 1.7e-4 per update in the second half;
/// - with the dead zone at the disturbance bound (Δ = 0.01) the last update is n = 593, inside
///   the rich phase; θ then stays at [0.501, 1.997] (Lemma 6.1: every later normalized error is
///   ≤ Δ², so nothing updates);
/// - with the relative dead zone (α = 0.5, β = 1, ε = 0 and 0.01, ε0 = Δ, σ0 = 0.9) the last
///   update is n = 755, θ stays at [0.4997, 1.997] (ε = 0) or [0.4993, 1.979] (ε = 0.01), and
///   θ(n) − θ(n−1) = 0 over the second half (Lemma 6.3).
#[test]
fn dead_zones_stop_parameter_drift_under_bounded_disturbance() {
    let relative = |epsilon| DeadZone::Relative {
        alpha: 0.5,
        beta: 1.0,
        epsilon,
        epsilon0: 0.01,
        sigma0: 0.9,
        v: None,
    };
    for form in [RlsForm::SquareRoot, RlsForm::Standard] {
        let (plain, _, plain_step) = drift_run(form, DeadZone::None);
        eprintln!("{form:?} plain: θ at n = 999, 1e4, 1e5, 2e5: {plain:?}; late step {plain_step:.1e}");
        assert!(
            (plain[0][1] - 2.0).abs() < 0.01,
            "{form:?}: converged in the rich phase"
        );
        assert!(
            plain[1][1] > 10.0 && plain[2][1] > 30.0 && plain[3][1] > 45.0,
            "{form:?}: {plain:?}"
        );
        assert!(plain_step > 1e-4);

        for (label, dead_zone) in [
            ("dead zone", DeadZone::Absolute { delta: 0.01 }),
            ("relative, ε = 0", relative(0.0)),
            ("relative, ε = 0.01", relative(0.01)),
        ] {
            let (theta, last, step) = drift_run(form, dead_zone);
            eprintln!(
                "{form:?} {label}: θ {:?}, last update at n = {last}, late step {step:e}",
                theta[3]
            );
            assert!(last < 1000, "{form:?} {label}: still updating at n = {last}");
            assert_eq!(step, 0.0, "{form:?} {label}");
            assert!(
                (theta[3][0] - 0.5).abs() < 0.01 && (theta[3][1] - 2.0).abs() < 0.05,
                "{form:?} {label}"
            );
        }
    }
}

/// Test 6: projection keeps θ in its box under adversarial data. Box for model 7.11:
/// a1 ∈ [−2, 0], a2 ∈ [0, 1], b ∈ [0.001, 1]. The data come from θ_bad = [1, −3, −0.5], outside
/// every interval, with regressor bursts ×10³ and measurement spikes of ±10⁴ every 97th sample;
/// every one of 10⁴ updates must leave θ in the box, and the projection must have acted
/// (measured: on 4698 updates). The anti-test: with clean data from θ* inside the box, the
/// projected estimator still reaches θ* within 1e-6 (measured: 5.6e-14).
#[test]
fn projection_keeps_parameters_in_their_box() {
    let (lower, upper) = (vec![-2.0, 0.0, 0.001], vec![0.0, 1.0, 1.0]);
    let projection = Some(Projection {
        lower: lower.clone(),
        upper: upper.clone(),
    });
    let theta0 = [-1.0, 0.5, 0.1];
    for form in [RlsForm::SquareRoot, RlsForm::Standard] {
        let cfg = RlsConfig {
            projection: projection.clone(),
            ..config(form, 0.98)
        };
        let mut rls = Rls::<3>::from_config(&cfg, theta0).unwrap();
        let mut rng = XorShift(13);
        let mut projected = 0;
        for n in 0..10_000 {
            let scale = if n % 50 == 0 { 1e3 } else { 1.0 };
            let phi = [scale * rng.uniform(), scale * rng.uniform(), scale * rng.uniform()];
            let spike = if n % 97 == 0 { 1e4 * rng.sign() } else { 0.0 };
            let update = rls.update(&phi, dot(&phi, &[1.0, -3.0, -0.5]) + spike).unwrap();
            projected += usize::from(update.projected);
            assert!(
                in_box(rls.parameters(), &lower, &upper),
                "{form:?} n = {n}: {:?}",
                rls.parameters()
            );
        }
        eprintln!("{form:?}: projection acted on {projected} of 10⁴ updates");
        assert!(projected > 1000);

        let mut clean = Rls::<3>::from_config(&cfg, theta0).unwrap();
        for _ in 0..1000 {
            let phi = [rng.uniform(), rng.uniform(), rng.uniform()];
            clean.update(&phi, dot(&phi, &THETA_711)).unwrap();
        }
        let error = (0..3)
            .map(|i| (clean.parameters()[i] - THETA_711[i]).abs())
            .fold(0.0, f64::max);
        eprintln!("{form:?}: clean data inside the box, |θ − θ*| = {error:.1e}");
        assert!(error < 1e-6);
    }
}

/// Everything an update may change, bit for bit.
fn state_bits<E: Estimator<3>>(e: &E) -> (Vec<u64>, Update) {
    let bits = e
        .parameters()
        .iter()
        .chain(e.covariance().iter().flatten())
        .map(|x| x.to_bits())
        .collect();
    (bits, *e.last_update())
}

/// Test 7: a non-finite φ or y is an error naming the input, and the estimator is bit for bit as
/// before; so is an update that overflows (φ = 10²⁰⁰·[1, 1, 1] makes φᵀPφ ≈ 10⁴⁰⁰ = ∞). Afterwards
/// the estimator carries on exactly like a twin that never saw the bad samples.
#[test]
fn non_finite_input_is_an_error_and_changes_nothing() {
    for form in [RlsForm::SquareRoot, RlsForm::Standard] {
        let mut rls = Rls::<3>::from_config(&config(form, 0.98), [0.0; 3]).unwrap();
        let mut twin = rls.clone();
        let mut rng = XorShift(17);
        for _ in 0..10 {
            let phi = [rng.uniform(), rng.uniform(), rng.uniform()];
            rls.update(&phi, 1.0).unwrap();
            twin.update(&phi, 1.0).unwrap();
        }
        let before = state_bits(&rls);
        let error = rls.update(&[1.0, f64::NAN, 0.0], 1.0).unwrap_err();
        assert!(
            matches!(error, RlsError::NonFinite { name: "regressor φ", index: 1, value } if value.is_nan()),
            "{error}"
        );
        assert_eq!(
            error.to_string(),
            "regressor φ[1] = NaN is not finite; the RLS estimator was left unchanged"
        );
        let error = rls.update(&[1.0, 0.0, 0.0], f64::INFINITY).unwrap_err();
        assert_eq!(
            error,
            RlsError::NonFinite {
                name: "measurement y",
                index: 0,
                value: f64::INFINITY
            }
        );
        assert_eq!(state_bits(&rls), before, "{form:?}");

        let huge = rls.update(&[1e200, 1e200, 1e200], 1.0).unwrap_err();
        assert!(matches!(huge, RlsError::NonFinite { name: "φᵀPφ", .. }), "{huge}");
        assert_eq!(state_bits(&rls), before, "{form:?}");
        let phi = [0.3, -0.2, 0.9];
        rls.update(&phi, 0.5).unwrap();
        twin.update(&phi, 0.5).unwrap();
        assert_eq!(state_bits(&rls), state_bits(&twin));
    }
}

/// The JSON form of the configuration, with its documented defaults.
#[test]
fn config_parses_with_defaults_and_rejects_unknown_fields() {
    let default: RlsConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(default, RlsConfig::default());
    assert_eq!(default.form, RlsForm::SquareRoot);
    assert_eq!(default.forgetting, 0.98);
    assert_eq!(default.covariance_bound, CovarianceBound::TraceLimit { max_trace: 1e4 });
    let round_trip: RlsConfig = serde_json::from_value(serde_json::to_value(&default).unwrap()).unwrap();
    assert_eq!(round_trip, default);

    let cfg: RlsConfig = serde_json::from_str(
        r#"{"form": "standard", "rotation": "householder",
            "covariance_bound": {"kind": "reset", "max_trace": 5000},
            "dead_zone": {"kind": "relative", "epsilon": 0.01, "epsilon0": 0.001},
            "projection": {"lower": [-2, 0, 0], "upper": [0, 1, 1]}}"#,
    )
    .unwrap();
    assert_eq!(cfg.form, RlsForm::Standard);
    assert_eq!(cfg.rotation, Rotation::Householder);
    assert_eq!(cfg.covariance_bound, CovarianceBound::Reset { max_trace: 5000.0 });
    assert_eq!(
        cfg.dead_zone,
        DeadZone::Relative {
            alpha: 0.5,
            beta: 1.0,
            epsilon: 0.01,
            epsilon0: 0.001,
            sigma0: 0.9,
            v: None
        }
    );
    assert!(matches!(
        Rls::<3>::from_config(&cfg, [-1.0, 0.5, 0.1]),
        Ok(Rls::Standard(_))
    ));
    let absolute: DeadZone = serde_json::from_str(r#"{"kind": "absolute", "delta": 0.002}"#).unwrap();
    assert_eq!(absolute, DeadZone::Absolute { delta: 0.002 });

    for bad in [
        r#"{"forgeting": 0.9}"#,
        r#"{"dead_zone": {"kind": "absolute"}}"#,
        r#"{"form": "qr"}"#,
    ] {
        assert!(serde_json::from_str::<RlsConfig>(bad).is_err(), "{bad}");
    }
}

/// Values outside their domain are errors that name the field and the value.
#[test]
fn invalid_configuration_names_the_field() {
    let field_of = |cfg: RlsConfig, theta0: [f64; 3]| match SquareRootRls::<3>::from_config(&cfg, theta0) {
        Err(RlsError::InvalidConfig { field, .. }) => field,
        other => panic!("{other:?}"),
    };
    let base = RlsConfig::default();
    let zero = [0.0; 3];
    assert_eq!(
        field_of(
            RlsConfig {
                forgetting: 1.02,
                ..base.clone()
            },
            zero
        ),
        "forgetting"
    );
    assert_eq!(
        field_of(
            RlsConfig {
                forgetting: 0.0,
                ..base.clone()
            },
            zero
        ),
        "forgetting"
    );
    assert_eq!(
        field_of(
            RlsConfig {
                initial_covariance: -1.0,
                ..base.clone()
            },
            zero
        ),
        "initial_covariance"
    );
    // tr P(0) = 3·10⁴ above the default limit 10⁴.
    let too_big = RlsConfig {
        initial_covariance: 1e4,
        ..base.clone()
    };
    assert_eq!(field_of(too_big, zero), "covariance_bound.max_trace");
    let relative = |alpha| RlsConfig {
        dead_zone: DeadZone::Relative {
            alpha,
            beta: 1.0,
            epsilon: 0.0,
            epsilon0: 0.1,
            sigma0: 0.9,
            v: Some(vec![1.0, 0.0]),
        },
        ..base.clone()
    };
    assert_eq!(field_of(relative(1.0), zero), "dead_zone.alpha");
    assert_eq!(field_of(relative(0.5), zero), "dead_zone.v");
    let boxed = RlsConfig {
        projection: Some(Projection {
            lower: vec![0.0; 3],
            upper: vec![1.0; 3],
        }),
        ..base.clone()
    };
    assert_eq!(field_of(boxed.clone(), [0.5, 2.0, 0.5]), "initial parameter θ(0)[1]");
    let error = SquareRootRls::<3>::from_config(&boxed, [0.5, 2.0, 0.5]).unwrap_err();
    assert_eq!(
        error.to_string(),
        "invalid RLS configuration: initial parameter θ(0)[1] = 2: must lie inside the projection box"
    );
}

/// `reset` accepts a symmetric positive definite P(0) and rejects others without changing state.
#[test]
fn reset_checks_the_initial_covariance() {
    for form in [RlsForm::SquareRoot, RlsForm::Standard] {
        let mut rls = Rls::<3>::from_config(&config(form, 0.98), [0.0; 3]).unwrap();
        rls.update(&[1.0, 2.0, 3.0], 1.0).unwrap();
        let before = state_bits(&rls);
        let asymmetric = [[2.0, 1.0, 0.0], [0.5, 2.0, 0.0], [0.0, 0.0, 2.0]];
        assert!(matches!(
            rls.reset(&[0.0; 3], &asymmetric),
            Err(RlsError::CovarianceNotSymmetric { row: 0, column: 1, .. })
        ));
        // Eigenvalues 3, −1 and 1.
        let indefinite = [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(matches!(
            rls.reset(&[0.0; 3], &indefinite),
            Err(RlsError::CovarianceNotPositiveDefinite {
                context: "initial covariance",
                pivot: 1,
                ..
            })
        ));
        assert_eq!(state_bits(&rls), before);

        let p0 = [[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 2.0]];
        rls.reset(&[1.0, 2.0, 3.0], &p0).unwrap();
        assert_eq!(rls.parameters(), &[1.0, 2.0, 3.0]);
        assert!(max_abs_diff(&rls.covariance(), &p0) < 1e-15);
        assert_eq!(rls.covariance_trace(), 9.0);
        assert_eq!(rls.last_update(), &Update::default());
        assert_eq!(rls.predict(&[1.0, 1.0, 1.0]), 6.0);
    }
}

/// (θ − θ*)ᵀP⁻¹(θ − θ*) through the Cholesky factor of P.
fn weighted_distance_sq<const N: usize>(p: &[[f64; N]; N], theta: &[f64; N], target: &[f64; N]) -> f64 {
    let l = cholesky(p, "test").unwrap();
    let mut w = [0.0; N];
    for i in 0..N {
        let mut s = theta[i] - target[i];
        for k in 0..i {
            s -= l[i][k] * w[k];
        }
        w[i] = s / l[i][i];
    }
    dot(&w, &w)
}

/// A random symmetric positive definite P = L·Lᵀ with correlations up to ±1 and a condition
/// number up to about 10⁴.
fn random_covariance(rng: &mut XorShift) -> [[f64; 3]; 3] {
    let mut l = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..i {
            l[i][j] = rng.uniform();
        }
        l[i][i] = 0.01 + rng.uniform().abs();
    }
    let mut p = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            for k in 0..3 {
                p[i][j] += l[i][k] * l[j][k];
            }
        }
    }
    p
}

/// The minimizer of the P⁻¹-weighted distance over the box by enumeration: every assignment of
/// each component to free, lower or upper whose minimizer lies in the box, the least of them.
fn projection_by_enumeration(estimate: &[f64; 3], p: &[[f64; 3]; 3], lower: &[f64; 3], upper: &[f64; 3]) -> [f64; 3] {
    let mut best = (f64::INFINITY, *estimate);
    for code in 0..27 {
        let mut fixed = [None; 3];
        let mut digits = code;
        for i in 0..3 {
            fixed[i] = [None, Some(lower[i]), Some(upper[i])][digits % 3];
            digits /= 3;
        }
        let Some((theta, _)) = fixed_minimizer(estimate, p, &fixed) else {
            continue;
        };
        let inside = (0..3).all(|i| lower[i] - 1e-12 <= theta[i] && theta[i] <= upper[i] + 1e-12);
        let distance = weighted_distance_sq(p, &theta, estimate);
        if inside && distance < best.0 {
            best = (distance, theta);
        }
    }
    best.1
}

/// The module doc, "Parameter projection": the P⁻¹-weighted projection never increases the
/// P⁻¹-weighted distance to a θ* inside the box, and it is the minimizer over the box (checked
/// against an enumeration of all 27 active sets). 10⁴ random P, θ̂ (each component outside its
/// interval [−1, 1] with probability ~1/2) and θ*. The anti-test: the clamp increases that
/// distance in some cases (measured: 1165 of 10⁴), by up to a factor 2164.
#[test]
fn weighted_projection_never_increases_the_weighted_distance_to_a_point_in_the_box() {
    let (lower, upper) = ([-1.0; 3], [1.0; 3]);
    let mut rng = XorShift(29);
    let (mut clamp_worse, mut clamp_ratio) = (0, 1.0f64);
    for case in 0..10_000 {
        let p = random_covariance(&mut rng);
        let estimate = [0.0; 3].map(|_: f64| 2.0 * rng.uniform());
        let target = [0.0; 3].map(|_: f64| rng.uniform());
        let projected = weighted_projection(&estimate, &p, &lower, &upper).unwrap();
        assert!(in_box(&projected, &lower, &upper), "case {case}: {projected:?}");
        let before = weighted_distance_sq(&p, &estimate, &target);
        let after = weighted_distance_sq(&p, &projected, &target);
        assert!(after <= before * (1.0 + 1e-9), "case {case}: {after} > {before}");
        let exact = projection_by_enumeration(&estimate, &p, &lower, &upper);
        let (found, least) = (
            weighted_distance_sq(&p, &projected, &estimate),
            weighted_distance_sq(&p, &exact, &estimate),
        );
        assert!(found <= least * (1.0 + 1e-9) + 1e-15, "case {case}: {found} > {least}");

        let clamped = clamp(&estimate, &lower, &upper);
        let by_clamp = weighted_distance_sq(&p, &clamped, &target);
        if by_clamp > before * (1.0 + 1e-9) {
            clamp_worse += 1;
            clamp_ratio = clamp_ratio.max(by_clamp / before);
        }
    }
    eprintln!("the clamp increased the weighted distance in {clamp_worse} of 10⁴ cases, by up to ×{clamp_ratio:.1}");
    assert!(clamp_worse > 100);
}

/// With P diagonal the weighted norm weighs each component alone, so the weighted projection is
/// the clamp, bit for bit; so it is for a parameter uncorrelated with the clamped ones.
#[test]
fn weighted_projection_equals_the_clamp_for_diagonal_covariance() {
    let (lower, upper) = ([-2.0, 0.0, 0.001], [0.0, 1.0, 1.0]);
    let mut rng = XorShift(31);
    for _ in 0..1000 {
        let p = [
            [0.1 + rng.uniform().abs(), 0.0, 0.0],
            [0.0, 1e-3 + rng.uniform().abs(), 0.0],
            [0.0, 0.0, 1e3 * (0.1 + rng.uniform().abs())],
        ];
        let estimate = [3.0 * rng.uniform() - 1.0, 2.0 * rng.uniform(), rng.uniform()];
        let projected = weighted_projection(&estimate, &p, &lower, &upper).unwrap();
        assert_eq!(projected, clamp(&estimate, &lower, &upper), "{estimate:?}");
    }
    // Only the third parameter is correlated with the first: the second stays where it is.
    let p = [[1.0, 0.0, 0.5], [0.0, 1.0, 0.0], [0.5, 0.0, 1.0]];
    let projected = weighted_projection(&[0.5, 0.3, 0.6], &p, &lower, &upper).unwrap();
    assert_eq!(projected[..2], [0.0, 0.3]);
    assert!((projected[2] - (0.6 - 0.5 * 0.5)).abs() < 1e-15, "{projected:?}");
}

/// A parameter inside its interval but correlated in P with one that left the box moves with
/// it by P_FC·P_CC⁻¹·(θ_C − θ̂_C), the constrained least-squares correction: with correlation
/// 0.9, θ̂ = [1.5, 0.2] on the box [−1, 1]² becomes [1, 0.2 − 0.9·0.5·(2/1)] = [1, −0.7]. The
/// clamp leaves 0.2, and its P⁻¹-weighted distance to θ* = [1, −0.7] in the box is
/// 0.9²/(2²·(1 − 0.9²)) = 1.07 (the conditional variance of θ1 given θ0 is 2²·(1 − 0.9²)),
/// where the weighted projection's is 0. If moving the correlated parameter would take it out
/// of its own interval, it is held at that bound as well.
#[test]
fn weighted_projection_moves_a_correlated_parameter() {
    let p = [[1.0, 0.9 * 2.0], [0.9 * 2.0, 4.0]];
    let (lower, upper) = ([-1.0; 2], [1.0; 2]);
    let estimate = [1.5, 0.2];
    let projected = weighted_projection(&estimate, &p, &lower, &upper).unwrap();
    assert!(
        (projected[0] - 1.0).abs() < 1e-15 && (projected[1] + 0.7).abs() < 1e-12,
        "{projected:?}"
    );
    let clamped = clamp(&estimate, &lower, &upper);
    assert_eq!(clamped, [1.0, 0.2]);
    assert!((weighted_distance_sq(&p, &clamped, &projected) - 0.81 / (4.0 * (1.0 - 0.81))).abs() < 1e-9);

    // θ̂1 = −0.5 would move to −1.4: held at −1 instead, and θ0 then stays at its bound 1.
    let projected = weighted_projection(&[1.5, -0.5], &p, &lower, &upper).unwrap();
    assert_eq!(projected, [1.0, -1.0]);
    // A numerically singular P_CC falls back to the clamp.
    assert_eq!(
        weighted_projection(&[1.5, 0.2], &[[0.0, 0.0], [0.0, 1.0]], &lower, &upper),
        None
    );
}

/// Both forms project with the same P (S·Sᵀ in the square-root form) and stay together while
/// the projection acts on nearly every update: data from θ = [−1.6, 0.62, 0.08] with b's interval
/// [0.001, 0.06], from φ whose first two components are correlated. They agree to 1e-9
/// (measured: 7e-15). The clamp of the default norm, run beside them, ends elsewhere (measured:
/// a1 by 1.4e-3).
#[test]
fn both_forms_agree_with_the_weighted_projection() {
    let projection = Some(Projection {
        lower: vec![-2.0, 0.0, 0.001],
        upper: vec![0.0, 1.0, 0.06],
    });
    let theta_bad = [-1.6, 0.62, 0.08];
    let theta0 = [-1.0, 0.5, 0.05];
    let weighted: RlsConfig = serde_json::from_str(r#"{"projection_norm": "inverse-covariance"}"#).unwrap();
    assert_eq!(weighted.projection_norm, ProjectionNorm::InverseCovariance);
    let make = |form, norm| {
        let cfg = RlsConfig {
            projection: projection.clone(),
            projection_norm: norm,
            ..config(form, 0.98)
        };
        Rls::<3>::from_config(&cfg, theta0).unwrap()
    };
    let mut standard = make(RlsForm::Standard, ProjectionNorm::InverseCovariance);
    let mut square_root = make(RlsForm::SquareRoot, ProjectionNorm::InverseCovariance);
    let mut clamp = make(RlsForm::SquareRoot, ProjectionNorm::Euclidean);
    let mut rng = XorShift(37);
    let (mut worst, mut projected) = (0.0f64, 0);
    for _ in 0..2000 {
        let common = rng.uniform();
        let phi = [
            common + 0.3 * rng.uniform(),
            common + 0.3 * rng.uniform(),
            rng.uniform(),
        ];
        let y = dot(&phi, &theta_bad);
        let a = standard.update(&phi, y).unwrap();
        let b = square_root.update(&phi, y).unwrap();
        clamp.update(&phi, y).unwrap();
        assert_eq!(a.projected, b.projected);
        projected += usize::from(a.projected);
        for i in 0..3 {
            let (x, z) = (standard.parameters()[i], square_root.parameters()[i]);
            worst = worst.max((x - z).abs() / x.abs().max(1e-3));
        }
    }
    let (theta, clamped) = (*square_root.parameters(), *clamp.parameters());
    eprintln!(
        "forms differ by {worst:.1e} relative; projected on {projected} of 2000; θ̂ = {theta:?}, \
         with the clamp {clamped:?}"
    );
    assert!(worst < 1e-9, "{worst}");
    assert!(projected > 1000);
    assert_eq!((theta[2], clamped[2]), (0.06, 0.06));
    assert!((theta[0] - clamped[0]).abs() > 1e-4, "{theta:?} vs {clamped:?}");
}
