//! The claims of Ch. 7.2–7.3 for the discrete adaptive controller, as closed-loop tests on the
//! testbed preset at 50 Hz with sensor noise. Each test names its figure and
//! prints the margin it measured (`--no-capture`).

use valveless_bench::runner::{Run, run_episode};
use valveless_bench::suite::Suite;
use valveless_controllers::rls::{Estimator, Rls, RlsConfig};
use valveless_env::env::Env;
use valveless_env::reference::ReferenceSpec;
use valveless_env::scenario::Scenario;

fn run(controller: &str, scenario: &str) -> Run {
    run_seed(controller, scenario, 1)
}

fn run_seed(controller: &str, scenario: &str, seed: u64) -> Run {
    let suite = Suite::load("thesis-v1").unwrap();
    let episode = suite.scenario(scenario).unwrap().scenario.sample(seed).unwrap();
    let mut c = valveless_controllers::make(controller, &episode.nominal, &serde_json::Value::Null).unwrap();
    run_episode(episode, c.as_mut())
}

/// RMS of x_d − x over the rows with `from_s ≤ t < to_s`.
fn rms_error(run: &Run, from_s: f64, to_s: f64) -> f64 {
    let e: Vec<f64> = run
        .trace
        .rows
        .iter()
        .filter(|r| r.time_s >= from_s && r.time_s < to_s)
        .map(|r| r.reference_end_m - r.position_m)
        .collect();
    (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt()
}

#[test]
fn adaptive_beats_pd_on_the_two_sine_reference_at_142_8_kg() {
    // Figs. 7.9 vs 7.15: the adaptive controller tracks; PD "can not achieve perfect tracking".
    let (a, p) = (run("adaptive", "two-sine-143kg"), run("pd", "two-sine-143kg"));
    let (ea, ep) = (rms_error(&a, 0.0, 60.0), rms_error(&p, 0.0, 60.0));
    println!("142.8 kg: adaptive {:.1} mm, pd {:.1} mm RMS", ea * 1e3, ep * 1e3);
    assert!(a.failure.is_none() && p.failure.is_none());
    assert!(ea < 0.6 * ep, "adaptive {ea} vs pd {ep}");
}

#[test]
fn adaptive_beats_pd_at_20_4_and_81_6_kg_and_the_mass_matters_little() {
    // Figs. 7.10–7.11 (our extension of the comparison to PD). Near the critical mass the
    // circuit needs its inner loop, as on the test-bed (Fig. 7.1), so both run with `vl`.
    // Over the noise seeds, because the light platform tracks in one of two ways: with about
    // 5 mm or about 8.5 mm RMS, the seed (the noise sequence) deciding which.
    let mut worst = Vec::new();
    for scenario in ["two-sine-20kg", "two-sine-82kg", "two-sine-143kg"] {
        let mut errors = Vec::new();
        for seed in 1..=5 {
            let (a, p) = (
                run_seed("adaptive+vl", scenario, seed),
                run_seed("pd+vl", scenario, seed),
            );
            let (ea, ep) = (rms_error(&a, 0.0, 60.0), rms_error(&p, 0.0, 60.0));
            assert!(ea < 0.6 * ep, "{scenario} seed {seed}: adaptive {ea} vs pd {ep}");
            errors.push((ea, ep));
        }
        let mm = |e: f64| format!("{:.1}", e * 1e3);
        println!(
            "{scenario}, seeds 1–5: adaptive+vl {:?} mm, pd+vl {:?} mm RMS",
            errors.iter().map(|e| mm(e.0)).collect::<Vec<_>>(),
            errors.iter().map(|e| mm(e.1)).collect::<Vec<_>>()
        );
        worst.push(errors.iter().map(|e| e.0).fold(0.0, f64::max));
    }
    // §7.2: "the varying mass has little effect on the system dynamics": the worst tracking over
    // the seeds changes little from 20.4 to 142.8 kg.
    let (lo, hi) = worst
        .iter()
        .fold((f64::MAX, 0.0f64), |(lo, hi), &e| (lo.min(e), hi.max(e)));
    println!("worst adaptive RMS, spread over the masses: {:.2}×", hi / lo);
    assert!(hi < 1.6 * lo, "{worst:?}");
}

#[test]
fn adaptive_reconverges_after_the_motor_speed_step() {
    // Figs. 7.12–7.13: 800 → 1200 rpm at 40 s raises the pump gain 50%; the command amplitude
    // drops and the tracking error returns to its level before the step.
    let a = run("adaptive", "motor-speed-step");
    let current_rms = |from: f64, to: f64| {
        let i: Vec<f64> = a
            .trace
            .rows
            .iter()
            .filter(|r| r.time_s >= from && r.time_s < to)
            .map(|r| r.pump_current_ma)
            .collect();
        (i.iter().map(|v| v * v).sum::<f64>() / i.len() as f64).sqrt()
    };
    let (before, after) = (current_rms(20.0, 40.0), current_rms(50.0, 80.0));
    let (e_before, e_after) = (rms_error(&a, 20.0, 40.0), rms_error(&a, 60.0, 80.0));
    println!(
        "current RMS {before:.0} → {after:.0} mA above the dead zone, error RMS {:.1} → {:.1} mm",
        e_before * 1e3,
        e_after * 1e3
    );
    // The dead zone (630 mA) dominates the current; compare the part above it.
    let above = |i: f64| i - 630.0;
    assert!(above(after) < 0.9 * above(before), "the command amplitude drops");
    assert!(e_after < 1.3 * e_before, "tracking recovers");
}

#[test]
fn model_7_11_identification_converges_on_the_swept_signal() {
    // Fig. 7.5–7.6: forgetting 0.98, a 0.1–2.5 Hz sweep over 250 s. The rod follows the swept
    // reference under the outer loop `p` (the pump alone would integrate away); RLS identifies
    // model 7.11 from the applied displacement demand and the measured position.
    let text = r#"
        name = "identification-sweep"
        description = "Swept reference 0.1 → 2.5 Hz over 250 s around mid-stroke"
        thesis = "Figs. 7.5–7.6"
        preset = "testbed"
        control_rate_hz = 50.0
        duration_s = 250.0
        initial_position_m = 0.25
        [overrides.load]
        added_mass = { value = 142.8, unit = "kg", source = "Fig. 7.5 rig load" }
        [reference]
        kind = "sweep"
        center_m = 0.25
        amplitude_m = 0.03
        start_hz = 0.1
        end_hz = 2.5
        sweep_s = 250.0
    "#;
    let scenario = Scenario::from_toml_str(text, "identification-sweep").unwrap();
    assert!(matches!(scenario.reference, ReferenceSpec::Sweep { .. }));
    let episode = scenario.sample(1).unwrap();
    let prior = episode.nominal;
    let mut outer = valveless_controllers::make("p", &prior, &serde_json::json!({"gain_per_m": 6.0})).unwrap();
    let mut env = Env::new(episode);
    let mut rls = Rls::<3>::from_config(&RlsConfig::default(), [0.0, 0.0, 0.0]).unwrap();
    let mut obs = *env.observation();
    let (mut y1, mut y2) = (obs.measurement.position_m, obs.measurement.position_m);
    let mut history = Vec::new();
    loop {
        let command = outer.update(&obs.measurement, &obs.reference, env.period_s());
        let mut diagnostics = Vec::new();
        outer.diagnostics(&mut diagnostics);
        let u = diagnostics.iter().find(|(n, _)| *n == "displacement_demand").unwrap().1;
        let step = env.step(&command).unwrap();
        let y = step.observation.measurement.position_m;
        // y(k) = −a1·y(k−1) − a2·y(k−2) + b·u(k−1): u(k−1) is the demand held over this period.
        rls.update(&[-y1, -y2, u], y).unwrap();
        history.push((*rls.parameters(), rls.last_update().prediction_error, y - y1));
        (y2, y1) = (y1, y);
        obs = step.observation;
        if step.finished {
            break;
        }
    }
    // Converged: over the last 50 s each parameter stays near its mean, the model has an
    // integrator-like pole pair (a1 ≈ −(1 + q), a2 ≈ q) and a positive gain.
    let tail = &history[history.len() - 2500..];
    for (i, name) in ["a1", "a2", "b"].iter().enumerate() {
        let values: Vec<f64> = tail.iter().map(|(t, _, _)| t[i]).collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let spread = values.iter().map(|v| (v - mean).abs()).fold(0.0, f64::max);
        println!("{name}: mean {mean:.5}, max deviation over the last 50 s {spread:.2e}");
        assert!(spread < 0.2 * mean.abs().max(1e-3), "{name} settles");
    }
    let [a1, a2, b] = tail.last().unwrap().0;
    println!("1 + a1 + a2 = {:.1e}", 1.0 + a1 + a2);
    assert!(
        (1.0 + a1 + a2).abs() < 0.05 && b > 0.0,
        "a pole near 1 and b > 0: {a1} {a2} {b}"
    );
    // The identification error over 5…200 s of the sweep (0.1…2 Hz).
    let window = &history[250..10_000];
    type Sample = ([f64; 3], f64, f64);
    let rms =
        |f: &dyn Fn(&Sample) -> f64| (window.iter().map(|h| f(h).powi(2)).sum::<f64>() / window.len() as f64).sqrt();
    let (prediction, motion) = (rms(&|h| h.1), rms(&|h| h.2));
    println!(
        "one-step prediction error RMS over 5…200 s: {:.0} µm against {:.0} µm of motion per period",
        prediction * 1e6,
        motion * 1e6
    );
    // "identification error is acceptable" (Fig. 7.6, not quantified): measured 0.36 of the
    // motion it predicts — the rest is stick-slip at the reversals and the pump's dead zone,
    // which model 7.11 leaves out; a wrong model (e.g. b of the wrong sign) gives ≥ 1.
    assert!(prediction < 0.5 * motion, "{prediction} vs {motion}");
}
