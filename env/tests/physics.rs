//! Physical behaviours of the plant, each checked against the equation or experiment it comes
//! from. Open-loop: the pump and valves are driven directly.

mod common;
use common::{pump, ringing_frequency_hz, testbed};

use valveless_env::plant::{Command, Plant};

#[test]
fn critical_mass_is_53_4_kg_total_from_the_testbed_geometry() {
    let p = testbed(0.0);
    // m_c = (1 − α)·A1·P0/g (Eq. 4.2) with A1 = π/4·(1.5 in)², α = A2/A1, P0 = 150 psi.
    assert!((p.cylinder.piston_area_m2() - 1.1401e-3).abs() < 1e-7);
    assert!((p.cylinder.annulus_area_m2() - 6.3338e-4).abs() < 1e-8);
    assert!((p.critical_mass_kg() - 53.4).abs() < 0.1, "{}", p.critical_mass_kg());
}

#[test]
fn small_signal_frequency_matches_the_trapped_volume_stiffness() {
    // √(β·(A1²/V_a + A2²/V_b)/m)/2π with both lines trapped: shuttle, check valves and leakage
    // closed, no friction.
    for (added, x) in [(0.0, 0.05), (61.2, 0.25), (142.8, 0.45)] {
        let mut p = testbed(added);
        p.pump.cross_port_leakage_m3_per_s_pa = 0.0;
        p.lines.external_leakage_m3_per_s_pa = 0.0;
        p.friction.static_friction_n = 0.0;
        p.friction.coulomb_friction_n = 0.0;
        p.valves.shuttle_on_resistance_pa_s_per_m3 = 1e30;
        p.valves.check_valve_cracking_pressure_pa = 0.9e6; // check valves stay shut
        let expected = p.hydraulic_natural_frequency_hz(x);
        let measured = ringing_frequency_hz(p, x);
        assert!((10.0..=45.0).contains(&expected), "{expected}"); // about 12–42 Hz on the testbed
        assert!(
            (measured / expected - 1.0).abs() < 0.10,
            "{added} kg at {x} m: {measured:.1} Hz vs {expected:.1} Hz"
        );
    }
}

#[test]
fn static_holding_pressure_matches_the_force_balance() {
    // Start with both lines at charge pressure: the load sinks until A1·p_a − A2·p_b = m·g.
    let mut p = testbed(102.0);
    p.friction.static_friction_n = 0.0;
    p.friction.coulomb_friction_n = 0.0;
    let mut plant = Plant::new(p, 0.25);
    let mut s = *plant.state();
    s.pressure_a_pa = p.valves.charge_pressure_pa;
    s.pressure_b_pa = p.valves.charge_pressure_pa;
    plant.set_state(s);
    for _ in 0..200 {
        plant.advance(&Command::default(), 0.02);
    }
    let s = plant.state();
    let weight = p.load.moving_mass_kg() * p.load.gravity_m_per_s2;
    let hydraulic = p.cylinder.piston_area_m2() * s.pressure_a_pa - p.cylinder.annulus_area_m2() * s.pressure_b_pa;
    assert!((hydraulic / weight - 1.0).abs() < 0.01, "{hydraulic} N vs {weight} N");
    assert!(
        (s.pressure_b_pa / p.valves.charge_pressure_pa - 1.0).abs() < 0.05,
        "rod side at charge"
    );
}

#[test]
fn trapped_volumes_hold_position_without_leakage_and_sink_with_it() {
    let drift = |leakage: f64| {
        let mut p = testbed(142.8);
        p.pump.cross_port_leakage_m3_per_s_pa = leakage;
        p.lines.external_leakage_m3_per_s_pa = 0.0;
        p.friction.static_friction_n = 0.0;
        p.friction.coulomb_friction_n = 0.0;
        let mut plant = Plant::new(p, 0.3);
        for _ in 0..500 {
            plant.advance(&pump(0.0), 0.02);
        }
        0.3 - plant.state().position_m
    };
    assert!(drift(0.0).abs() < 1e-6, "holds: {} m", drift(0.0));
    // With the Table 3.1 leakage (9.5e-12 m³/(s·Pa)) across Δp ≈ 1.9 MPa the load sinks at
    // ≈ C·Δp/A1 ≈ 16 µm/s: 0.16 mm in 10 s.
    assert!(drift(9.5e-12) > 1e-4, "sinks: {} m", drift(9.5e-12));
}

#[test]
fn check_valve_keeps_the_suction_line_within_its_make_up_drop() {
    // Full extension of the empty platform: the pump draws line B below charge pressure and the
    // check valve 3b makes up the difference (cool oil, Fig. 4.3).
    let p = testbed(0.0);
    let mut plant = Plant::new(p, 0.05);
    let mut min_pb = f64::INFINITY;
    for _ in 0..20 {
        plant.advance(&pump(1650.0), 0.02);
        let s = plant.state();
        if s.position_m > 0.4 {
            break;
        }
        let q_pump = p.pump.max_displacement_m3_per_rev * s.displacement_fraction * p.pump.shaft_speed_rpm / 60.0;
        let make_up = (q_pump - p.cylinder.annulus_area_m2() * s.velocity_m_per_s).max(0.0);
        let floor = p.valves.charge_pressure_pa
            - p.valves.check_valve_cracking_pressure_pa
            - make_up / p.valves.check_valve_conductance_m3_per_s_pa;
        min_pb = min_pb.min(s.pressure_b_pa);
        assert!(
            s.pressure_b_pa >= floor - 2e4,
            "p_b = {} below {floor}",
            s.pressure_b_pa
        );
    }
    assert!(
        min_pb < p.valves.charge_pressure_pa - p.valves.check_valve_cracking_pressure_pa,
        "make-up flowed: min p_b {min_pb}"
    );
}

#[test]
fn relief_valve_caps_the_pressure_at_its_setting_plus_flow_rise() {
    // Drive into the upper end stop at full displacement: line A rises to the relief setting
    // plus Q/G_rv, where Q is the whole pump flow.
    let p = testbed(20.4);
    let mut plant = Plant::new(p, 0.45);
    let mut max_pa: f64 = 0.0;
    let mut relief_periods = 0;
    for _ in 0..150 {
        let summary = plant.advance(&pump(1800.0), 0.02);
        max_pa = max_pa.max(summary.pressure_a_range_pa[1]);
        relief_periods += u32::from(summary.events.relief);
    }
    let q_max = p.pump.max_displacement_m3_per_rev * p.pump.shaft_speed_rpm / 60.0;
    let cap = p.valves.relief_pressure_pa + q_max / p.valves.relief_conductance_m3_per_s_pa;
    assert!(max_pa > p.valves.relief_pressure_pa, "relief reached: {max_pa}");
    assert!(max_pa <= cap * 1.01, "{max_pa} Pa above {cap} Pa");
    assert!(relief_periods > 50 && plant.event_counts().relief == relief_periods);
    assert!(plant.event_counts().end_stop > 0, "end stop is a safety event");
}

#[test]
fn lowering_a_heavy_load_regenerates_energy() {
    // 142.8 kg added: retracting, the load drives the pump as a motor (Fig. 4.6, Fig. 5.16).
    let p = testbed(142.8);
    let mut plant = Plant::new(p, 0.45);
    for _ in 0..40 {
        plant.advance(&pump(-1100.0), 0.02);
    }
    let e = plant.energy();
    assert!(plant.state().position_m < 0.3, "it retracted");
    assert!(e.pump_regenerated_j > 100.0, "regenerated {} J", e.pump_regenerated_j);
    assert!(
        e.pump_regenerated_j > 10.0 * e.pump_delivered_j,
        "motoring, not pumping: {e:?}"
    );
}

#[test]
fn energy_balance_closes_within_one_percent() {
    for (added, current) in [(0.0, 1400.0), (61.2, -1200.0), (142.8, 1650.0)] {
        let p = testbed(added);
        let mut plant = Plant::new(p, 0.25);
        for k in 0..300 {
            let i = if (k / 50) % 2 == 0 { current } else { -current };
            plant.advance(
                &Command {
                    pump_current_ma: i,
                    valve_a: 0.5,
                    valve_b: 0.2,
                },
                0.02,
            );
        }
        let e = plant.energy();
        let residual = e.balance_residual_j();
        assert!(e.throughput_j() > 100.0);
        assert!(
            residual.abs() < 0.01 * e.throughput_j(),
            "{added} kg: residual {residual} J of {} J",
            e.throughput_j()
        );
    }
}

/// Damping ratio of the velocity ringing after a small kick with the pump at zero, from the
/// logarithmic decrement of the swings between successive velocity extremes (so that a steady
/// creep under the leakage does not count), sampled at 10 kHz [-].
fn ringing_damping_ratio(p: valveless_env::params::PlantParams, position_m: f64) -> f64 {
    let mut plant = Plant::new(p, position_m);
    let mut state = *plant.state();
    state.velocity_m_per_s = 1e-2;
    plant.set_state(state);
    let (mut extremes, mut last, mut rising) = (Vec::new(), 1e-2, false);
    for _ in 0..10_000 {
        plant.advance(&pump(0.0), 1e-4);
        let v = plant.state().velocity_m_per_s;
        if (v > last) != rising {
            extremes.push(last);
        }
        rising = v > last;
        last = v;
    }
    let swings: Vec<f64> = extremes.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
    assert!(swings.len() >= 8, "it rings: {swings:?}");
    // A swing is half a period: the amplitude falls by e^(−ζω·T/2) from one to the next.
    let decrement = 2.0 * (swings[1] / swings[7]).ln() / 6.0;
    decrement / (4.0 * std::f64::consts::PI.powi(2) + decrement * decrement).sqrt()
}

#[test]
fn hydraulic_mode_damping_matches_eq_4_14_over_the_load_range() {
    // Eq. 4.14: m·s² + (b + α²A²R_on + m·C/ε)·s + (C·(b + α²A²R_on) + A²)/ε = 0, for the line
    // that carries the load (ε = V/β, piston area A) against the other line held at charge
    // through the open shuttle (R_on, area α·A) and the leakage C = C_ip + C_ext; so
    // ζ = (b + (αA)²·R_on + m·C/ε)/(2·√(m·A²/ε)). The viscous b alone would leave one or two
    // percent; the leakage (Eq. 4.15) and the shuttle give the rest. Away from the critical
    // mass, where the shuttle is fully open.
    for added in [0.0, 81.6, 142.8] {
        let mut p = testbed(added);
        p.friction.static_friction_n = 0.0;
        p.friction.coulomb_friction_n = 0.0;
        let x = 0.25;
        let (va, vb) = p.chamber_volumes_m3(x);
        let (a1, a2) = (p.cylinder.piston_area_m2(), p.cylinder.annulus_area_m2());
        let m = p.load.moving_mass_kg();
        let cap_side_loaded = m > p.critical_mass_kg();
        let (volume, area, other_area) = if cap_side_loaded { (va, a1, a2) } else { (vb, a2, a1) };
        let eps = volume / p.fluid.bulk_modulus_pa;
        let c = p.pump.cross_port_leakage_m3_per_s_pa + p.lines.external_leakage_m3_per_s_pa;
        let b = p.friction.viscous_friction_n_s_per_m;
        let damping = b + other_area * other_area * p.valves.shuttle_on_resistance_pa_s_per_m3 + m * c / eps;
        let critical = 2.0 * (m * area * area / eps).sqrt();
        let (expected, viscous_only) = (damping / critical, b / critical);
        let measured = ringing_damping_ratio(p, x);
        println!(
            "{added} kg added: ζ = {:.1}% measured, {:.1}% Eq. 4.14, {:.2}% from b alone",
            measured * 100.0,
            expected * 100.0,
            viscous_only * 100.0
        );
        assert!(
            (measured / expected - 1.0).abs() < 0.1,
            "{added} kg: {measured} vs {expected}"
        );
    }
}
