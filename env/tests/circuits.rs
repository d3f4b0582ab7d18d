//! The circuits of thesis §4.2 as a preset choice (`valves.circuit`): each valve law on the
//! plant's flows, the two integrators agreeing on each circuit, and the preset checks.

#[allow(dead_code)] // the ringing helper serves the physics tests
mod common;
use common::{pump, testbed};

use valveless_env::config;
use valveless_env::params::{CircuitKind, PlantParams};
use valveless_env::plant::{Command, Integrator, Plant, PlantState};

const CIRCUITS: [CircuitKind; 4] = [
    CircuitKind::Shuttle,
    CircuitKind::PoIdeal,
    CircuitKind::PoCommon,
    CircuitKind::Hewett,
];

fn on(circuit: CircuitKind, added_mass_kg: f64) -> PlantParams {
    let mut p = testbed(added_mass_kg);
    p.valves.circuit = circuit;
    p
}

/// The flows to the charge line through the valves in the shuttle's place at (p_a, p_b), with
/// the spool where the pressures have pushed it.
fn charge_flows(p: PlantParams, pa: f64, pb: f64) -> [f64; 2] {
    let mut plant = Plant::new(p, 0.25);
    let mut s = PlantState {
        pressure_a_pa: pa,
        pressure_b_pa: pb,
        ..*plant.state()
    };
    s.shuttle_spool = if pa > pb { 1.0 } else { -1.0 };
    plant.set_state(s);
    plant.flows(&s).shuttle
}

#[test]
fn each_valve_law_opens_the_line_its_pilot_names() {
    let p0 = testbed(0.0).valves.charge_pressure_pa;
    let mpa = 1e6;
    // Ideal P.O. (Fig. 4.10): the valve piloted by line A opens line B once p_a > P01 (300 psi =
    // 2.07 MPa), whatever p_b is.
    let ideal = on(CircuitKind::PoIdeal, 0.0);
    let r = ideal.valves.po_on_resistance_pa_s_per_m3;
    let q = charge_flows(ideal, 3.0 * mpa, 1.5 * mpa);
    assert_eq!(q[0], 0.0, "line A stays blocked: p_b below P01");
    assert!((q[1] - (1.5 * mpa - p0) / r).abs() < 1e-12, "line B fully open: {q:?}");
    let q = charge_flows(ideal, 3.0 * mpa, 2.5 * mpa);
    assert!(q[0] > 0.0 && q[1] > 0.0, "I ∩ II: both lines open to charge: {q:?}");
    let q = charge_flows(ideal, 1.9 * mpa, 1.5 * mpa);
    assert_eq!(q, [0.0, 0.0], "III: both blocked");
    // Common P.O. (Fig. 4.11): line B opens while p_a − p_b/3 > P0.
    let common = on(CircuitKind::PoCommon, 0.0);
    let q = charge_flows(common, 3.0 * mpa, 1.5 * mpa);
    assert_eq!(q[0], 0.0, "p_b − p_a/3 = 0.5 MPa < P0");
    assert!(q[1] > 0.0, "p_a − p_b/3 = 2.5 MPa > P0");
    let q = charge_flows(common, 2.0 * mpa, 2.0 * mpa);
    assert!(q[0] > 0.0 && q[1] > 0.0, "I ∩ II at p_a = p_b = 2 MPa: {q:?}");
    let q = charge_flows(common, 1.3 * mpa, 1.2 * mpa);
    assert_eq!(q, [0.0, 0.0], "III near (P0, P0)");
    // Half way through the opening band the valve passes half its flow.
    let band = common.valves.po_full_opening_pressure_pa;
    let pb = 1.5 * mpa;
    let pa = p0 + pb / 3.0 + 0.5 * band;
    let q = charge_flows(common, pa, pb);
    assert!((q[1] / ((pb - p0) / r) - 0.5).abs() < 1e-9, "{q:?}");
    // Hewett (Fig. 2.5) and the shuttle: the lower line, through R_on; never both.
    for circuit in [CircuitKind::Shuttle, CircuitKind::Hewett] {
        let q = charge_flows(on(circuit, 0.0), 3.0 * mpa, 1.5 * mpa);
        assert!(q[0] == 0.0 && q[1] > 0.0, "{circuit:?}: {q:?}");
        let q = charge_flows(on(circuit, 0.0), 1.5 * mpa, 3.0 * mpa);
        assert!(q[0] > 0.0 && q[1] == 0.0, "{circuit:?}: {q:?}");
    }
}

#[test]
fn hewetts_valve_has_no_centre_and_stays_where_the_pilot_pushed_it() {
    // With the pressures equal the 3-position shuttle centres and blocks both lines; Hewett's
    // 2-position valve stays at the end it was pushed to and keeps that line open.
    for (circuit, stays_open) in [(CircuitKind::Shuttle, false), (CircuitKind::Hewett, true)] {
        let p = on(circuit, 0.0);
        let mut plant = Plant::new(p, 0.25);
        let p0 = p.valves.charge_pressure_pa;
        let start = PlantState {
            pressure_a_pa: 2e6,
            pressure_b_pa: 2e6,
            shuttle_spool: 1.0,
            ..*plant.state()
        };
        plant.set_state(start);
        // Hold the pressures by hand: only the spool moves.
        let mut s = start;
        for _ in 0..50 {
            plant.set_state(s);
            plant.advance(&Command::default(), 0.002);
            s.shuttle_spool = plant.state().shuttle_spool;
        }
        let q = plant.flows(&PlantState {
            pressure_a_pa: 2e6,
            pressure_b_pa: 2e6,
            ..s
        });
        assert_eq!(q.shuttle[0], 0.0, "{circuit:?}");
        let open = q.shuttle[1] > 0.9 * (2e6 - p0) / p.valves.shuttle_on_resistance_pa_s_per_m3;
        assert_eq!(open, stays_open, "{circuit:?}: spool {}, {q:?}", s.shuttle_spool);
    }
}

#[test]
fn circuits_without_flow_control_valves_ignore_their_commands() {
    for circuit in CIRCUITS {
        let mut plant = Plant::new(on(circuit, 61.2), 0.25);
        for _ in 0..25 {
            plant.advance(
                &Command {
                    pump_current_ma: 1000.0,
                    valve_a: 1.0,
                    valve_b: 1.0,
                },
                0.02,
            );
        }
        let s = plant.state();
        let opened = s.valve_opening_a > 0.9 && plant.energy().flow_control_loss_j > 0.0;
        assert_eq!(opened, circuit.has_flow_control_valves(), "{circuit:?}: {s:?}");
        if !circuit.has_flow_control_valves() {
            assert_eq!((s.valve_opening_a, s.valve_opening_b), (0.0, 0.0));
        }
    }
}

/// An extend–hold–retract run of `p` with `integrator`: the position every 20 ms, and the
/// oscillation index (mean over the periods of the larger within-period pressure range) and the
/// mean line pressures [Pa].
fn extend_retract(p: PlantParams, integrator: Integrator) -> (Vec<f64>, [f64; 3]) {
    let mut plant = Plant::new(p, 0.1);
    plant.set_integrator(integrator);
    let (mut positions, mut means) = (Vec::new(), [0.0; 3]);
    let periods = 150;
    for k in 0..periods {
        let current = match k {
            0..50 => 1200.0,
            50..75 => 0.0,
            _ => -1200.0,
        };
        let summary = plant.advance(&pump(current), 0.02);
        let s = plant.state();
        positions.push(s.position_m);
        let range = |r: [f64; 2]| r[1] - r[0];
        means[0] += range(summary.pressure_a_range_pa).max(range(summary.pressure_b_range_pa));
        means[1] += s.pressure_a_pa;
        means[2] += s.pressure_b_pa;
    }
    (positions, means.map(|m| m / periods as f64))
}

#[test]
fn both_integrators_agree_on_every_circuit() {
    // The semi-implicit scheme evaluates the P.O. pilots at the start of each substep; the
    // reference at 10 µs resolves them. Where the run stays calm the positions agree to 2 mm;
    // where the circuit falls into a pressure limit cycle (the P.O. circuits retracting, every
    // circuit near the critical mass) the two follow the cycle in different phases, and what
    // must agree is its size (the oscillation index to 20%) and the mean pressures (to 3%).
    for circuit in CIRCUITS {
        for added in [20.4, 61.2, 142.8] {
            let p = on(circuit, added);
            let (x, fast) = extend_retract(p, Integrator::default());
            let (x_ref, reference) = extend_retract(p, Integrator::Rk4 { max_substep_s: 1e-5 });
            let label = format!("{circuit:?} at {added} kg");
            let dx = x.iter().zip(&x_ref).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            let calm = reference[0] < 0.3e6;
            assert!(
                dx < if calm { 2e-3 } else { 20e-3 },
                "{label}: position differs by {dx} m"
            );
            assert!(
                (fast[0] / reference[0] - 1.0).abs() < 0.2,
                "{label}: oscillation index {} vs {} Pa",
                fast[0],
                reference[0]
            );
            for k in [1, 2] {
                assert!(
                    (fast[k] / reference[k] - 1.0).abs() < 0.03,
                    "{label}: mean pressure {} vs {} Pa",
                    fast[k],
                    reference[k]
                );
            }
        }
    }
}

#[test]
fn the_energy_balance_closes_on_every_circuit() {
    for circuit in CIRCUITS {
        for integrator in [Integrator::default(), Integrator::Rk4 { max_substep_s: 1e-5 }] {
            let mut plant = Plant::new(on(circuit, 142.8), 0.1);
            plant.set_integrator(integrator);
            for k in 0..150 {
                plant.advance(&pump(if k < 60 { 1200.0 } else { -1200.0 }), 0.02);
            }
            let e = plant.energy();
            assert!(e.charge_supplied_j >= 0.0 && e.charge_returned_j >= 0.0, "{e:?}");
            assert!(
                e.balance_residual_j().abs() < 5e-3 * e.throughput_j(),
                "{circuit:?} {integrator:?}: residual {} J of {} J",
                e.balance_residual_j(),
                e.throughput_j()
            );
        }
    }
}

#[test]
fn the_circuit_is_a_preset_choice_checked_like_any_other() {
    assert_eq!(config::preset("testbed").unwrap().valves.circuit, CircuitKind::Shuttle);
    let text = config::preset_text("testbed").unwrap();
    let line = text.lines().find(|l| l.starts_with("circuit =")).unwrap();
    let edited = text.replace(line, r#"circuit = { value = "po-common", source = "Fig. 4.9" }"#);
    let p = config::parse_preset(&edited, "edited.toml").unwrap();
    assert_eq!(p.valves.circuit, CircuitKind::PoCommon);
    let bad = text.replace(line, r#"circuit = { value = "po-commom", source = "Fig. 4.9" }"#);
    let message = config::parse_preset(&bad, "bad.toml").unwrap_err().to_string();
    for part in ["valves.circuit", "po-commom", "po-common", "hewett"] {
        assert!(message.contains(part), "{message}");
    }
}
