//! The optional model features of DESIGN §2.2, each off by default and each checked against the
//! measurement or the balance it comes from: the entrained-air bulk modulus (thesis §2.1.1), the
//! direction-dependent friction (the tilting cart, Fig. 7.24), external force pulses and the pump
//! flow ripple. Open-loop: the pump and valves are driven directly.

mod common;
use common::{pump, ringing_frequency_hz, testbed};

use std::f64::consts::TAU;

use valveless_env::env::Env;
use valveless_env::params::PlantParams;
use valveless_env::plant::{Command, Integrator, Plant, PlantState};
use valveless_env::scenario::{ForcePulse, Scenario};

/// The §2.1.1 fit of `FluidParams::entrained_air_drop`: r = 0.335, p_air = 2.33 MPa.
fn with_entrained_air(mut p: PlantParams) -> PlantParams {
    p.fluid.entrained_air_drop = 0.335;
    p.fluid.entrained_air_pressure_scale_pa = 2.33e6;
    p
}

// ---------------------------------------------------------------------------------------------
// Entrained air (thesis §2.1.1)

#[test]
fn entrained_air_bulk_modulus_matches_the_measurements_of_section_2_1_1() {
    // §2.1.1 (after [18]): air-free β = 1701 MPa; in a pump-pipe-valve system 1132 MPa "when the
    // load pressure was approximately at atmosphere" (gauge 0), 1631 MPa at 5 MPa and 1686 MPa
    // at 10 MPa. The model β(p) = β·(1 − r·exp(−p_abs/p_air)) with the documented fit must
    // reproduce each within 1% (FluidParams claims 0.5%).
    let mut p = with_entrained_air(testbed(0.0));
    p.fluid.bulk_modulus_pa = 1701e6;
    let plant = Plant::new(p, 0.25);
    let mut report = Vec::new();
    let mut worst: f64 = 0.0;
    for (gauge_pa, measured_pa) in [(0.0, 1132e6), (5e6, 1631e6), (10e6, 1686e6)] {
        let model = plant.bulk_modulus_pa(gauge_pa);
        let error = model / measured_pa - 1.0;
        worst = worst.max(error.abs());
        report.push(format!(
            "{:.0} MPa: model {:.1} MPa vs measured {:.0} MPa ({:+.2}%)",
            gauge_pa / 1e6,
            model / 1e6,
            measured_pa / 1e6,
            100.0 * error
        ));
    }
    assert!(worst < 0.01, "β(p) off the §2.1.1 data: {}", report.join("; "));
    // Far above the air's pressure scale the air is dissolved: the air-free value.
    assert!((plant.bulk_modulus_pa(50e6) / 1701e6 - 1.0).abs() < 1e-3);
}

#[test]
fn without_entrained_air_the_bulk_modulus_is_constant() {
    // The default (r = 0): β = 6.89e8 Pa (Table 3.1) at every pressure, cavitation to relief.
    let p = testbed(0.0);
    assert_eq!(p.fluid.entrained_air_drop, 0.0, "off by default");
    let plant = Plant::new(p, 0.25);
    for gauge_pa in [-0.09e6, 0.0, 1.0342e6, 5e6, 10.34e6, 20e6] {
        assert_eq!(plant.bulk_modulus_pa(gauge_pa), 6.89e8, "at {gauge_pa} Pa");
    }
    // With the air model the same pressures see a softer, rising β.
    let air = Plant::new(with_entrained_air(p), 0.25);
    let betas: Vec<f64> = [0.0, 1e6, 5e6, 10e6].iter().map(|&g| air.bulk_modulus_pa(g)).collect();
    assert!(betas.windows(2).all(|w| w[0] < w[1]), "rises with pressure: {betas:?}");
    assert!(betas[0] < 0.7 * 6.89e8, "a third softer near atmosphere: {betas:?}");
}

#[test]
fn entrained_air_lowers_the_ringing_frequency_of_the_trapped_lines() {
    // Empty platform (15 kg): the lines sit at low pressure, p_a = P0 = 1.03 MPa and
    // p_b = 1.63 MPa, where the air model softens the oil to β(p_a) = 0.79·β and
    // β(p_b) = 0.84·β. Lines trapped as in physics.rs (no shuttle, check valves, leakage or
    // Stribeck friction), so the ringing is the hydraulic mode √(k/m)/2π with
    // k = β(p_a)·A1²/V_a + β(p_b)·A2²/V_b: its frequency must drop by √(k_air/k_free) ≈ 0.90
    // (≈ 42 Hz → 37.5 Hz at 5 cm).
    for x in [0.05, 0.25] {
        let mut p = testbed(0.0);
        p.pump.cross_port_leakage_m3_per_s_pa = 0.0;
        p.lines.external_leakage_m3_per_s_pa = 0.0;
        p.friction.static_friction_n = 0.0;
        p.friction.coulomb_friction_n = 0.0;
        p.valves.shuttle_on_resistance_pa_s_per_m3 = 1e30;
        p.valves.check_valve_cracking_pressure_pa = 0.9e6; // check valves stay shut
        let air = with_entrained_air(p);
        let plant = Plant::new(air, x);
        let s = plant.state();
        let (va, vb) = p.chamber_volumes_m3(x);
        let (a1, a2) = (p.cylinder.piston_area_m2(), p.cylinder.annulus_area_m2());
        let k_free = p.fluid.bulk_modulus_pa * (a1 * a1 / va + a2 * a2 / vb);
        let k_air = plant.bulk_modulus_pa(s.pressure_a_pa) * a1 * a1 / va
            + plant.bulk_modulus_pa(s.pressure_b_pa) * a2 * a2 / vb;
        let expected = (k_air / k_free).sqrt();
        let (f_free, f_air) = (ringing_frequency_hz(p, x), ringing_frequency_hz(air, x));
        assert!(expected < 0.92, "the air matters at low pressure: {expected}");
        assert!(
            (f_air / f_free / expected - 1.0).abs() < 0.01,
            "at {x} m: {f_air:.2} Hz with air, {f_free:.2} Hz without: ratio {:.4}, expected {expected:.4}",
            f_air / f_free
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Direction-dependent friction (the tilting cart, Fig. 7.24)

/// One open-loop cycle at 0.5 ms steps: extend at +800 mA for 1.5 s, hold at 0 mA for 0.5 s,
/// retract at −800 mA for 1.5 s. Returns the states after every step.
fn extend_hold_retract(p: PlantParams) -> (Vec<PlantState>, Vec<f64>) {
    let mut plant = Plant::new(p, 0.1);
    let (mut states, mut friction_j) = (Vec::new(), Vec::new());
    for (current, steps) in [(800.0, 3000), (0.0, 1000), (-800.0, 3000)] {
        for _ in 0..steps {
            plant.advance(&pump(current), 5e-4);
            states.push(*plant.state());
            friction_j.push(plant.energy().friction_loss_j);
        }
    }
    (states, friction_j)
}

#[test]
fn retraction_friction_scale_changes_the_retraction_only() {
    // Fig. 7.24: the cart tilts when the cylinder reverses, so retraction sees more friction than
    // extension. `retraction_scale` multiplies F_s and F_c while v < 0 (1 and 2 here). Empty platform (15 kg,
    // below the 53.4 kg critical mass): at rest line B carries the load and the cross-port
    // leakage B → A lets the rod creep *up*, so v ≥ 0 from the start and the extension never
    // touches the scaled branch.
    let mut base = testbed(0.0);
    base.friction.retraction_scale = 1.0;
    let mut tilted = base;
    tilted.friction.retraction_scale = 2.0;
    let (s1, e1) = extend_hold_retract(base);
    let (s2, e2) = extend_hold_retract(tilted);

    // Extension unchanged: bitwise equal until the rod first moves down.
    let first_down = s1.iter().position(|s| s.velocity_m_per_s < 0.0).unwrap();
    assert!(
        first_down >= 3000,
        "the extension phase runs at v ≥ 0: first v < 0 at step {first_down}"
    );
    assert!(
        s1[first_down - 1].position_m > 0.3,
        "it extended: {}",
        s1[first_down - 1].position_m
    );
    assert_eq!(
        s1[..first_down],
        s2[..first_down],
        "extension trajectories bitwise equal"
    );
    assert_eq!(
        e1[..first_down],
        e2[..first_down],
        "extension friction losses bitwise equal"
    );

    // Retraction, sliding at ≈ 0.2 m/s (well past the 10 mm/s Stribeck velocity): the pump sets
    // the speed, so line B must push the extra Coulomb force, A2·Δp_b − A1·Δp_a = (2 − 1)·F_c.
    let f_c = base.friction.coulomb_friction_n;
    let (a1, a2) = (base.cylinder.piston_area_m2(), base.cylinder.annulus_area_m2());
    let mid = 4000 + 1500;
    assert!(s1[mid].velocity_m_per_s < -0.1, "sliding: {}", s1[mid].velocity_m_per_s);
    let extra_force =
        a2 * (s2[mid].pressure_b_pa - s1[mid].pressure_b_pa) - a1 * (s2[mid].pressure_a_pa - s1[mid].pressure_a_pa);
    assert!(
        (extra_force / f_c - 1.0).abs() < 0.05,
        "{extra_force:.1} N vs F_c = {f_c} N"
    );

    // The friction energy of the retraction is the Coulomb work scale·F_c·|Δx| plus the viscous
    // b·∫v² dt (the Stribeck peak at breakaway adds little): with scale 2 the rod dissipates
    // the Coulomb work once more over a (slightly shorter, below) stroke.
    let start = 4000;
    let end = s1.len() - 1;
    let stroke = |s: &[PlantState]| s[start - 1].position_m - s[end].position_m;
    let retraction = |s: &[PlantState], e: &[f64], scale: f64| {
        let viscous_j: f64 = s[start..=end]
            .iter()
            .map(|s| base.friction.viscous_friction_n_s_per_m * s.velocity_m_per_s * s.velocity_m_per_s * 5e-4)
            .sum();
        (e[end] - e[start - 1], scale * f_c * stroke(s) + viscous_j)
    };
    let (w1, model1) = retraction(&s1, &e1, 1.0);
    let (w2, model2) = retraction(&s2, &e2, 2.0);
    let extra_coulomb_j = f_c * stroke(&s2);
    assert!(
        w2 - w1 > 0.8 * extra_coulomb_j,
        "more friction loss: {w2:.1} J vs {w1:.1} J, the extra Coulomb work {extra_coulomb_j:.1} J"
    );
    for (scale, w, model) in [(1.0, w1, model1), (2.0, w2, model2)] {
        assert!(
            (w / model - 1.0).abs() < 0.02,
            "scale {scale}: friction loss {w:.2} J vs scale·F_c·|Δx| + b·∫v² = {model:.2} J"
        );
    }

    // The same command moves the rod less: the extra Δp_b = F_c/A2 ≈ 0.39 MPa leaks across the
    // pump (C_ip·Δp_b over the 1.5 s, ≈ 8.8 mm of rod travel) and compresses line B
    // (V_b·Δp_b/β, ≈ 1 mm).
    let shortfall = stroke(&s1) - stroke(&s2);
    let dp_b = f_c / a2;
    let (_, vb) = base.chamber_volumes_m3(s1[mid].position_m);
    let estimate =
        (base.pump.cross_port_leakage_m3_per_s_pa * dp_b * 1.5 + vb * dp_b / base.fluid.bulk_modulus_pa) / a2;
    assert!(
        shortfall > 0.75 * estimate && shortfall < 1.25 * estimate,
        "moves {:.2} mm less, leakage + compression estimate {:.2} mm",
        shortfall * 1e3,
        estimate * 1e3
    );
}

// ---------------------------------------------------------------------------------------------
// External force pulses (DESIGN §2.2: F_ext(t), positive pushes the rod in)

/// Runs the `extend-retract` episode with 102 kg added, the pump at zero (holding), sampled at
/// 1 kHz (to average the hydraulic ringing the pulse excites), with `pulses`. Returns the env
/// and p_a, p_b, x after every period.
fn hold_with_pulses(pulses: Vec<ForcePulse>) -> (Env, Vec<[f64; 3]>) {
    let mut episode = Scenario::builtin("extend-retract").unwrap().sample(1).unwrap();
    episode.params.load.added_mass_kg = 102.0;
    // No Stribeck/Coulomb friction: with the preset's regularized 550 N breakaway the seal would
    // carry part of a 500 N pulse and p_a would creep towards the balance with a time constant
    // (F_s/v_eps)/(β·A1²/V_a) ≈ 1 s, longer than the pulse.
    episode.params.friction.static_friction_n = 0.0;
    episode.params.friction.coulomb_friction_n = 0.0;
    episode.control_rate_hz = 1000.0;
    episode.duration_s = 2.0;
    episode.force_pulses = pulses;
    let mut env = Env::new(episode);
    let mut samples = Vec::new();
    for _ in 0..env.periods() {
        let s = env.step(&Command::default()).unwrap().state;
        samples.push([s.pressure_a_pa, s.pressure_b_pa, s.position_m]);
    }
    (env, samples)
}

fn mean(samples: &[[f64; 3]], k: usize) -> f64 {
    samples.iter().map(|s| s[k]).sum::<f64>() / samples.len() as f64
}

#[test]
fn downward_force_pulse_raises_the_holding_pressure_by_force_over_piston_area() {
    // Holding 117 kg total (above the critical mass): line A carries the load, line B sits at
    // charge through the shuttle. A 500 N push for 0.5 s must be taken by line A alone, so by
    // the force balance of Eq. 4.1 p_a rises by F/A1 = 500 N / 1.1401e-3 m² = 438.6 kPa while
    // p_b stays at P0.
    let force_n = 500.0;
    let pulse = ForcePulse {
        start_s: 1.0,
        duration_s: 0.5,
        force_n,
    };
    let (env, s) = hold_with_pulses(vec![pulse]);
    let p = env.episode().params;
    let before = &s[750..1000]; // 0.75–1.0 s
    let during = &s[1250..1500]; // second half of the pulse, after the first ringing
    let rise = mean(during, 0) - mean(before, 0);
    let expected = force_n / p.cylinder.piston_area_m2();
    assert!(
        (rise / expected - 1.0).abs() < 0.05,
        "p_a rose {rise:.0} Pa, F/A1 = {expected:.0} Pa"
    );
    let charge = p.valves.charge_pressure_pa;
    assert!(
        (mean(during, 1) / charge - 1.0).abs() < 0.02,
        "p_b at charge: {}",
        mean(during, 1)
    );

    // The rod sinks while the force pushes (the oil in line A compresses by V_a·Δp/β, and the
    // load leaks down across the pump): the force does work on the rod, ∫F·v dt = F·Δx < 0.
    let work = env.plant().energy().external_work_j;
    let sink = s[1499][2] - s[999][2];
    assert!(sink < -0.5e-3, "sinks under the pulse: {sink} m");
    assert!(
        (work / (force_n * sink) - 1.0).abs() < 0.02,
        "external work {work:.3} J vs F·Δx = {:.3} J",
        force_n * sink
    );
    let e = env.plant().energy();
    assert!(e.balance_residual_j().abs() < 0.01 * e.throughput_j(), "{e:?}");
}

#[test]
fn without_force_pulses_there_is_no_external_work_and_no_pressure_rise() {
    let (env, s) = hold_with_pulses(Vec::new());
    assert_eq!(env.plant().energy().external_work_j, 0.0);
    let drift = mean(&s[1250..1500], 0) - mean(&s[750..1000], 0);
    assert!(drift.abs() < 0.02 * 438.6e3, "p_a holds: drift {drift:.0} Pa");
}

// ---------------------------------------------------------------------------------------------
// Pump flow ripple (DESIGN §2.2: Q_geo·(1 + r·sin(z·θ)))

/// Amplitude of the `frequency_hz` component of `signal` sampled every `dt_s`, after removing
/// the least-squares line (the slow pressure trend of the moving rod).
fn amplitude_at(signal: &[f64], dt_s: f64, frequency_hz: f64) -> f64 {
    let n = signal.len() as f64;
    let t_mean = (n - 1.0) / 2.0;
    let y_mean = signal.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (i, y) in signal.iter().enumerate() {
        sxy += (i as f64 - t_mean) * (y - y_mean);
        sxx += (i as f64 - t_mean) * (i as f64 - t_mean);
    }
    let slope = sxy / sxx;
    let (mut c, mut s) = (0.0, 0.0);
    for (i, y) in signal.iter().enumerate() {
        let detrended = y - y_mean - slope * (i as f64 - t_mean);
        let phase = TAU * frequency_hz * i as f64 * dt_s;
        c += detrended * phase.cos();
        s += detrended * phase.sin();
    }
    2.0 * (c * c + s * s).sqrt() / n
}

/// Extends 76.2 kg total at 1140 mA (δ → 0.5) for 0.6 s at 50 Hz, then samples p_a every
/// 0.1 ms for 0.2 s (exactly 30 ripple periods of 150 Hz). Returns the amplitudes at 140, 150
/// and 160 Hz and the ripple amplitude the line A capacitance predicts.
fn ripple_probe(ripple: f64, integrator: Integrator) -> ([f64; 3], f64) {
    let mut p = testbed(61.2);
    p.pump.flow_ripple_fraction = ripple;
    p.pump.piston_count = 9.0;
    p.pump.shaft_speed_rpm = 1000.0;
    let mut plant = Plant::new(p, 0.05);
    plant.set_integrator(integrator);
    for _ in 0..30 {
        plant.advance(&pump(1140.0), 0.02);
    }
    let dt = 1e-4;
    let (mut pa, mut delta, mut x) = (Vec::new(), 0.0, 0.0);
    for _ in 0..2000 {
        plant.advance(&pump(1140.0), dt);
        let s = plant.state();
        pa.push(s.pressure_a_pa);
        delta += s.displacement_fraction / 2000.0;
        x += s.position_m / 2000.0;
    }
    // At 150 Hz, far above the ≈ 18 Hz hydraulic mode, the piston barely follows the ripple and
    // line A (the high line: shuttle, check and relief valves shut) acts as the capacitance
    // V_a/β: |Δp_a| = r·Q̄/(ω·V_a/β), Q̄ = D·δ̄·n/60.
    let q_mean = p.pump.max_displacement_m3_per_rev * delta * p.pump.shaft_speed_rpm / 60.0;
    let (va, _) = p.chamber_volumes_m3(x);
    let predicted = 0.05 * q_mean * p.fluid.bulk_modulus_pa / (TAU * 150.0 * va);
    let amplitudes = [140.0, 150.0, 160.0].map(|f| amplitude_at(&pa, dt, f));
    (amplitudes, predicted)
}

fn check_ripple(integrator: Integrator) {
    // 9 pistons at 1000 rpm: the ripple frequency is z·n/60 = 9·1000/60 = 150 Hz. With r = 0.05
    // at δ ≈ 0.48 (Q̄ ≈ 3.6e-4 m³/s) the capacitance predicts ≈ 10 kPa at 150 Hz in p_a.
    let (with, predicted) = ripple_probe(0.05, integrator);
    let (without, _) = ripple_probe(0.0, integrator);
    assert!(
        (with[1] / predicted - 1.0).abs() < 0.10,
        "{integrator:?}: 150 Hz amplitude {:.0} Pa with 5% ripple, predicted {predicted:.0} Pa \
         (without ripple {:.0} Pa)",
        with[1],
        without[1]
    );
    assert!(
        with[1] > 10.0 * with[0].max(with[2]),
        "{integrator:?}: a line at 150 Hz: {with:?} Pa at 140/150/160 Hz"
    );
    assert!(
        without[1] < 0.05 * predicted,
        "{integrator:?}: no ripple when it is off: {without:?} Pa at 140/150/160 Hz"
    );
}

#[test]
fn pump_flow_ripple_shows_in_the_line_pressure_at_150_hz() {
    check_ripple(Integrator::default());
}

#[test]
fn pump_flow_ripple_shows_in_the_line_pressure_at_150_hz_with_the_rk4_reference() {
    check_ripple(Integrator::Rk4 { max_substep_s: 1e-4 });
}
