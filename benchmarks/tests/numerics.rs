//! The default integrator against the reference (DESIGN §2.6): small-step RK4 at 10 µs with the
//! stick–slip switches located inside its steps, 57× finer than the default's 0.57 ms substeps
//! (35 per 50 Hz period).
//!
//! Each protocol comparison runs for several noise seeds: with friction, where the rod sticks
//! decides the pressure it holds, so one seed alone could pass or fail by luck.
//!
//! - Where no limit cycle exists: position RMS ≤ 0.05 mm, pressure RMS ≤ 5 kPa.
//! - Where one exists (61.2 kg added without compensation): the same oscillation verdict and an
//!   oscillation amplitude within 10% (a limit cycle's phase is too sensitive to compare point
//!   by point).
//! - With every valve open and the relief valves blowing: stable and close to the reference.
//!
//! Run with `--nocapture` to see the measured margins.

use valveless_bench::criteria::judge;
use valveless_bench::runner::{Run, run_env};
use valveless_bench::trace::{Trace, TraceRow};
use valveless_controllers::make;
use valveless_env::env::Env;
use valveless_env::plant::{Command, Integrator, Plant};
use valveless_env::scenario::Scenario;
use valveless_env::{config, params::PlantParams};

const REFERENCE: Integrator = Integrator::Rk4 { max_substep_s: 1e-5 };

/// The noise seeds every protocol comparison runs for.
const SEEDS: [u64; 3] = [1, 2, 7];

fn protocol_run(added_mass_kg: f64, controller: &str, integrator: Integrator, seed: u64) -> Run {
    let mut episode = Scenario::builtin("extend-retract").unwrap().sample(seed).unwrap();
    episode.params.load.added_mass_kg = added_mass_kg;
    let mut env = Env::new(episode.clone());
    env.plant_mut().set_integrator(integrator);
    let mut c = make(controller, &episode.nominal, &serde_json::Value::Null).unwrap();
    run_env(env, c.as_mut())
}

/// RMS difference of `f` over the rows where `keep(row index)` holds.
fn rms(a: &Trace, b: &Trace, keep: impl Fn(usize) -> bool, f: impl Fn(&TraceRow) -> f64) -> f64 {
    assert_eq!(a.rows.len(), b.rows.len());
    let diffs: Vec<f64> = (0..a.rows.len())
        .filter(|&k| keep(k))
        .map(|k| (f(&a.rows[k]) - f(&b.rows[k])).powi(2))
        .collect();
    assert!(diffs.len() > 50, "enough rows compared");
    (diffs.iter().sum::<f64>() / diffs.len() as f64).sqrt()
}

/// Asserts the §2.6 accuracy target on the rows where `keep(row index)` holds: position RMS
/// ≤ 0.05 mm, pressure RMS ≤ 5 kPa (printed with `label`).
fn assert_accurate(label: &str, fast: &Trace, reference: &Trace, keep: impl Fn(usize) -> bool) {
    let x = rms(fast, reference, &keep, |r| r.position_m);
    let pa = rms(fast, reference, &keep, |r| r.pressure_a_pa);
    let pb = rms(fast, reference, &keep, |r| r.pressure_b_pa);
    println!(
        "{label}: position RMS {:.4} mm, p_a RMS {:.2} kPa, p_b RMS {:.2} kPa",
        x * 1e3,
        pa / 1e3,
        pb / 1e3
    );
    assert!(x <= 0.05e-3, "{label}: position RMS {x} m");
    assert!(pa <= 5e3 && pb <= 5e3, "{label}: pressure RMS {pa} / {pb} Pa");
}

/// Rows where the reference moves faster than 5 mm/s (the motion phases of the criteria).
fn moving(trace: &Trace) -> Vec<bool> {
    let r = &trace.rows;
    (0..r.len())
        .map(|k| {
            let (a, b) = (k.saturating_sub(1), (k + 1).min(r.len() - 1));
            (r[b].reference_m - r[a].reference_m).abs() / ((b - a) as f64 * trace.period_s) > 0.005
        })
        .collect()
}

/// The Ch. 5 protocol, whole episodes compared (the empty platform apart, see below).
#[test]
fn default_integrator_matches_the_reference_without_limit_cycle() {
    for (added, controller, seed) in [(20.4, "p"), (142.8, "p"), (20.4, "p+vl"), (142.8, "p+vl")]
        .into_iter()
        .flat_map(|(added, controller)| SEEDS.map(|seed| (added, controller, seed)))
    {
        let fast = protocol_run(added, controller, Integrator::default(), seed);
        let reference = protocol_run(added, controller, REFERENCE, seed);
        assert!(
            !judge(&reference.trace).oscillation,
            "{added} kg {controller}: no limit cycle"
        );
        let label = format!("{added} kg {controller} seed {seed}");
        assert_accurate(&label, &fast.trace, &reference.trace, |_| true);
    }
}

/// The empty platform (15 kg against 475 N of breakaway friction) settles by stick-slip after
/// each move: at low speed the falling Stribeck curve is negative damping, a friction limit
/// cycle whose stop-and-go timing is too sensitive to compare point by point (like the
/// pressure limit cycle below). The comparison covers the motion phases, where the reference
/// moves, and the verdict covers the whole episode.
#[test]
fn default_integrator_matches_the_reference_on_the_empty_platform_while_it_moves() {
    for seed in SEEDS {
        let fast = protocol_run(0.0, "p", Integrator::default(), seed);
        let reference = protocol_run(0.0, "p", REFERENCE, seed);
        let window = moving(&reference.trace);
        let label = format!("0 kg p seed {seed}, motion phases");
        assert_accurate(&label, &fast.trace, &reference.trace, |k| window[k]);
        let (f, r) = (judge(&fast.trace), judge(&reference.trace));
        assert_eq!(
            (f.oscillation, f.efficient),
            (r.oscillation, r.efficient),
            "seed {seed}"
        );
    }
}

#[test]
fn default_integrator_reproduces_the_limit_cycle_of_the_reference() {
    for seed in SEEDS {
        let fast = judge(&protocol_run(61.2, "p", Integrator::default(), seed).trace);
        let reference = judge(&protocol_run(61.2, "p", REFERENCE, seed).trace);
        println!(
            "seed {seed}: limit cycle amplitude: default {:.3} MPa, reference {:.3} MPa",
            fast.mean_peak_to_peak_pa / 1e6,
            reference.mean_peak_to_peak_pa / 1e6
        );
        assert!(
            reference.oscillation && fast.oscillation,
            "seed {seed}: both oscillate: {fast:?} {reference:?}"
        );
        let ratio = fast.mean_peak_to_peak_pa / reference.mean_peak_to_peak_pa;
        assert!((ratio - 1.0).abs() <= 0.10, "seed {seed}: amplitude ratio {ratio}");
    }
}

/// Open loop with both flow-control valves open: full extension into the end stop with the
/// relief valve blowing, then full retraction into the other stop.
fn all_valves_open(params: PlantParams, integrator: Integrator) -> Vec<[f64; 3]> {
    let mut plant = Plant::new(params, 0.25);
    plant.set_integrator(integrator);
    let rows = (0..200)
        .map(|k| {
            let current = if k < 100 { 1800.0 } else { -1800.0 };
            plant.advance(
                &Command {
                    pump_current_ma: current,
                    valve_a: 1.0,
                    valve_b: 1.0,
                },
                0.02,
            );
            let s = plant.state();
            [s.position_m, s.pressure_a_pa, s.pressure_b_pa]
        })
        .collect();
    assert!(
        plant.event_counts().relief > 20,
        "the relief valves blew: {:?}",
        plant.event_counts()
    );
    rows
}

#[test]
fn default_integrator_is_stable_with_every_valve_open() {
    let mut params = config::preset("testbed").unwrap();
    params.load.added_mass_kg = 61.2;
    // Fully open, the flow-control valves bypass the whole pump flow below 1 MPa above charge,
    // so the relief setting is lowered for this test to make the relief valves blow too.
    params.valves.relief_pressure_pa = 1.6e6;
    // The stiffest nodes: λ = β·G/V with the open shuttle, the open flow-control valve and the
    // blowing relief valve all on one line.
    let g = 1.0 / params.valves.shuttle_on_resistance_pa_s_per_m3
        + params.valves.flow_control_conductance_m3_per_s_pa
        + params.valves.relief_conductance_m3_per_s_pa;
    let lambda = params.fluid.bulk_modulus_pa * g / params.lines.volume_a_m3;
    println!(
        "stiffest pressure node λ = {lambda:.0} 1/s, λ·h = {:.1}",
        lambda * valveless_env::plant::DEFAULT_MAX_SUBSTEP_S
    );
    let fast = all_valves_open(params, Integrator::default());
    let reference = all_valves_open(params, REFERENCE);
    let cap = params.valves.relief_pressure_pa * 1.5;
    for (k, f) in fast.iter().enumerate() {
        assert!(f.iter().all(|v| v.is_finite()), "period {k}: {f:?}");
        assert!(f[1] < cap && f[2] < cap, "period {k}: bounded {f:?}");
    }
    let n = fast.len() as f64;
    let rms = |i: usize| {
        (fast
            .iter()
            .zip(&reference)
            .map(|(f, r)| (f[i] - r[i]).powi(2))
            .sum::<f64>()
            / n)
            .sqrt()
    };
    println!(
        "all valves open: position RMS {:.4} mm, p_a RMS {:.1} kPa, p_b RMS {:.1} kPa",
        rms(0) * 1e3,
        rms(1) / 1e3,
        rms(2) / 1e3
    );
    // Two end-stop impacts at full speed (0.6 m/s into a 1e7 N/m stop) dominate the position
    // error; stability is the point here, closeness is checked at twice the §2.6 tolerances.
    assert!(rms(0) <= 0.1e-3, "position RMS {}", rms(0));
    assert!(rms(1) <= 10e3 && rms(2) <= 10e3, "pressure RMS {} {}", rms(1), rms(2));
}
