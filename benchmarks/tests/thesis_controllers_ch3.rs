//! Thesis claims for the controllers `sp` (Ch. 3), `pd` (§7.3) and `vl-pump` (§4.5) as
//! closed-loop runs on the plant. Each test names the figure it checks,
//! prints what it measured and asserts it with a stated margin. The tracking error is the
//! thesis' e = x − x_d (Eq. 3.14), true position against the reference at the period's end.

use valveless_bench::criteria::{CircuitVerdict, judge};
use valveless_bench::runner::{Run, run_episode};
use valveless_controllers::make;
use valveless_env::params::PlantParams;
use valveless_env::scenario::{Episode, Scenario};

fn episode(scenario: &str) -> Episode {
    Scenario::builtin(scenario).unwrap().sample(1).unwrap()
}

/// Runs `spec` with `config` on `episode`, the controller built on the episode's nominal prior.
fn run(episode: Episode, spec: &str, config: serde_json::Value) -> Run {
    let mut controller = make(spec, &episode.nominal, &config).unwrap();
    let run = run_episode(episode, controller.as_mut());
    assert!(run.failure.is_none(), "{spec}: {:?}", run.failure);
    run
}

/// e = x − x_d per row [m].
fn errors(run: &Run) -> Vec<(f64, f64)> {
    run.trace
        .rows
        .iter()
        .map(|r| (r.time_s, r.position_m - r.reference_end_m))
        .collect()
}

/// Largest |e| over the run [m].
fn max_abs_error(run: &Run) -> f64 {
    errors(run).iter().map(|(_, e)| e.abs()).fold(0.0, f64::max)
}

/// Mean of e over `from_s ≤ t < to_s` [m].
fn mean_error(run: &Run, from_s: f64, to_s: f64) -> f64 {
    let window: Vec<f64> = errors(run)
        .into_iter()
        .filter(|(t, _)| (from_s..to_s).contains(t))
        .map(|(_, e)| e)
        .collect();
    window.iter().sum::<f64>() / window.len() as f64
}

/// An exponential e(t) = e_∞ + c·exp(−r·t) through the means m1, m2, m3 of three consecutive
/// windows of length `window_s` (Aitken's construction): (e_∞, r).
fn exponential_fit(m: [f64; 3], window_s: f64) -> (f64, f64) {
    let limit = (m[0] * m[2] - m[1] * m[1]) / (m[0] + m[2] - 2.0 * m[1]);
    let rate = ((m[0] - limit) / (m[1] - limit)).ln() / window_s;
    (limit, rate)
}

/// The static error that `sp` leaves for the case-drain leakage of line A at the return
/// pressure, C_ext·P_r, which the thesis neglects (module doc of `sp`, "Steady state"):
/// e_∞ = −C_ext·P_r / (k·λ1·(A·τ_lead + c_l·M/A)).
fn sp_static_error_m(prior: &PlantParams, k_lambda1: f64, lead_s: f64) -> f64 {
    let a = prior.cylinder.piston_area_m2();
    let c_l = prior.pump.cross_port_leakage_m3_per_s_pa + prior.lines.external_leakage_m3_per_s_pa;
    let flow = prior.lines.external_leakage_m3_per_s_pa * prior.valves.charge_pressure_pa;
    -flow / (k_lambda1 * (a * lead_s + c_l * prior.load.moving_mass_kg() / a))
}

#[test]
fn sp_step_error_decays_exponentially_on_the_ch3_simulation() {
    // Figs. 3.3 (case 1) and 3.7 (case 2): "the cylinder position strictly follows the desired
    // trajectory", "the tracking error exponentially decays" (Theorems 3.2, 3.3). ch3-step:
    // Table 3.1 plant, 0.2 m step at 0.5 s shaped by Eq. 3.13 (ω_n = 4 rad/s), 100 Hz.
    // After the transient (t ≥ 2.5 s, 2 s after the jump) three 0.5 s windows of e must fit an
    // exponential whose limit predicts the last window, and the final error is below 1 mm.
    let prior = episode("ch3-step").nominal;
    for (case, config) in [(2, serde_json::json!({})), (1, serde_json::json!({"case": 1}))] {
        let r = run(episode("ch3-step"), "sp", config);
        let m = [
            mean_error(&r, 2.5, 3.0),
            mean_error(&r, 3.0, 3.5),
            mean_error(&r, 3.5, 4.0),
        ];
        let (limit, rate) = exponential_fit(m, 0.5);
        let last = mean_error(&r, 4.5, 5.0);
        let max = max_abs_error(&r);
        let final_error = errors(&r).last().unwrap().1;
        println!(
            "sp case {case}: max |e| {:.2} mm, window means {:.3} {:.3} {:.3} mm, fit: rate {rate:.2} 1/s, \
             limit {:.3} mm; last window {:.3} mm, final {:.3} mm",
            max * 1e3,
            m[0] * 1e3,
            m[1] * 1e3,
            m[2] * 1e3,
            limit * 1e3,
            last * 1e3,
            final_error * 1e3
        );
        assert!(
            max < 5e-3,
            "case {case}: follows the 0.2 m step within 5 mm (measured {max})"
        );
        assert!(rate > 1.0, "case {case}: decays faster than 1/s (measured {rate})");
        assert!(
            (limit - last).abs() < 0.05e-3,
            "case {case}: the exponential predicts the last window within 0.05 mm ({limit} vs {last})"
        );
        assert!(final_error.abs() < 1e-3, "case {case}: final error {final_error} m");
        // The limit is the static leakage the thesis ignores (c_l·P_r, §3.1), predicted within
        // 20% from the loop's position stiffness with the default lead.
        let sp = valveless_controllers::singular_perturbation::SingularPerturbation::new(
            serde_json::from_value(if case == 1 {
                serde_json::json!({"case": 1})
            } else {
                serde_json::json!({})
            })
            .unwrap(),
            &prior,
        )
        .unwrap();
        let predicted = sp_static_error_m(&prior, 64.0, sp.flow_path_lag_s(0.01));
        println!("  predicted static error {:.3} mm", predicted * 1e3);
        assert!(
            (last - predicted).abs() < 0.2 * predicted.abs(),
            "case {case}: static error {last} vs predicted {predicted}"
        );
    }
}

#[test]
fn sp_as_printed_on_sampled_data_lags_far_behind_the_step() {
    // The module doc of `sp`: with the velocity estimate's and the pump's lag uncompensated
    // (velocity_lead_s = 0, Eqs. 3.24/3.26 as printed on sampled data) the reduced loop sees
    // only a few % of the commanded acceleration. It stays bounded but lags far behind; the
    // lead is what makes Figs. 3.3/3.7 reproduce.
    let led = max_abs_error(&run(episode("ch3-step"), "sp", serde_json::json!({})));
    let printed = max_abs_error(&run(
        episode("ch3-step"),
        "sp",
        serde_json::json!({"velocity_lead_s": 0.0}),
    ));
    println!(
        "sp max |e|: {:.2} mm with the default lead, {:.1} mm without",
        led * 1e3,
        printed * 1e3
    );
    assert!(printed > 20.0 * led, "{printed} vs {led}");
    assert!(printed < 0.3, "bounded within the stroke: {printed}");
}

#[test]
fn sp_stays_stable_and_keeps_its_steady_state_with_the_bulk_modulus_halved() {
    // Fig. 3.11: "the same parameters as Case 1 except the bulk modulus has been reduced 50%.
    // It can be seen that the fast mode does change but the system stability and steady state
    // tracking still hold." ch3-step-half-bulk against ch3-step, both cases: the peak error
    // within 1 mm of the full-β run's, the final error within 0.05 mm of it, no relief or
    // cavitation, and the pressure ripple (the fast mode) changes by more than 10%.
    for config in [serde_json::json!({"case": 1}), serde_json::json!({})] {
        let full = run(episode("ch3-step"), "sp", config.clone());
        let half = run(episode("ch3-step-half-bulk"), "sp", config.clone());
        assert_eq!(half.env.plant().params().fluid.bulk_modulus_pa, 3.445e8);
        let (max_full, max_half) = (max_abs_error(&full), max_abs_error(&half));
        let (final_full, final_half) = (mean_error(&full, 4.5, 5.0), mean_error(&half, 4.5, 5.0));
        // The fast mode: the pressure lags its slow-manifold value by ε/(c_l + A²·τ_lead/M), twice
        // as long with β halved; measured as the largest difference of p_a between the runs.
        let pressure_change = full
            .trace
            .rows
            .iter()
            .zip(&half.trace.rows)
            .map(|(a, b)| (a.pressure_a_pa - b.pressure_a_pa).abs())
            .fold(0.0, f64::max);
        let peak = |r: &Run| r.trace.rows.iter().map(|row| row.pressure_a_pa).fold(0.0, f64::max);
        println!(
            "sp {config}: max |e| {:.2} → {:.2} mm, final {:.3} → {:.3} mm, peak p_a {:.3} → {:.3} MPa, \
             largest p_a difference {:.1} kPa (β → β/2)",
            max_full * 1e3,
            max_half * 1e3,
            final_full * 1e3,
            final_half * 1e3,
            peak(&full) / 1e6,
            peak(&half) / 1e6,
            pressure_change / 1e3
        );
        assert!(max_half < max_full + 1e-3, "{max_half} vs {max_full}");
        assert!(
            (final_half - final_full).abs() < 0.05e-3,
            "{final_half} vs {final_full}"
        );
        let events = half.env.plant().event_counts();
        assert_eq!((events.relief, events.cavitation), (0, 0), "{events:?}");
        assert!(!judge(&half.trace).oscillation, "no limit cycle with β halved");
        assert!(
            pressure_change > 1e3,
            "the fast mode changes with β: {pressure_change} Pa"
        );
    }
}

#[test]
fn pd_leaves_a_static_error_on_the_step_at_142_8_kg() {
    // Fig. 7.14 (§7.3): the PD benchmark "can not achieve perfect tracking and there are static
    // errors in steady states". step-143kg: testbed, 142.8 kg added, 0.1 → 0.3 m at 1 s, 50 Hz
    // with sensor noise. Holding the load takes the displacement δ_hold that makes up the
    // leakage of line A, C_ip·(p_a − p_b) + C_ext·p_a; a PD without integral commands it only
    // from a standing error δ_hold/K_p below the set-point. Measured over the last 3 s: more
    // than 1 mm, within 15% of that prediction, and steady (drift below 0.1 mm).
    let episode = episode("step-143kg");
    let params = episode.params;
    let r = run(episode, "pd", serde_json::json!({}));
    let e_ss = mean_error(&r, 12.0, 15.0);
    let drift = mean_error(&r, 14.0, 15.0) - mean_error(&r, 12.0, 13.0);
    let last = r.trace.rows.last().unwrap();
    let leakage = params.pump.cross_port_leakage_m3_per_s_pa * (last.pressure_a_pa - last.pressure_b_pa)
        + params.lines.external_leakage_m3_per_s_pa * last.pressure_a_pa;
    let full_flow = params.pump.max_displacement_m3_per_rev * params.pump.shaft_speed_rpm / 60.0;
    let gain = valveless_controllers::pd::PdConfig::default().proportional_gain_per_m;
    let predicted = -leakage / full_flow / gain;
    println!(
        "pd at 142.8 kg: static error {:.2} mm (predicted δ_hold/K_p = {:.2} mm), drift {:.3} mm, \
         max |e| {:.1} mm",
        e_ss * 1e3,
        predicted * 1e3,
        drift * 1e3,
        max_abs_error(&r) * 1e3
    );
    assert!(
        e_ss < -1e-3,
        "a static error of more than 1 mm below the set-point: {e_ss}"
    );
    assert!(
        (e_ss - predicted).abs() < 0.15 * predicted.abs(),
        "{e_ss} vs {predicted}"
    );
    assert!(drift.abs() < 0.1e-3, "steady: {drift}");
}

/// The backhoe boom of §4.5 near its critical load, as the thesis' simulation sees it: the
/// inertia of boom, arm and bucket reflected to the rod and a nearly balanced weight. The
/// preset's 1500 kg at full gravity is 4× the critical mass and has no limit cycle; the
/// thesis' Fig. 4.16 (geometry, loads) is not in the text, so both numbers are assumptions.
const BOOM_SCENARIO: &str = r#"
name = "backhoe-boom-near-critical"
description = "Backhoe boom of §4.5 with its inertia reflected to the rod and the weight near the critical load; extend 0.4 m and back, 100 Hz"
thesis = "§4.5, Eq. 4.21, Fig. 4.17 (limit cycles at 0.5–1 Hz, pump bandwidth 10 Hz)"
preset = "backhoe"
control_rate_hz = 100.0
duration_s = 10.0
initial_position_m = 0.2

[overrides.load]
platform_mass = { value = 50000.0, unit = "kg", source = "assumption (Fig. 4.16 not in the text): a 1500 kg boom structure of 4500 kg·m² about its pivot, driven at a 0.3 m moment arm, reflects I/r² = 50 t to the rod; the hydraulic mode falls to the Hz range of §4.5" }
gravity = { value = 0.1134, unit = "m/s2", source = "assumption: a nearly balanced boom, weight along the rod 50 t × 0.1134 m/s² = 5.67 kN = 1.6× the critical load of Eq. 4.2 (361 kg at 200 psi)" }

[reference]
kind = "steps"
initial_m = 0.2
set_points = [ { time_s = 0.5, position_m = 0.6 }, { time_s = 5.0, position_m = 0.2 } ]
shaping = { natural_frequency_rad_per_s = 2.0, damping_ratio = 1.0 }
"#;

/// The same extend/retract cycle on the backhoe preset as it is.
const BACKHOE_SCENARIO: &str = r#"
name = "backhoe-extend-retract"
description = "Backhoe preset as written (1500 kg at full gravity): extend 0.4 m and back, 100 Hz"
thesis = "§4.5 (boom function)"
preset = "backhoe"
control_rate_hz = 100.0
duration_s = 10.0
initial_position_m = 0.2

[reference]
kind = "steps"
initial_m = 0.2
set_points = [ { time_s = 0.5, position_m = 0.6 }, { time_s = 5.0, position_m = 0.2 } ]
shaping = { natural_frequency_rad_per_s = 2.0, damping_ratio = 1.0 }
"#;

fn inline(text: &str) -> Episode {
    Scenario::from_toml_str(text, "benchmarks/tests/thesis_controllers_ch3.rs")
        .unwrap()
        .sample(1)
        .unwrap()
}

fn describe(name: &str, v: &CircuitVerdict) -> String {
    format!(
        "{name}: oscillation {} ({:.0}% of periods), shuttle crossings {:.1}/s, mean in-period \
         peak-to-peak {:.0} kPa",
        v.oscillation,
        100.0 * v.oscillating_fraction,
        v.crossings_per_s,
        v.mean_peak_to_peak_pa / 1e3
    )
}

#[test]
fn vl_pump_removes_the_limit_cycle_of_a_slow_boom() {
    // §4.5: where "the frequency of limit cycles is relative low" and "the bandwidth of the
    // control efforts can be higher", the virtual leakage of Eq. 4.21 can be made by the pump.
    // On the boom of BOOM_SCENARIO (hydraulic mode 2.6 Hz at mid-stroke: above the thesis'
    // 0.5–1 Hz, four times below the 10 Hz pump) the outer loop `p` alone oscillates;
    // `p+vl-pump` does not and cuts the in-period pressure swing by more than 10×. The preset's
    // flow valves (`p+vl`) are too small for the 50 t (Eq. 4.15) and only reduce it: printed.
    let e = inline(BOOM_SCENARIO);
    let p = &e.params;
    println!(
        "boom: weight along the rod {:.2}× the critical load, hydraulic mode {:.1} Hz at 0.4 m",
        p.load.moving_mass_kg() / p.critical_mass_kg(),
        p.hydraulic_natural_frequency_hz(0.4)
    );
    let alone = judge(&run(e.clone(), "p", serde_json::json!({})).trace);
    let valves = judge(&run(e.clone(), "p+vl", serde_json::json!({})).trace);
    let pump = judge(&run(e, "p+vl-pump", serde_json::json!({})).trace);
    println!("{}", describe("p", &alone));
    println!("{}", describe("p+vl (the preset's flow valves)", &valves));
    println!("{}", describe("p+vl-pump", &pump));
    assert!(alone.oscillation && alone.crossings_per_s > 1.0, "{alone:?}");
    assert!(!pump.oscillation && pump.crossings_per_s < 1.0, "{pump:?}");
    assert!(pump.mean_peak_to_peak_pa < 0.1 * alone.mean_peak_to_peak_pa);
}

#[test]
fn vl_pump_damps_the_pressure_ripple_on_the_backhoe_preset() {
    // The backhoe preset as written carries 4× its critical load: `p` shows no limit cycle
    // there, so Eq. 4.21 can only damp what ripple there is. Measured: the mean in-period
    // pressure peak-to-peak over the motion phases falls by more than 30%.
    let e = inline(BACKHOE_SCENARIO);
    let alone = judge(&run(e.clone(), "p", serde_json::json!({})).trace);
    let pump = judge(&run(e, "p+vl-pump", serde_json::json!({})).trace);
    println!("{}", describe("p", &alone));
    println!("{}", describe("p+vl-pump", &pump));
    assert!(!alone.oscillation, "no limit cycle to remove on the preset: {alone:?}");
    assert!(!pump.oscillation);
    assert!(
        pump.mean_peak_to_peak_pa < 0.7 * alone.mean_peak_to_peak_pa,
        "{} vs {}",
        pump.mean_peak_to_peak_pa,
        alone.mean_peak_to_peak_pa
    );
}

#[test]
fn every_controller_runs_on_every_preset_with_finite_commands() {
    // Every controller must run on every preset without diverging (DESIGN §3). Each
    // controller (alone and composed with the inner loops) on a testbed, ch3 and backhoe
    // scenario: the episode completes, every command, diagnostic and state stays finite and
    // the rod stays within the stroke.
    let specs = [
        ("p", serde_json::json!({})),
        ("pd", serde_json::json!({})),
        ("sp", serde_json::json!({})),
        ("sp", serde_json::json!({"case": 1})),
        ("vl", serde_json::json!({})),
        ("vl-pump", serde_json::json!({})),
        ("pd+vl", serde_json::json!({})),
        ("sp+vl", serde_json::json!({})),
        ("p+vl-pump", serde_json::json!({})),
        ("pd+vl-pump", serde_json::json!({})),
        ("sp+vl-pump", serde_json::json!({})),
        ("adaptive", serde_json::json!({})),
        ("adaptive+vl", serde_json::json!({})),
        ("hybrid", serde_json::json!({})),
        ("hybrid+vl", serde_json::json!({})),
    ];
    let episodes = [
        ("step-143kg", episode("step-143kg")),
        ("extend-retract", episode("extend-retract")),
        ("ch3-step", episode("ch3-step")),
        ("ch3-step-half-bulk", episode("ch3-step-half-bulk")),
        ("backhoe", inline(BACKHOE_SCENARIO)),
        ("backhoe boom", inline(BOOM_SCENARIO)),
    ];
    for (scenario, e) in &episodes {
        for (spec, config) in &specs {
            let stroke = e.params.cylinder.stroke_m;
            let mut controller = make(spec, &e.nominal, config).unwrap();
            let mut env = valveless_env::env::Env::new(e.clone());
            let mut observation = *env.observation();
            let mut diagnostics = Vec::new();
            loop {
                let u = controller.update(&observation.measurement, &observation.reference, env.period_s());
                diagnostics.clear();
                controller.diagnostics(&mut diagnostics);
                let context = format!("{spec} {config} on {scenario} at period {}", observation.period);
                assert!(
                    [u.pump_current_ma, u.valve_a, u.valve_b].iter().all(|x| x.is_finite()),
                    "{context}: {u:?}"
                );
                assert!(
                    diagnostics.iter().all(|(_, x)| x.is_finite()),
                    "{context}: {diagnostics:?}"
                );
                let step = env.step(&u).unwrap();
                let s = step.state;
                assert!(
                    [s.position_m, s.velocity_m_per_s, s.pressure_a_pa, s.pressure_b_pa]
                        .iter()
                        .all(|x| x.is_finite()),
                    "{context}: {s:?}"
                );
                assert!((-0.01..=stroke + 0.01).contains(&s.position_m), "{context}: {s:?}");
                observation = step.observation;
                if step.finished {
                    break;
                }
            }
        }
    }
}
