//! True stiction of the friction law (DESIGN §2.2): a stuck rod holds any force below
//! breakaway without drift, breaks away at F_s, drifts only with the leakage, and stick-slips
//! where the Stribeck curve falls. Each behaviour on the default integrator and, where it is
//! cheap enough, on the RK4 reference, which locates the stick–slip switches inside its steps.

#[allow(dead_code)] // the ringing helper serves the physics tests
mod common;
use common::{pump, testbed};

use valveless_env::params::{FrictionModel, PlantParams};
use valveless_env::plant::{Command, Integrator, Plant};

const REFERENCE: Integrator = Integrator::Rk4 { max_substep_s: 1e-5 };

fn plant(p: PlantParams, position_m: f64, integrator: Integrator) -> Plant {
    let mut plant = Plant::new(p, position_m);
    plant.set_integrator(integrator);
    plant
}

/// Rod displacement over `seconds` at zero command from rest at 0.25 m [m].
fn drift_at_zero_command(p: PlantParams, integrator: Integrator, seconds: f64) -> f64 {
    let mut plant = plant(p, 0.25, integrator);
    for _ in 0..(seconds / 0.02).round() as usize {
        plant.advance(&Command::default(), 0.02);
    }
    plant.state().position_m - 0.25
}

#[test]
fn empty_platform_holds_still_at_zero_command_for_a_minute() {
    // The cross-port leakage drains the loaded rod side to charge pressure; then both lines sit
    // at charge and push up with (A1 − A2)·P0 − m·g ≈ 377 N, below F_s = 550 N.
    let p = testbed(0.0);
    let net = (p.cylinder.piston_area_m2() - p.cylinder.annulus_area_m2()) * p.valves.charge_pressure_pa
        - p.load.moving_mass_kg() * p.load.gravity_m_per_s2;
    assert!(net > 300.0 && net < p.friction.static_friction_n, "{net} N");
    for integrator in [Integrator::default(), REFERENCE] {
        let drift = drift_at_zero_command(p, integrator, 60.0);
        println!("{integrator:?}: {:.6} mm in 60 s", drift * 1e3);
        assert!(drift.abs() < 0.05e-3, "{integrator:?}: drifted {drift} m");
    }
    // The regularized law cannot hold the force: the platform creeps up at the speed where
    // tanh(v/v_eps)·F_s gives the net force (≈ 0.76 mm/s).
    let mut smooth = p;
    smooth.friction.model = FrictionModel::Regularized;
    let creep = drift_at_zero_command(smooth, Integrator::default(), 20.0);
    println!("regularized: {:.2} mm in 20 s", creep * 1e3);
    assert!(creep > 5e-3, "the regularized law creeps: {creep} m");
}

/// The external force [N] at which the rod first moves under a force ramp of `rate` N/s from
/// rest (leakage off, so that the stuck rod's line pressures stay put and the seal carries the
/// ramp alone).
fn breakaway_force(p: PlantParams, integrator: Integrator, rate_n_per_s: f64) -> f64 {
    let mut p = p;
    p.pump.cross_port_leakage_m3_per_s_pa = 0.0;
    p.lines.external_leakage_m3_per_s_pa = 0.0;
    let mut plant = plant(p, 0.25, integrator);
    let dt = 0.002;
    for k in 1..=20_000 {
        let force = rate_n_per_s * k as f64 * dt;
        plant.set_external_force_n(force);
        plant.advance(&Command::default(), dt);
        if plant.state().position_m != 0.25 {
            return force;
        }
    }
    panic!("the rod never broke away");
}

#[test]
fn a_slowly_rising_force_breaks_the_rod_away_at_the_static_friction() {
    // Tilted (Fig. 7.24): breakaway inwards at 1.5·F_s, outwards at F_s.
    let mut p = testbed(20.4);
    p.friction.retraction_scale = 1.5;
    let f_s = p.friction.static_friction_n;
    for integrator in [Integrator::default(), REFERENCE] {
        let inwards = breakaway_force(p, integrator, 100.0);
        let outwards = -breakaway_force(p, integrator, -100.0);
        println!("{integrator:?}: breakaway at {inwards:.1} N in, {outwards:.1} N out");
        assert!(
            (inwards / (1.5 * f_s) - 1.0).abs() < 0.02,
            "{integrator:?}: {inwards} N"
        );
        assert!((outwards / f_s - 1.0).abs() < 0.02, "{integrator:?}: {outwards} N");
    }
}

#[test]
fn a_held_heavy_load_sinks_only_as_fast_as_the_leakage_lets_it() {
    // 142.8 kg added at zero command: line A carries the load and leaks to line B (cross-port)
    // and to the case drain; the volume lost is what the piston gives up, so on average
    // A1·ẋ = −(C_ip·(p_a − p_b) + C_ext·p_a). The rod sinks by stick-slip.
    let p = testbed(142.8);
    let mut plant = plant(p, 0.45, Integrator::default());
    let dt = 0.02;
    for _ in 0..50 {
        plant.advance(&pump(0.0), dt);
    }
    let (x0, mut leaked, periods) = (plant.state().position_m, 0.0, 1000);
    for _ in 0..periods {
        let s = *plant.state();
        let before = p.pump.cross_port_leakage_m3_per_s_pa * (s.pressure_a_pa - s.pressure_b_pa)
            + p.lines.external_leakage_m3_per_s_pa * s.pressure_a_pa;
        plant.advance(&pump(0.0), dt);
        let s = *plant.state();
        let after = p.pump.cross_port_leakage_m3_per_s_pa * (s.pressure_a_pa - s.pressure_b_pa)
            + p.lines.external_leakage_m3_per_s_pa * s.pressure_a_pa;
        leaked += 0.5 * (before + after) * dt;
    }
    let sunk = x0 - plant.state().position_m;
    let expected = leaked / p.cylinder.piston_area_m2();
    println!(
        "sank {:.3} mm in 20 s, leakage over A1 {:.3} mm",
        sunk * 1e3,
        expected * 1e3
    );
    assert!(expected > 0.1e-3, "the line leaks: {expected} m");
    assert!(plant.event_counts().end_stop == 0, "it stayed off the end stop");
    assert!((sunk / expected - 1.0).abs() < 0.05, "{sunk} m against {expected} m");

    // Without leakage the held load does not move at all.
    let mut tight = p;
    tight.pump.cross_port_leakage_m3_per_s_pa = 0.0;
    tight.lines.external_leakage_m3_per_s_pa = 0.0;
    let mut plant = Plant::new(tight, 0.3);
    for _ in 0..1000 {
        plant.advance(&pump(0.0), dt);
    }
    assert_eq!(plant.state().position_m, 0.3);
}

/// Statistics of the velocity sampled at 2 kHz while the pump pushes a steady flow for a rod
/// speed of `speed_m_per_s`, after 2 s of start-up: (fraction of samples at rest, standard
/// deviation / mean of the velocity, energy residual / throughput). Without leakage, so that
/// the pump flow alone sets the mean speed.
fn steady_drive(speed_m_per_s: f64) -> (f64, f64, f64) {
    let mut p = testbed(20.4);
    p.pump.cross_port_leakage_m3_per_s_pa = 0.0;
    p.lines.external_leakage_m3_per_s_pa = 0.0;
    // Q = D_max·δ·n/60 = A1·v, and δ = (i − i_a)/(i_b − i_a) above the dead zone.
    let full_flow = p.pump.max_displacement_m3_per_rev * p.pump.shaft_speed_rpm / 60.0;
    let delta = speed_m_per_s * p.cylinder.piston_area_m2() / full_flow;
    let current = p.pump.dead_zone_start_ma + delta * (p.pump.full_displacement_current_ma - p.pump.dead_zone_start_ma);
    let mut plant = Plant::new(p, 0.1);
    let dt = 5e-4;
    let mut v = Vec::new();
    for k in 0..12_000 {
        plant.advance(&pump(current), dt);
        if k >= 4000 {
            v.push(plant.state().velocity_m_per_s);
        }
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    let at_rest = v.iter().filter(|&&x| x == 0.0).count() as f64 / n;
    let e = plant.energy();
    (at_rest, sd / mean, e.balance_residual_j().abs() / e.throughput_j())
}

#[test]
fn the_rod_stick_slips_below_the_stribeck_velocity_and_slides_smoothly_above() {
    let v_str = testbed(0.0).friction.stribeck_velocity_m_per_s;
    let (slow_rest, slow_variation, slow_residual) = steady_drive(0.3 * v_str);
    let (fast_rest, fast_variation, fast_residual) = steady_drive(5.0 * v_str);
    println!(
        "at 0.3·v_str: {:.0}% at rest, variation {slow_variation:.2}, energy residual {:.3}%; \
         at 5·v_str: {:.0}% at rest, variation {fast_variation:.3}, energy residual {:.3}%",
        slow_rest * 100.0,
        slow_residual * 100.0,
        fast_rest * 100.0,
        fast_residual * 100.0
    );
    assert!(slow_rest > 0.2 && slow_variation > 0.5, "stick-slip at low speed");
    assert!(fast_rest == 0.0 && fast_variation < 0.1, "smooth sliding at speed");
    assert!(
        slow_residual < 0.01 && fast_residual < 0.01,
        "energy balance: {slow_residual}, {fast_residual}"
    );
}
