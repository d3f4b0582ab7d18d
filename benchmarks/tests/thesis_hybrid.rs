//! The hybrid adaptive control of thesis §7.4 on the testbed: tracking of
//! Fig. 7.19, the converging second-order identification of Figs. 7.22–7.23 and the
//! non-converging third-order identification of Figs. 7.25–7.26, with its reason (friction on
//! direction reversal; the plant's Stribeck friction plays the tilting cart of Fig. 7.24).
//!
//! Every test runs the suite scenario `thesis-v1/two-sine-143kg` (testbed preset, 142.8 kg
//! added, 50 Hz, sensor noise on, two-sine reference 0.5/(2π) Hz then 1.5/(2π) Hz with the
//! discontinuous switch at 30 s: Fig. 7.19's frequencies are the 1/(4π) and 3/(4π) Hz of
//! Fig. 7.9) and prints the numbers it asserts on. "Spread" is the standard deviation of an
//! estimate over the last 20 s divided by the magnitude of its mean there.
//!
//! Measured with seed 1 (the scenario randomizes only the sensor noise), with hybrid's default
//! P⁻¹-weighted parameter projection (with the clamp the third-order spreads were 0.35–0.51
//! and its own loop's RMS error 15.9 mm):
//!
//! | quantity | `hybrid` (n = 2) | third order (n = 3) |
//! |---|---|---|
//! | RMS tracking error, whole episode | 3.0 mm (`p`: 41.6 mm) | 7.1 mm (its own loop) |
//! | spread over 40–60 s | â 0.007, b̂ 0.009, f̂ 0.049 | 0.12–0.13 (beside the n = 2 loop), 0.17–0.18 (its own) |
//! | mean \|prediction error\| within ±0.3 s of a reversal / elsewhere (40–60 s) | 7.6 | 8.0 |
//! | the same with static and Coulomb friction removed from the plant | 1.1 | |
//! | spread with static and Coulomb friction removed | < 0.001 | < 0.001 |

use valveless_bench::runner::run_episode;
use valveless_bench::suite::Suite;
use valveless_controllers::hybrid::{FilteredRegressorIdentifier, HybridConfig, ModelEstimate, ModelOrder};
use valveless_controllers::{Diagnostic, make};
use valveless_env::env::Env;
use valveless_env::scenario::Episode;

/// The Fig. 7.19 episode: suite thesis-v1, scenario `two-sine-143kg`.
fn episode(seed: u64) -> Episode {
    let suite = Suite::load("thesis-v1").unwrap();
    let scenario = &suite.scenario("two-sine-143kg").unwrap().scenario;
    let episode = scenario.sample(seed).unwrap();
    assert_eq!(episode.params.load.added_mass_kg, 142.8);
    assert_eq!(episode.control_rate_hz, 50.0);
    assert!(episode.params.sensors.position_noise_m > 0.0, "sensor noise on");
    episode
}

/// RMS of (true position − reference) over every period of `spec` on `episode` [m], through the
/// benchmark's runner.
fn rms_tracking_error_m(episode: Episode, spec: &str) -> f64 {
    let mut controller = make(spec, &episode.nominal, &serde_json::json!({})).unwrap();
    let run = run_episode(episode, controller.as_mut());
    assert!(run.failure.is_none(), "{spec}: {:?}", run.failure);
    let rows = &run.trace.rows;
    (rows
        .iter()
        .map(|r| (r.position_m - r.reference_end_m).powi(2))
        .sum::<f64>()
        / rows.len() as f64)
        .sqrt()
}

/// One control period of [`run`].
struct Period {
    /// Time at the end of the period [s].
    time_s: f64,
    /// True rod velocity at the end of the period [m/s].
    velocity_m_per_s: f64,
    /// Tracking error at the end of the period [m].
    error_m: f64,
    /// The controller's diagnostics for this period.
    diagnostics: Vec<Diagnostic>,
    /// The side identifier's estimate and its a-priori prediction error after this period's
    /// sample (if one runs).
    side: Option<(ModelEstimate, f64)>,
}

impl Period {
    fn get(&self, name: &str) -> f64 {
        self.diagnostics
            .iter()
            .find(|(n, _)| *n == name)
            .unwrap_or_else(|| panic!("no diagnostic `{name}`"))
            .1
    }
}

/// Runs `spec` with `config` on `episode`, recording its diagnostics every period, with an
/// optional `side` identifier fed the same samples and the same applied displacement.
fn run(
    episode: Episode,
    spec: &str,
    config: serde_json::Value,
    mut side: Option<FilteredRegressorIdentifier>,
) -> Vec<Period> {
    let prior = episode.nominal;
    let mut controller = make(spec, &prior, &config).unwrap();
    let mut env = Env::new(episode);
    let mut observation = env.reset();
    controller.reset();
    let dt = env.period_s();
    let mut applied = 0.0;
    let mut periods = Vec::with_capacity(env.periods());
    loop {
        let side_state = side.as_mut().map(|id| {
            let active = id.update(observation.measurement.position_m, applied, dt).is_some();
            let error = if active { id.last_update().prediction_error } else { 0.0 };
            (id.estimate(), error)
        });
        let command = controller.update(&observation.measurement, &observation.reference, dt);
        // What the pump is asked for: the demand through the prior's dead zone.
        applied = prior.pump_dead_zone(command.pump_current_ma);
        let mut diagnostics = Vec::new();
        controller.diagnostics(&mut diagnostics);
        let step = env.step(&command).unwrap();
        periods.push(Period {
            time_s: step.observation.period as f64 * dt,
            velocity_m_per_s: step.state.velocity_m_per_s,
            error_m: step.observation.reference.position_m - step.state.position_m,
            diagnostics,
            side: side_state,
        });
        observation = step.observation;
        if step.finished {
            return periods;
        }
    }
}

/// The periods of the last 20 s (40–60 s, the second frequency, settled after the switch).
fn last_20_s(periods: &[Period]) -> Vec<&Period> {
    periods.iter().filter(|p| p.time_s > 40.0).collect()
}

/// (mean, spread = standard deviation / |mean|).
fn mean_and_spread(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let values: Vec<f64> = values.collect();
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64).sqrt();
    (mean, sd / mean.abs())
}

/// Times at which the true rod velocity changes sign, with a hysteresis of ±2 mm/s so that the
/// stick phase at a reversal counts once.
fn reversals(periods: &[&Period]) -> Vec<f64> {
    let mut sign = 0.0;
    let mut times = Vec::new();
    for p in periods {
        let v = p.velocity_m_per_s;
        let new = if v > 2e-3 {
            1.0
        } else if v < -2e-3 {
            -1.0
        } else {
            continue;
        };
        if sign != 0.0 && new != sign {
            times.push(p.time_s);
        }
        sign = new;
    }
    times
}

/// Mean |error| within ±0.3 s of a reversal divided by the mean |error| elsewhere, and the
/// number of reversals.
fn reversal_error_ratio(periods: &[&Period], error: impl Fn(&Period) -> f64) -> (f64, usize) {
    let times = reversals(periods);
    let (mut near, mut n_near, mut away, mut n_away) = (0.0, 0usize, 0.0, 0usize);
    for p in periods {
        if times.iter().any(|t| (p.time_s - t).abs() <= 0.3) {
            near += error(p).abs();
            n_near += 1;
        } else {
            away += error(p).abs();
            n_away += 1;
        }
    }
    ((near / n_near as f64) / (away / n_away as f64), times.len())
}

/// A third-order identifier configured as `hybrid` with `model_order = 3` would run it.
fn third_order_identifier(episode: &Episode) -> FilteredRegressorIdentifier {
    HybridConfig {
        model_order: ModelOrder::Third,
        ..HybridConfig::default()
    }
    .identifier(&episode.nominal)
    .unwrap()
}

/// Spreads of the side identifier's a1, a0, b, f over the last 20 s.
fn side_spreads(periods: &[Period]) -> [(f64, f64); 4] {
    let last = last_20_s(periods);
    let estimate = |p: &&Period| p.side.unwrap().0;
    [
        mean_and_spread(last.iter().map(|p| estimate(p).a[1])),
        mean_and_spread(last.iter().map(|p| estimate(p).a[0])),
        mean_and_spread(last.iter().map(|p| estimate(p).b)),
        mean_and_spread(last.iter().map(|p| estimate(p).f)),
    ]
}

#[test]
fn fig_7_19_hybrid_tracks_the_two_sine_reference_far_better_than_p() {
    // Fig. 7.19: "the system achieved essentially trajectory tracking" (no number is given).
    // Our bound: RMS error over the whole episode, including the start and the discontinuous
    // frequency switch at 30 s, below 5 mm (5% of the 0.1 m amplitude), at most a fifth of the
    // `p` loop's on the same episode, and below 2 mm on each half once settled.
    let hybrid = rms_tracking_error_m(episode(1), "hybrid");
    let p = rms_tracking_error_m(episode(1), "p");
    let composed = rms_tracking_error_m(episode(1), "hybrid+vl");
    println!(
        "RMS tracking error: hybrid {:.2} mm (bound 5 mm), p {:.2} mm (ratio {:.1}, bound ≥ 5), hybrid+vl {:.2} mm",
        hybrid * 1e3,
        p * 1e3,
        p / hybrid,
        composed * 1e3
    );
    assert!(hybrid < 5e-3, "hybrid RMS {hybrid}");
    assert!(p > 5.0 * hybrid, "p {p} vs hybrid {hybrid}");
    assert!(composed < 5e-3, "hybrid+vl RMS {composed}");

    let periods = run(episode(1), "hybrid", serde_json::json!({}), None);
    for (from, to) in [(5.0, 30.0), (35.0, 60.0)] {
        let window: Vec<&Period> = periods.iter().filter(|p| p.time_s > from && p.time_s <= to).collect();
        let rms = (window.iter().map(|p| p.error_m.powi(2)).sum::<f64>() / window.len() as f64).sqrt();
        println!("RMS tracking error {from}–{to} s: {:.2} mm (bound 2 mm)", rms * 1e3);
        assert!(rms < 2e-3, "{from}–{to} s: {rms}");
    }
    // Thm 7.2: f_s > 4·f_0 in every period (f_0 = max(reference, p, λ_f) bandwidth).
    let ratio = periods
        .iter()
        .map(|p| p.get("sampling_ratio"))
        .fold(f64::INFINITY, f64::min);
    let reference_hz = periods
        .iter()
        .map(|p| p.get("reference_bandwidth_hz"))
        .fold(0.0, f64::max);
    println!(
        "Thm 7.2: smallest f_s/f_0 = {ratio:.1} (must exceed 4); largest reference bandwidth {reference_hz:.3} Hz"
    );
    assert!(periods.iter().all(|p| p.get("sampling_ok") == 1.0));
    assert!(ratio > 4.0);
}

#[test]
fn figs_7_22_7_23_second_order_identification_converges() {
    // Figs. 7.22–7.23: with model 7.30 "the identified parameters still converge", despite the
    // spikes at reversals. Over the last 20 s each estimate's spread is below 0.1, b̂ > 0
    // throughout, the identification error is small against the regression target, and the
    // estimates are the plant's physical ones, whatever the prior.
    let periods = run(episode(1), "hybrid", serde_json::json!({}), None);
    assert!(periods.iter().all(|p| p.get("b_hat") > 0.0), "b̂ > 0 throughout");
    assert!(periods.iter().all(|p| p.get("rls_failures") == 0.0));
    let last = last_20_s(&periods);
    let mut means = Vec::new();
    for name in ["a_hat", "b_hat", "f_hat"] {
        let (mean, spread) = mean_and_spread(last.iter().map(|p| p.get(name)));
        println!("{name}: mean {mean:.4} over 40–60 s, spread {spread:.4} (bound 0.1)");
        assert!(spread < 0.1, "{name}: spread {spread}");
        means.push(mean);
    }
    let rms = |name: &str| (last.iter().map(|p| p.get(name).powi(2)).sum::<f64>() / last.len() as f64).sqrt();
    let (error, target) = (rms("prediction_error"), rms("regression_target"));
    println!(
        "Fig. 7.23: RMS prediction error {error:.4} m/s² against RMS target {target:.4} m/s² ({:.1}%)",
        100.0 * error / target
    );
    assert!(error < 0.1 * target);

    // The physical values of the true plant (module docs of `hybrid`): a = 1/τ_p, b = K/τ_p,
    // f = −a·C_ip·Δp/A1; the second-order fit absorbs compressibility and friction, so within 10%.
    let truth = ModelEstimate::nominal(&episode(1).params, ModelOrder::Second).unwrap();
    for (name, mean, physical) in [
        ("a", means[0], truth.a[0]),
        ("b", means[1], truth.b),
        ("f", means[2], truth.f),
    ] {
        println!(
            "{name}: estimate {mean:.4}, physical {physical:.4} ({:+.1}%)",
            100.0 * (mean / physical - 1.0)
        );
        assert!((mean / physical - 1.0).abs() < 0.1, "{name}: {mean} vs {physical}");
    }

    // A prior that is wrong by a factor 2.5 in b and 2 in a (τ_p = 0.5 s, 800 rpm): the same
    // estimates over the last 20 s.
    let mut wrong = episode(1);
    wrong.nominal.pump.time_constant_s = 0.5;
    wrong.nominal.pump.shaft_speed_rpm = 800.0;
    let start = ModelEstimate::nominal(&wrong.nominal, ModelOrder::Second).unwrap();
    let periods = run(wrong, "hybrid", serde_json::json!({}), None);
    let last = last_20_s(&periods);
    for (name, default_mean) in ["a_hat", "b_hat", "f_hat"].into_iter().zip(&means) {
        let (mean, _) = mean_and_spread(last.iter().map(|p| p.get(name)));
        println!(
            "wrong prior (a = {:.2}, b = {:.3}): {name} {mean:.4} vs {default_mean:.4}",
            start.a[0], start.b
        );
        assert!(
            (mean / default_mean - 1.0).abs() < 0.02,
            "{name}: {mean} vs {default_mean}"
        );
    }
}

#[test]
fn figs_7_25_7_26_third_order_does_not_converge_because_of_friction_on_reversal() {
    // Figs. 7.25–7.26: with the pump as second order (model 7.31) "the parameters do not
    // converge and the identification error is much larger than the data itself"; the thesis
    // blames the friction that changes on direction reversal (the tilting cart, Fig. 7.24),
    // whose derivative enters the third-order regression (Eq. 7.32).
    //
    // 1. Same data, two models: a third-order identifier (as `hybrid` with model_order = 3
    //    would configure it) runs beside the second-order loop.
    let ep = episode(1);
    let side = third_order_identifier(&ep);
    let periods = run(ep, "hybrid", serde_json::json!({}), Some(side));
    let last = last_20_s(&periods);
    let second = ["a_hat", "b_hat", "f_hat"].map(|name| mean_and_spread(last.iter().map(|p| p.get(name))).1);
    let third = side_spreads(&periods);
    let worst_second = second.iter().cloned().fold(0.0, f64::max);
    let least_third = third.iter().map(|s| s.1).fold(f64::INFINITY, f64::min);
    println!(
        "spread over 40–60 s: second order â, b̂, f̂ {second:.4?}; third order (mean, spread) of a1, a0, b, f {third:.4?}"
    );
    println!(
        "least third-order spread {least_third:.3} (bound 0.08) / largest second-order spread = {:.1} (bound 2)",
        least_third / worst_second
    );
    // Hybrid's default projection is P⁻¹-weighted: when an estimate leaves the prior's box it
    // moves the correlated ones to the constrained fit instead of leaving them to drift, which
    // narrows the third-order wander from 35–51% (the clamp) to about 12%. That is still no
    // convergence: twice the widest second-order spread (f̂'s 5%; â and b̂ stay near 1%), and
    // a hundred times what the same identifier reaches once friction is removed (part 3).
    assert!(least_third > 0.08, "third-order spreads {third:?}");
    assert!(least_third > 2.0 * worst_second);

    // 2. The identification error spikes at velocity reversals (windows of ±0.3 s around a
    //    sign change of the true rod velocity) for both models. Over the first, slow half the
    //    rod stick-slips throughout its motion (its velocity at the samples swings between 0 and
    //    twice the reference's), so there the error is not concentrated at reversals; the fast
    //    half 40–60 s is the one compared.
    let (ratio_second, count) = reversal_error_ratio(&last, |p| p.get("prediction_error"));
    let (ratio_third, _) = reversal_error_ratio(&last, |p| p.side.unwrap().1);
    println!(
        "{count} reversals in 40–60 s; mean |prediction error| near a reversal / elsewhere: second order {ratio_second:.2}, third order {ratio_third:.2} (bound 2)"
    );
    assert!(count >= 8, "{count} reversals");
    assert!(ratio_second > 2.0 && ratio_third > 2.0);

    // 3. The reason: the same episode with the plant's static and Coulomb friction removed (the
    //    prior unchanged). The errors no longer gather at reversals and the third-order
    //    estimates settle (at a1 ≈ 38, a0 ≈ 155, b ≈ 101: poles at −4.6 and −34 rad/s, b/a0 =
    //    0.65 m/s ≈ K, the first-order pump and a fast pole for the rest).
    let mut frictionless = episode(1);
    frictionless.params.friction.static_friction_n = 0.0;
    frictionless.params.friction.coulomb_friction_n = 0.0;
    let side = third_order_identifier(&frictionless);
    let periods = run(frictionless, "hybrid", serde_json::json!({}), Some(side));
    let last = last_20_s(&periods);
    let (ratio_second_smooth, _) = reversal_error_ratio(&last, |p| p.get("prediction_error"));
    let third_smooth = side_spreads(&periods);
    let worst_third_smooth = third_smooth.iter().map(|s| s.1).fold(0.0, f64::max);
    println!(
        "without static/Coulomb friction: second-order reversal ratio {ratio_second_smooth:.2} (bound 1.5); third order (mean, spread) {third_smooth:.4?}, largest spread {worst_third_smooth:.4} (bound 0.02)"
    );
    assert!(ratio_second_smooth < 1.5);
    assert!(worst_third_smooth < 0.02);
    assert!(
        least_third > 4.0 * worst_third_smooth,
        "friction is what keeps it from settling"
    );

    // 4. The third-order model in its own loop: its estimates keep jumping and it tracks far
    //    worse than the second-order `hybrid` (the thesis shows only the identification). The
    //    P⁻¹-weighted projection holds its estimates nearer the constrained fit than the clamp
    //    did (spreads 17–18% against 35–50%, RMS 7.1 mm against 15.9 mm), still well short of
    //    the second-order loop.
    let periods = run(episode(1), "hybrid", serde_json::json!({"model_order": 3}), None);
    let last = last_20_s(&periods);
    let own = ["a1_hat", "a0_hat", "b_hat", "f_hat"].map(|name| mean_and_spread(last.iter().map(|p| p.get(name))).1);
    let rms_third = (periods.iter().map(|p| p.error_m.powi(2)).sum::<f64>() / periods.len() as f64).sqrt();
    let rms_second = rms_tracking_error_m(episode(1), "hybrid");
    println!(
        "hybrid with model_order = 3: spreads a1, a0, b, f {own:.3?} (bound 0.1); RMS error {:.1} mm vs {:.1} mm for model_order = 2 (bound ×2)",
        rms_third * 1e3,
        rms_second * 1e3
    );
    assert!(periods.iter().all(|p| p.get("b_hat") > 0.0));
    assert!(own.iter().all(|&s| s > 0.1), "{own:?}");
    assert!(rms_third > 2.0 * rms_second);
}
