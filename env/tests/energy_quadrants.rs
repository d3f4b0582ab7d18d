//! The energy account in the four quadrants of thesis Figs. 4.3–4.6, with both integrators:
//! every booked term has its sign, the balance closes, and the flow exchanged with the charge
//! line is booked by its direction (the make-up flow into the low-pressure line is supplied,
//! the hot oil out of it returned).

#[allow(dead_code)] // the ringing helper serves the physics tests
mod common;
use common::{pump, testbed};

use valveless_env::plant::{EnergyAccount, Integrator, Plant};

/// One quadrant: the load, the external force, the pump current and whether the pump motors.
struct Quadrant {
    figure: &'static str,
    added_mass_kg: f64,
    /// F_ext [N], positive pushes the rod in.
    external_force_n: f64,
    current_ma: f64,
    start_m: f64,
    motoring: bool,
}

const QUADRANTS: [Quadrant; 4] = [
    // Fig. 4.3: the pump lifts the heavy load (p_a high, B draws make-up flow through the shuttle).
    Quadrant {
        figure: "4.3 extending, pumping",
        added_mass_kg: 142.8,
        external_force_n: 0.0,
        current_ma: 1100.0,
        start_m: 0.05,
        motoring: false,
    },
    // Fig. 4.4: a force pulls the empty platform out (p_b high, A draws make-up flow through the
    // check valve 3a).
    Quadrant {
        figure: "4.4 extending, motoring",
        added_mass_kg: 0.0,
        external_force_n: -3000.0,
        current_ma: 1100.0,
        start_m: 0.05,
        motoring: true,
    },
    // Fig. 4.5: the pump pulls the empty platform in against a force out (p_b high, hot oil
    // leaves A through the shuttle).
    Quadrant {
        figure: "4.5 retracting, pumping",
        added_mass_kg: 0.0,
        external_force_n: -3000.0,
        current_ma: -1100.0,
        start_m: 0.45,
        motoring: false,
    },
    // Fig. 4.6: the heavy load is lowered (p_a high, hot oil leaves B through the shuttle).
    Quadrant {
        figure: "4.6 retracting, motoring",
        added_mass_kg: 142.8,
        external_force_n: 0.0,
        current_ma: -1100.0,
        start_m: 0.45,
        motoring: true,
    },
];

/// 3 s (or until 5 cm before an end) of the quadrant with `integrator`: the account and the
/// rod travel [m].
fn run(q: &Quadrant, integrator: Integrator) -> (EnergyAccount, f64) {
    let p = testbed(q.added_mass_kg);
    let mut plant = Plant::new(p, q.start_m);
    plant.set_integrator(integrator);
    plant.set_external_force_n(q.external_force_n);
    let start = plant.resting_state(q.start_m);
    plant.set_state(start);
    for _ in 0..150 {
        plant.advance(&pump(q.current_ma), 0.02);
        let x = plant.state().position_m;
        if !(0.05..=p.cylinder.stroke_m - 0.05).contains(&x) {
            break;
        }
    }
    (*plant.energy(), plant.state().position_m - q.start_m)
}

#[test]
fn every_term_has_its_sign_and_the_balance_closes_in_all_four_quadrants() {
    let p = testbed(0.0);
    let (a1, a2) = (p.cylinder.piston_area_m2(), p.cylinder.annulus_area_m2());
    let p0 = p.valves.charge_pressure_pa;
    for integrator in [Integrator::default(), Integrator::Rk4 { max_substep_s: 1e-5 }] {
        for q in &QUADRANTS {
            let (e, travel) = run(q, integrator);
            let label = format!("Fig. {} ({integrator:?})", q.figure);
            assert!(
                travel.abs() > 0.1 && travel.signum() == q.current_ma.signum(),
                "{label}: moved {travel} m"
            );
            for (name, term) in [
                ("pump_delivered_j", e.pump_delivered_j),
                ("pump_regenerated_j", e.pump_regenerated_j),
                ("charge_supplied_j", e.charge_supplied_j),
                ("charge_returned_j", e.charge_returned_j),
                ("check_valve_loss_j", e.check_valve_loss_j),
                ("shuttle_valve_loss_j", e.shuttle_valve_loss_j),
                ("flow_control_loss_j", e.flow_control_loss_j),
                ("relief_loss_j", e.relief_loss_j),
                ("leakage_loss_j", e.leakage_loss_j),
                ("friction_loss_j", e.friction_loss_j),
                ("end_stop_loss_j", e.end_stop_loss_j),
            ] {
                assert!(term >= 0.0, "{label}: {name} = {term} J");
            }
            let (pumped, regenerated) = (e.pump_delivered_j, e.pump_regenerated_j);
            if q.motoring {
                assert!(regenerated > 10.0 * pumped, "{label}: motoring, {e:?}");
            } else {
                assert!(pumped > 10.0 * regenerated, "{label}: pumping, {e:?}");
            }
            // The differential flow (A1 − A2)·Δx enters from the charge line while extending and
            // leaves for it while retracting, whichever valve passes it.
            let differential_j = p0 * (a1 - a2) * travel;
            let (inflow, outflow) = if travel > 0.0 {
                (e.charge_supplied_j, e.charge_returned_j)
            } else {
                (e.charge_returned_j, e.charge_supplied_j)
            };
            assert!(
                (inflow / differential_j.abs() - 1.0).abs() < 0.05 && outflow < 0.05 * inflow,
                "{label}: supplied {} J, returned {} J, differential flow {differential_j} J",
                e.charge_supplied_j,
                e.charge_returned_j
            );
            assert!(
                e.throughput_j() >= pumped + regenerated + differential_j.abs() * 0.95,
                "{label}: throughput {} J",
                e.throughput_j()
            );
            let residual = e.balance_residual_j();
            assert!(
                residual.abs() < 1e-3 * e.throughput_j(),
                "{label}: residual {residual} J of {} J",
                e.throughput_j()
            );
        }
    }
}
