//! The claims of §4.2 on the simulated circuits (docs/circuits.md has the numbers): the P.O.
//! circuits have a region where both lines are blocked (III) and one where both are open to the
//! charge line (I ∩ II); the shuttle circuit has neither; the ideal P.O. circuit's reference
//! pressure cannot approach P0.

use valveless_bench::regions::{FigureReproduction, RegionRun, reproduce_figure, reproduce_figure_with};
use valveless_env::config;
use valveless_env::params::{CircuitKind, PlantParams};
use valveless_env::plant::{Command, Plant, PlantState, analytic_charge_ports};

fn share(run: &RegionRun, time_s: f64) -> f64 {
    time_s / run.regions.total_s()
}

fn run_at<'a>(r: &'a FigureReproduction, circuit: &str, added_mass_kg: f64) -> &'a RegionRun {
    r.runs
        .iter()
        .find(|run| run.circuit == circuit && run.added_mass_kg == added_mass_kg)
        .unwrap()
}

#[test]
fn the_shuttle_circuit_never_has_both_lines_open_or_blocked() {
    // Fig. 4.12: I and I' only, in the analytic regions of every run of the load sweep ...
    let r = reproduce_figure("fig-4.12", 1).unwrap();
    assert_eq!(r.runs.len(), 16);
    for run in &r.runs {
        let t = &run.regions;
        assert_eq!(
            (t.both_open_s, t.both_closed_s),
            (0.0, 0.0),
            "{} {} kg",
            run.circuit,
            run.added_mass_kg
        );
        assert!(t.total_s() > 9.9);
    }
    // ... and in the plant's valves sampled at 1 ms: never both open; the 3-position spool
    // blocks both lines only while it crosses its overlap, Hewett's 2-position valve never.
    for (circuit, most_closed) in [(CircuitKind::Shuttle, 0.01), (CircuitKind::Hewett, 0.0)] {
        for added in [0.0, 61.2, 142.8] {
            let (closed, open) = both_closed_and_open(circuit, added);
            assert_eq!(open, 0.0, "{circuit:?} {added} kg");
            assert!(closed <= most_closed, "{circuit:?} {added} kg: both closed {closed}");
        }
    }
    // The P.O. circuits block both lines for much of the same protocol.
    for circuit in [CircuitKind::PoIdeal, CircuitKind::PoCommon] {
        let (closed, _) = both_closed_and_open(circuit, 0.0);
        assert!(closed > 0.1, "{circuit:?}: both closed {closed}");
    }
}

/// Open loop at ±1200 mA (extend 2 s, hold 1 s, retract 3 s) sampled at 1 ms: the fractions of
/// samples with both lines blocked and with both open to charge.
fn both_closed_and_open(circuit: CircuitKind, added_mass_kg: f64) -> (f64, f64) {
    let mut p = config::preset("testbed").unwrap();
    p.valves.circuit = circuit;
    p.load.added_mass_kg = added_mass_kg;
    let mut plant = Plant::new(p, 0.1);
    let (mut closed, mut open) = (0, 0);
    let n = 6000;
    for k in 0..n {
        let current = match k {
            0..2000 => 1200.0,
            2000..3000 => 0.0,
            _ => -1200.0,
        };
        plant.advance(
            &Command {
                pump_current_ma: current,
                ..Command::default()
            },
            1e-3,
        );
        let o = plant.charge_openings(plant.state());
        closed += usize::from(o == [0.0, 0.0]);
        open += usize::from(o[0] > 0.0 && o[1] > 0.0);
    }
    (closed as f64 / n as f64, open as f64 / n as f64)
}

#[test]
fn po_circuits_oscillate_where_the_working_points_lie_in_region_iii() {
    // §4.2 (3) and (2): "in area III both ports are blocked. If the system's steady working
    // points happen to lie in this area, the system cannot be stable." With 20.4 kg and more
    // added the ideal P.O. circuit spends over 60% of the protocol in III and oscillates by the
    // benchmark's criteria at every load; the common one from 40.8 kg. On the shuttle circuit
    // the same protocol is calm at 0–40.8 and 122.4–142.8 kg (Table 5.2).
    let ideal = reproduce_figure("fig-4.10", 1).unwrap();
    let common = reproduce_figure("fig-4.11", 1).unwrap();
    let shuttle = reproduce_figure("fig-4.12", 1).unwrap();
    for added in [20.4, 40.8, 61.2, 81.6, 102.0, 122.4, 142.8] {
        let run = run_at(&ideal, "po-ideal", added);
        assert!(run.oscillation && !run.efficient, "po-ideal {added} kg: {run:?}");
        assert!(
            share(run, run.regions.both_closed_s) > 0.6,
            "po-ideal {added} kg: {:?}",
            run.regions
        );
    }
    for added in [40.8, 61.2, 81.6, 102.0, 122.4, 142.8] {
        let run = run_at(&common, "po-common", added);
        assert!(run.oscillation, "po-common {added} kg: {run:?}");
    }
    for added in [0.0, 20.4, 40.8, 122.4, 142.8] {
        let run = run_at(&shuttle, "shuttle", added);
        assert!(!run.oscillation && run.efficient, "shuttle {added} kg: {run:?}");
    }
}

/// A plant on `circuit` at rest at 0.25 m with both lines at the pressure that holds the load
/// when they are equal, A1·p − A2·p = m·g.
fn both_lines_equal(circuit: CircuitKind, added_mass_kg: f64) -> (Plant, PlantParams) {
    let mut p = config::preset("testbed").unwrap();
    p.valves.circuit = circuit;
    p.load.added_mass_kg = added_mass_kg;
    let pressure = p.load.moving_mass_kg() * p.load.gravity_m_per_s2
        / (p.cylinder.piston_area_m2() - p.cylinder.annulus_area_m2());
    let mut plant = Plant::new(p, 0.25);
    let s = PlantState {
        pressure_a_pa: pressure,
        pressure_b_pa: pressure,
        filtered_pressure_a_pa: pressure,
        filtered_pressure_b_pa: pressure,
        ..*plant.state()
    };
    plant.set_state(s);
    (plant, p)
}

#[test]
fn a_working_point_in_i_and_ii_connects_both_lines_to_charge() {
    // 102 kg added held by equal pressures: 2.26 MPa in both lines, above P01 = 2.07 MPa and
    // with p − p/3 = 1.51 MPa above P0: I ∩ II on both P.O. circuits. Both lines drain to the
    // charge line until the pressures reach the border of III (where both valves close and the
    // seal friction holds the rod, docs/circuits.md); the shuttle drains line B only and line A
    // stays the high line.
    for circuit in [CircuitKind::PoIdeal, CircuitKind::PoCommon, CircuitKind::Shuttle] {
        let (mut plant, p) = both_lines_equal(circuit, 102.0);
        let s = *plant.state();
        let start = s.pressure_a_pa;
        let q = plant.flows(&s).shuttle;
        let po = circuit != CircuitKind::Shuttle;
        assert_eq!(q[0] > 0.0 && q[1] > 0.0, po, "{circuit:?}: flows to charge {q:?}");
        assert_eq!(analytic_charge_ports(&p, start, start), [po, po], "{circuit:?}");
        for _ in 0..10 {
            plant.advance(&Command::default(), 0.02);
        }
        let s = plant.state();
        let p0 = p.valves.charge_pressure_pa;
        if po {
            assert!(
                s.pressure_a_pa < 0.95 * start && s.pressure_b_pa < 0.95 * start,
                "{circuit:?}: both lines drained: {s:?}"
            );
            assert_ne!(
                analytic_charge_ports(&p, s.pressure_a_pa, s.pressure_b_pa),
                [true, true]
            );
        } else {
            assert!(
                (s.pressure_b_pa - p0).abs() < 0.1 * p0,
                "{circuit:?}: line B at charge: {s:?}"
            );
            assert!(
                s.pressure_a_pa > s.pressure_b_pa,
                "{circuit:?}: line A stays the high line: {s:?}"
            );
        }
    }
}

#[test]
fn the_ideal_po_reference_pressure_towards_p0_opens_both_lines_to_charge() {
    // "Assume P01 = P0 (or P01 ≈ P0), I ∩ II then will cover most working regions". At
    // P01 = 2·P0 the protocol never enters I ∩ II; at 1.02·P0 it spends 8–14% of every run of
    // the load sweep there and the empty platform pushes 10 times as much energy through the
    // P.O. valves (docs/circuits.md: the simulation does not lose control).
    let wide = reproduce_figure("fig-4.10", 1).unwrap();
    let narrow = reproduce_figure_with("fig-4.10", 1, &|p| {
        p.valves.po_reference_pressure_pa = 1.02 * p.valves.charge_pressure_pa;
    })
    .unwrap();
    for (w, n) in wide.runs.iter().zip(&narrow.runs) {
        assert_eq!(w.regions.both_open_s, 0.0, "{} kg", w.added_mass_kg);
        assert!(
            share(n, n.regions.both_open_s) > 0.08,
            "{} kg: {:?}",
            n.added_mass_kg,
            n.regions
        );
    }
    let (w, n) = (run_at(&wide, "po-ideal", 0.0), run_at(&narrow, "po-ideal", 0.0));
    assert!(n.shuttle_valve_loss_j > 5.0 * w.shuttle_valve_loss_j, "{w:?} {n:?}");
}

#[test]
fn the_figure_reproductions_write_json_and_one_plot_per_circuit() {
    let r = reproduce_figure("fig-4.12", 1).unwrap();
    let json = valveless_bench::regions::figure_to_json(&r);
    assert_eq!(json["figure"], "4.12");
    let run = &json["runs"][0];
    for key in ["b_open_s", "a_open_s", "both_open_s", "both_closed_s"] {
        assert!(run["regions"][key].is_number(), "{key}: {run}");
    }
    let dir = std::env::temp_dir().join(format!("valveless-regions-{}", std::process::id()));
    let paths = valveless_bench::regions::write_figure_svgs(&r, &dir).unwrap();
    let names: Vec<String> = paths
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["fig-4.12-shuttle.svg", "fig-4.12-hewett.svg"]);
    let svg = std::fs::read_to_string(&paths[0]).unwrap();
    for text in [
        "p_a [MPa]",
        "p_b [MPa]",
        "I ∩ II: both open to charge",
        "142.8 kg added",
    ] {
        assert!(svg.contains(text), "{text}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(valveless_bench::regions::reproduce_figure("fig-4.13", 1).is_err());
}

#[test]
fn circuits_v1_lists_vl_cells_on_circuits_without_flow_control_valves_as_not_applicable() {
    use valveless_bench::bench::{leaderboard_markdown, rank, run_one, scenario_markdown};
    use valveless_bench::suite::Suite;
    let suite = Suite::load("circuits-v1").unwrap();
    assert_eq!(suite.scenarios.len(), 52);
    let mut runs = Vec::new();
    for controller in ["p", "p+vl"] {
        for index in 0..suite.scenarios.len() {
            runs.push(run_one(&suite, controller, index, 1));
        }
    }
    for r in &runs {
        let shuttle = r.scenario.ends_with("-shuttle");
        assert_eq!(r.not_applicable, r.controller == "p+vl" && !shuttle, "{r:?}");
        if r.not_applicable {
            let circuit = ["po-ideal", "po-common", "hewett"]
                .into_iter()
                .find(|c| r.scenario.ends_with(c))
                .unwrap();
            let why = r.failure.as_deref().unwrap();
            assert!(!r.failed && why.contains(&format!("`{circuit}`")), "{r:?}");
        }
    }
    let rows = rank(&runs, &suite);
    let vl = rows.iter().find(|r| r.controller == "p+vl").unwrap();
    assert_eq!(
        (vl.runs, vl.not_applicable_runs, vl.not_applicable_scenarios.len()),
        (13, 39, 39)
    );
    let scored: Vec<f64> = runs
        .iter()
        .filter(|r| r.controller == "p+vl" && !r.not_applicable)
        .map(|r| r.score)
        .collect();
    assert!(
        (vl.score - scored.iter().sum::<f64>() / 13.0).abs() < 1e-9,
        "the n/a cells are not scored"
    );
    let p = rows.iter().find(|r| r.controller == "p").unwrap();
    assert_eq!((p.runs, p.not_applicable_runs), (52, 0));
    assert!(leaderboard_markdown(&rows).contains("13 (+39 n/a)"));
    let table = scenario_markdown(&rows);
    assert!(
        table.contains("two-sine-20kg-po-ideal") && table.contains("| n/a |"),
        "{table}"
    );
}
