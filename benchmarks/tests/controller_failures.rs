//! What makes `sp` and `hybrid+vl` fail on the testbed near the critical mass, as the leaderboard
//! scores them (suite `thesis-v1`, the benchmark's own failure rule: a relief, cavitation or
//! end-stop event, or an error above 0.25 m).
//!
//! - `sp` (Ch. 3): the flow term of D_pd must take the area of the line that is high now, not of
//!   the line the force asks for; with the wrong one the position feedback changes sign (module
//!   doc of `sp`, "The flow term's area"). Checked on the suite's scenarios and, for the margin,
//!   on a stiff-fluid plant that keeps only the flow balance of the high line.
//! - `hybrid+vl` (§7.4): on `critical-mass-68kg` some noise seeds leave an estimate with which
//!   the certainty-equivalence loop is unstable (module doc of `hybrid`, "Near the critical mass
//!   with `vl`"). Checked against the closed-loop polynomial of the law on the nominal model,
//!   with the clamp (`rls.projection_norm = "euclidean"`) and with the default P⁻¹-weighted
//!   projection, which keeps it stable on every seed.

use valveless_bench::bench::run_one;
use valveless_bench::suite::Suite;
use valveless_controllers::hybrid::{HybridConfig, ModelEstimate, ModelOrder};
use valveless_controllers::singular_perturbation::SingularPerturbation;
use valveless_controllers::{Controller, Measurement, Reference, make};
use valveless_env::env::Env;
use valveless_env::params::PlantParams;

fn suite() -> Suite {
    Suite::load("thesis-v1").unwrap()
}

/// The nominal prior of `scenario` in thesis-v1 (seed 1).
fn prior(scenario: &str) -> PlantParams {
    suite().scenario(scenario).unwrap().scenario.sample(1).unwrap().nominal
}

#[test]
fn sp_follows_two_sine_82kg_and_the_critical_mass_without_a_safety_event() {
    // The scenarios where the force's area in the flow term makes `sp` run away on every seed:
    // two-sine-82kg diverges after the frequency switch at 30 s, the extend/retract cycles hit
    // the bottom end stop while retracting with line B high. With the flow area of the high line
    // every leaderboard seed passes, `sp+vl` too, and the error stays within 0.1 m.
    let suite = suite();
    for (spec, scenario) in [
        ("sp", "two-sine-82kg"),
        ("sp", "critical-mass-61kg"),
        ("sp", "critical-mass-68kg"),
        ("sp+vl", "critical-mass-61kg"),
        ("sp+vl", "critical-mass-68kg"),
    ] {
        let index = suite.scenarios.iter().position(|s| s.name == scenario).unwrap();
        for seed in 1..=5 {
            let r = run_one(&suite, spec, index, seed);
            println!(
                "{spec} on {scenario} seed {seed}: score {:.1}, RMS {:.1} mm, max {:.1} mm, {:?}",
                r.score,
                r.metrics.rms_error_m * 1e3,
                r.metrics.max_error_m * 1e3,
                r.failure
            );
            assert!(r.failure.is_none(), "{spec} on {scenario} seed {seed}: {:?}", r.failure);
            assert!(r.metrics.max_error_m < 0.1, "{spec} on {scenario} seed {seed}");
        }
    }
}

/// `sp` (default configuration, built on `prior`) on a stiff-fluid plant: the rod follows the
/// flow into the high line, ẋ = ω·D_p/`plant_area_m2`, behind the prior's first-order pump and
/// dead zone, at 50 Hz. The measurement reports line B (or A) 0.5 MPa above the charge pressure.
/// The reference retracts at 0.1 m/s from 0.45 m for 4 s, fast enough that the regularized
/// Coulomb term of F_req is saturated. Returns the largest |e| over the last 2 s [m].
fn stiff_fluid_error_m(prior: &PlantParams, line_b_high: bool, plant_area_m2: f64) -> f64 {
    let dt = 0.02;
    let speed = -0.1;
    let p0 = prior.valves.charge_pressure_pa;
    let (pressure_a_pa, pressure_b_pa) = if line_b_high { (p0, p0 + 5e5) } else { (p0 + 5e5, p0) };
    let omega = prior.pump.shaft_speed_rpm / 60.0;
    let alpha = 1.0 / prior.pump.time_constant_s;
    let d_max = prior.pump.max_displacement_m3_per_rev;
    let mut sp = SingularPerturbation::new(Default::default(), prior).unwrap();
    let (mut x, mut d) = (0.45, plant_area_m2 * speed / omega);
    let mut largest = 0.0f64;
    for k in 0..200 {
        let t = k as f64 * dt;
        let reference = Reference {
            position_m: 0.45 + speed * t,
            velocity_m_per_s: speed,
            acceleration_m_per_s2: 0.0,
        };
        let measurement = Measurement {
            position_m: x,
            pressure_a_pa,
            pressure_b_pa,
            shaft_speed_rpm: prior.pump.shaft_speed_rpm,
            ..Measurement::default()
        };
        let target = d_max * prior.pump_dead_zone(sp.update(&measurement, &reference, dt).pump_current_ma);
        // The first-order pump over the held command, exactly: D and its integral.
        let decay = -(-alpha * dt).exp_m1();
        x += omega * (target * dt + (d - target) * decay / alpha) / plant_area_m2;
        d += decay * (target - d);
        if t + dt > 2.0 {
            largest = largest.max((x - (0.45 + speed * (t + dt))).abs());
        }
    }
    largest
}

#[test]
fn sp_flow_area_margin_lies_below_the_ratio_of_the_two_areas() {
    // The module doc of `sp`: the position feedback keeps its sign only while the flow term's
    // area A_f exceeds the high line's A_p by less than (λ1 + k)·β; in continuous time that is a
    // factor ≈ 1.4 on two-sine-82kg's prior (96.6 kg). The sampled loop, the controller itself
    // at 50 Hz on the stiff-fluid plant, keeps the ramp within 20 mm up to A_f = 1.2·A_p and
    // falls into a limit cycle at full displacement (|e| > 50 mm) from 1.4·A_p on, for either
    // high line. A1/A2 = 1.8 lies beyond: the force's area A1 in the flow term while line B is
    // high is unstable, and the area of the line the pressures name keeps the error at 2 mm.
    let prior = prior("two-sine-82kg");
    assert_eq!(prior.load.moving_mass_kg(), 96.6);
    let (a1, a2) = (prior.cylinder.piston_area_m2(), prior.cylinder.annulus_area_m2());
    for (line_b_high, high_area) in [(true, a2), (false, a1)] {
        let error = |ratio: f64| stiff_fluid_error_m(&prior, line_b_high, high_area / ratio);
        let (matched, inside, outside, beyond) = (error(1.0), error(1.2), error(1.4), error(a1 / a2));
        println!(
            "line {} high: |e| over 2–4 s with A_f/A_p = 1: {:.1} mm, 1.2: {:.1} mm, 1.4: {:.1} mm, \
             A1/A2 = {:.2}: {:.1} mm",
            if line_b_high { "B" } else { "A" },
            matched * 1e3,
            inside * 1e3,
            outside * 1e3,
            a1 / a2,
            beyond * 1e3
        );
        assert!(matched < 5e-3, "{matched}");
        assert!(inside < 20e-3, "{inside}");
        assert!(outside > 50e-3, "{outside}");
        assert!(beyond > 50e-3, "{beyond}");
    }
    // The controller told that line A is high while the plant runs with line B high: the flow
    // term takes A1 against the plant's A2, as the force's area would.
    let wrong = stiff_fluid_error_m(&prior, false, a2);
    println!("A_f = A1 on a plant with line B high: {:.1} mm", wrong * 1e3);
    assert!(wrong > 50e-3, "{wrong}");
}

/// One episode of `hybrid+vl` (configuration `config`) on critical-mass-68kg, noise seed `seed`.
struct CriticalMassRun {
    /// When f̂ first sat on the prior box's bound |f| = b/2 [s].
    on_bound: Option<f64>,
    /// When c1 of the certainty-equivalence loop on the nominal model first turned negative [s].
    unstable: Option<f64>,
    /// When the rod first hit an end stop [s].
    end_stop: Option<f64>,
    /// The least c1 [1/s] with the â, b̂ it came from.
    least_c1: (f64, f64, f64),
    /// c0 = (b/b̂)·p² at the least c1 [1/s²].
    c0: f64,
}

fn critical_mass_68kg_run(seed: u64, config: &serde_json::Value) -> CriticalMassRun {
    let suite = suite();
    let scenario = &suite.scenario("critical-mass-68kg").unwrap().scenario;
    let p = HybridConfig::default().error_pole_rad_per_s;
    let episode = scenario.sample(seed).unwrap();
    let nominal = ModelEstimate::nominal(&episode.nominal, ModelOrder::Second).unwrap();
    let (a, b) = (nominal.a[0], nominal.b);
    let mut controller = make("hybrid+vl", &episode.nominal, config).unwrap();
    let mut env = Env::new(episode);
    env.reset();
    controller.reset();
    let mut observation = *env.observation();
    let mut diagnostics = Vec::new();
    let (mut on_bound, mut unstable, mut end_stop) = (None, None, None);
    let mut least_c1 = (f64::INFINITY, 0.0, 0.0);
    loop {
        let command = controller.update(&observation.measurement, &observation.reference, env.period_s());
        diagnostics.clear();
        controller.diagnostics(&mut diagnostics);
        let get = |name: &str| diagnostics.iter().find(|(n, _)| *n == name).unwrap().1;
        let (a_hat, b_hat, f_hat) = (get("a_hat"), get("b_hat"), get("f_hat"));
        // The error polynomial s² + c1·s + c0 of the law of (â, b̂) on s(s + a)·y = b·u + f.
        let c1 = a + b / b_hat * (2.0 * p - a_hat);
        let t = observation.measurement.time_s;
        if (f_hat.abs() - 0.5 * b).abs() < 1e-9 {
            on_bound.get_or_insert(t);
        }
        if c1 < 0.0 {
            unstable.get_or_insert(t);
        }
        if c1 < least_c1.0 {
            least_c1 = (c1, a_hat, b_hat);
        }
        let step = env.step(&command).unwrap();
        if step.summary.events.end_stop {
            end_stop.get_or_insert(t);
        }
        observation = step.observation;
        if step.finished {
            break;
        }
    }
    let c0 = b / least_c1.2 * p * p;
    CriticalMassRun {
        on_bound,
        unstable,
        end_stop,
        least_c1,
        c0,
    }
}

#[test]
fn hybrid_vl_with_the_clamp_hits_the_end_stop_only_after_its_estimate_makes_the_loop_unstable() {
    // The module doc of `hybrid`, "Near the critical mass with `vl`": with the clamp instead of
    // the default P⁻¹-weighted projection, on critical-mass-68kg the estimate of some noise seeds reaches the prior box's
    // bound |f| = b/2 as the rod accelerates out of the stall; â and b̂ then drift until the
    // certainty-equivalence loop on the nominal model, s² + c1·s + c0 with
    // c1 = a + (b/b̂)·(2p − â) and c0 = (b/b̂)·p², has c1 < 0: a real pole in the right half
    // plane. Seeds 2 and 11 do this and run into the top end stop after it; the others keep c1
    // above 4 1/s and no event.
    for seed in [1, 2, 3, 4, 5, 11] {
        let clamp = serde_json::json!({"hybrid": {"rls": {"projection_norm": "euclidean"}}});
        let run = critical_mass_68kg_run(seed, &clamp);
        let (c1, a_hat, b_hat) = run.least_c1;
        let pole = if c1 < 0.0 {
            (-c1 + (c1 * c1 - 4.0 * run.c0).max(0.0).sqrt()) / 2.0
        } else {
            f64::NAN
        };
        println!(
            "seed {seed}: f̂ on the bound from {:?} s, c1 < 0 from {:?} s, least c1 {c1:.1} 1/s \
             (â = {a_hat:.2}, b̂ = {b_hat:.3}, pole {pole:.1} 1/s), end stop from {:?} s",
            run.on_bound, run.unstable, run.end_stop
        );
        match run.end_stop {
            Some(hit) => {
                let (bound, unstable) = (run.on_bound.unwrap(), run.unstable.unwrap());
                assert!(bound < unstable && unstable < hit, "seed {seed}");
                assert!(pole > 10.0, "seed {seed}: {pole}");
            }
            None => {
                assert!(run.on_bound.is_none() && c1 > 4.0, "seed {seed}: {c1}");
            }
        }
        assert_eq!(run.end_stop.is_some(), [2, 11].contains(&seed), "seed {seed}");
    }
}

#[test]
fn hybrid_vl_with_the_weighted_projection_keeps_the_loop_stable_near_the_critical_mass() {
    // The same scenario with the default `rls.projection_norm = "inverse-covariance"`: when f̂ reaches its
    // bound, the P⁻¹-weighted projection moves the correlated â and b̂ to the constrained fit
    // instead of leaving them to drift. No seed of 1–20 hits an end stop, and c1 of the loop
    // on the nominal model stays positive throughout, above 4 1/s (measured: ≥ 4.7 1/s), on
    // the seeds whose f̂ reaches the bound (2, 11 and 16) as on the others.
    let mut on_bound = Vec::new();
    for seed in 1..=20 {
        let run = critical_mass_68kg_run(seed, &serde_json::Value::Null);
        let (c1, a_hat, b_hat) = run.least_c1;
        println!(
            "seed {seed}: f̂ on the bound from {:?} s, least c1 {c1:.1} 1/s (â = {a_hat:.2}, \
             b̂ = {b_hat:.3}, c0 = {:.1} 1/s²), end stop from {:?} s",
            run.on_bound, run.c0, run.end_stop
        );
        assert!(run.end_stop.is_none(), "seed {seed}: end stop at {:?} s", run.end_stop);
        assert!(run.unstable.is_none() && c1 > 4.0, "seed {seed}: c1 = {c1}");
        if run.on_bound.is_some() {
            on_bound.push(seed);
        }
    }
    println!("f̂ on its bound: seeds {on_bound:?}");
    assert!(on_bound.contains(&2) && on_bound.contains(&11), "{on_bound:?}");
}
