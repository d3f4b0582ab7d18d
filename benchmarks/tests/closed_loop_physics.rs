//! Closed-loop behaviours of the circuit under the Ch. 5 protocol.

use valveless_bench::criteria::{PumpModes, pump_modes};
use valveless_bench::runner::{Run, run_episode};
use valveless_controllers::make;
use valveless_env::scenario::Scenario;

fn protocol(added_mass_kg: f64, controller: &str, seed: u64) -> Run {
    let mut episode = Scenario::builtin("extend-retract").unwrap().sample(seed).unwrap();
    episode.params.load.added_mass_kg = added_mass_kg;
    let mut c = make(controller, &episode.nominal, &serde_json::Value::Null).unwrap();
    run_episode(episode, c.as_mut())
}

#[test]
fn compensated_circuit_pumps_in_both_directions_near_the_critical_mass() {
    // Fig. 5.15 (61.2 kg added, compensation on): pumping mode while extending (p_a > p_b,
    // Q > 0) and while retracting (p_b > p_a, Q < 0), with a small difference while retracting.
    let run = protocol(61.2, "p+vl", 1);
    let modes = pump_modes(&run.trace);
    let PumpModes {
        extending,
        extending_pumping,
        retracting,
        retracting_pumping,
        median_retracting_difference_pa: median_dp,
    } = modes;
    println!(
        "extending {extending_pumping}/{extending} pumping, retracting {retracting_pumping}/{retracting}, median Δp {median_dp:.0} Pa"
    );
    assert!(extending > 20 && retracting > 20);
    assert!(extending_pumping as f64 >= 0.9 * extending as f64);
    assert!(
        retracting_pumping as f64 >= 0.75 * retracting as f64,
        "pumping while retracting"
    );
    // "around 10 psi" (69 kPa): small against the MPa of the loaded direction.
    assert!(
        median_dp > 0.0 && median_dp < 0.3e6,
        "median p_b − p_a while retracting: {median_dp} Pa"
    );
}

#[test]
fn lowering_142_8_kg_regenerates_under_the_outer_loop() {
    // Fig. 5.16: the heavy load is lifted in pumping mode and lowered in motoring mode.
    let run = protocol(142.8, "p+vl", 1);
    let e = run.env.plant().energy();
    assert!(e.pump_regenerated_j > 0.3 * e.pump_delivered_j, "{e:?}");
    assert!(
        e.balance_residual_j().abs() < 0.01 * e.throughput_j(),
        "energy balance {e:?}"
    );
}

#[test]
fn same_seed_gives_a_bitwise_identical_run_and_another_seed_differs() {
    let a = protocol(61.2, "p", 11);
    let b = protocol(61.2, "p", 11);
    let c = protocol(61.2, "p", 12);
    let bits = |run: &Run| {
        run.trace
            .rows
            .iter()
            .flat_map(|r| {
                [
                    r.position_m.to_bits(),
                    r.pressure_a_pa.to_bits(),
                    r.measured_position_m.to_bits(),
                ]
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&a), bits(&b));
    assert_ne!(bits(&a), bits(&c));
}
