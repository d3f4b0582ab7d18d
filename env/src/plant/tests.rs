//! Unit tests of the plant's pieces against each other and their textbook forms.

use super::energy::PowerSums;
use super::*;

fn testbed(added_mass_kg: f64) -> PlantParams {
    let mut p = crate::config::preset("testbed").unwrap();
    p.load.added_mass_kg = added_mass_kg;
    p.friction.retraction_scale = 0.8;
    p
}

/// Runs 200 periods of 40 substeps with `run` from a moving start; the final state, power sums
/// and summary.
fn periods(plant: &Plant, run: impl Fn(&Plant, Period<'_>)) -> (PlantState, PowerSums, PeriodSummary) {
    let target = Targets {
        displacement: 0.3,
        valve: [0.2, 0.0],
    };
    let mut state = *plant.state();
    let mut sums = PowerSums::default();
    let mut summary = PeriodSummary::starting_at(&state);
    for _ in 0..200 {
        run(
            plant,
            Period {
                state: &mut state,
                sums: &mut sums,
                summary: &mut summary,
                target: &target,
                h: 5e-4,
                substeps: 40,
            },
        );
    }
    (state, sums, summary)
}

/// The period loop with the default features compiled in gives bitwise what the general one
/// gives, and so does the loop compiled for x86-64-v3 where the CPU has it.
#[test]
fn specialized_period_loops_equal_the_general_one() {
    for added in [0.0, 20.4, 61.2] {
        let mut plant = Plant::new(testbed(added), 0.1);
        assert!(plant.circuit.default_features());
        plant.relax = plant.relaxation(5e-4);
        let general = periods(&plant, |p, period| p.semi_implicit_period_baseline::<false>(period));
        let specialized = periods(&plant, |p, period| p.semi_implicit_period_baseline::<true>(period));
        assert_eq!(general, specialized);
        assert!(general.0.position_m > 0.2, "it moved: {:?}", general.0);
        #[cfg(target_arch = "x86_64")]
        if dispatch::vex_encoding() {
            #[allow(unsafe_code)]
            // SAFETY: the CPU has the features (checked above).
            let vex = periods(&plant, |p, period| unsafe {
                p.semi_implicit_period_vex::<true>(period)
            });
            assert_eq!(general, vex);
        } else {
            println!("this CPU lacks x86-64-v3: the VEX loop is not compared");
        }
    }
}

/// Skipping the flow-control valves while they rest closed changes no bit of the substep.
#[test]
fn closed_valves_shortcut_is_exact() {
    let mut plant = Plant::new(testbed(20.4), 0.1);
    plant.relax = plant.relaxation(5e-4);
    let target = Targets {
        displacement: 0.8,
        valve: [0.0; 2],
    };
    let mut s = *plant.state();
    for _ in 0..4000 {
        let dp = s.pressure_a_pa - s.pressure_b_pa;
        let (closed, closed_dissipation) = plant.semi_implicit_step::<true>(&s, &target, 5e-4, dp, true);
        let (general, general_dissipation) = plant.semi_implicit_step::<true>(&s, &target, 5e-4, dp, false);
        assert_eq!(closed, general);
        assert_eq!(closed_dissipation.friction_n, general_dissipation.friction_n);
        s = closed;
    }
    assert!(s.position_m > 0.3, "the rod moved: {s:?}");
}

/// The booking terms formed inline equal those formed from [`Plant::flows`].
#[test]
fn booking_equals_the_account_of_the_flows() {
    let mut plant = Plant::new(testbed(20.4), 0.1);
    plant.relax = plant.relaxation(5e-4);
    let h = 5e-4;
    let c = plant.circuit;
    let mut s = *plant.state();
    let mut checked = 0;
    for step in 0..6000 {
        // Into the far end stop (relief), back with the valves open, on with them closed.
        let target = Targets {
            displacement: if step < 2500 { 1.0 } else { -1.0 },
            valve: if (2500..4000).contains(&step) {
                [1.0, 0.4]
            } else {
                [0.0; 2]
            },
        };
        let leakage_difference = s.pressure_a_pa - s.pressure_b_pa;
        let (new, dissipation) = plant.semi_implicit_step::<true>(&s, &target, h, leakage_difference, false);
        let mut e = PowerSums::default();
        plant.book::<true>(&mut e, &s, &new, dissipation);
        // The flows at the end of the substep, through the shuttle as the pressure update saw it.
        let p = [new.pressure_a_pa, new.pressure_b_pa];
        let mut q = plant.flows(&new);
        q.shuttle = [0, 1].map(|k| dissipation.shuttle_conductances[k] * (p[k] - c.charge));
        let sum = |f: &dyn Fn(usize) -> f64| f(0) + f(1);
        // Two-way valves: flow to the charge line is returned, make-up flow from it supplied.
        let returned = |k: usize| q.shuttle[k].max(0.0) + q.flow_control[k].max(0.0) + q.relief[k];
        let supplied = |k: usize| q.check[k] + (-q.shuttle[k]).max(0.0) + (-q.flow_control[k]).max(0.0);
        let leakage = sum(&|k| p[k] * q.external_leakage[k]) + (p[0] - p[1]) * q.cross_port_leakage;
        let leakage_abs = sum(&|k| (p[k] * q.external_leakage[k]).abs()) + ((p[0] - p[1]) * q.cross_port_leakage).abs();
        // (booked, from the flows, scale of the summed terms)
        let pump = (p[0] - p[1]) * q.pump_geometric;
        let expected = [
            (h * e.pump_delivered_w, h * pump.max(0.0), h * pump.abs()),
            (h * e.pump_regenerated_w, h * (-pump).max(0.0), h * pump.abs()),
            (
                h * c.charge * e.supplied_flow_m3_per_s,
                h * c.charge * sum(&supplied),
                h * c.charge * sum(&supplied),
            ),
            (
                h * c.charge * e.returned_flow_m3_per_s,
                h * c.charge * sum(&returned),
                h * c.charge * sum(&returned),
            ),
            (
                h * e.check_valve_loss_w,
                h * sum(&|k| (c.charge - p[k]) * q.check[k]),
                h * sum(&|k| ((c.charge - p[k]) * q.check[k]).abs()),
            ),
            (
                h * e.shuttle_valve_loss_w,
                h * sum(&|k| (p[k] - c.charge) * q.shuttle[k]),
                h * sum(&|k| ((p[k] - c.charge) * q.shuttle[k]).abs()),
            ),
            (
                h * e.flow_control_loss_w,
                h * sum(&|k| (p[k] - c.charge) * q.flow_control[k]),
                h * sum(&|k| ((p[k] - c.charge) * q.flow_control[k]).abs()),
            ),
            (
                h * e.relief_loss_w,
                h * sum(&|k| (p[k] - c.charge) * q.relief[k]),
                h * sum(&|k| ((p[k] - c.charge) * q.relief[k]).abs()),
            ),
            (h * e.leakage_loss_w, h * leakage, h * leakage_abs),
        ];
        for (i, (got, want, scale)) in expected.iter().enumerate() {
            assert!(
                (got - want).abs() <= 1e-14 * scale,
                "term {i} at step {step}: {got:e} vs {want:e}"
            );
        }
        checked += usize::from(expected[7].1 > 0.0);
        s = new;
    }
    assert!(checked > 0, "the relief valve never opened");
}

/// The friction force of a half kick that reuses a linearization differs from the law by
/// O(Δv²): halving the distance to the linearization point quarters the difference. For both
/// friction models.
#[test]
fn reused_friction_linearization_is_second_order() {
    for model in [
        crate::params::FrictionModel::Stiction,
        crate::params::FrictionModel::Regularized,
    ] {
        let mut params = testbed(20.4);
        params.friction.model = model;
        // A Stribeck curve that bends over the velocities below, past 20 v_eps for the
        // regularized law.
        params.friction.stribeck_velocity_m_per_s = 0.01;
        params.friction.regularization_velocity_m_per_s = 1e-3;
        let mut plant = Plant::new(params, 0.25);
        plant.relax = plant.relaxation(5e-4);
        let c = plant.circuit;
        let (pa, pb) = (plant.state().pressure_a_pa + 2e5, plant.state().pressure_b_pa);
        let applied = c.applied_force(pa, pb, 0.0);
        let mut compared = 0;
        let v_str = params.friction.stribeck_velocity_m_per_s;
        for v0 in [-6.0, -3.0, 2.1, 3.0, 4.5, 6.0].map(|k| k * v_str) {
            let law = plant.linearize_friction::<false>(v0, v0.signum());
            let difference = |dv: f64| {
                let v = v0 + dv;
                assert!(law.serves::<false>(v, &c.friction));
                (plant.linearized_half_kick::<false>(law, v, applied).friction
                    - plant.half_kick::<false>(0.25, v, pa, pb).friction)
                    .abs()
            };
            let (coarse, fine) = (difference(0.04 * v_str), difference(0.02 * v_str));
            if coarse > 1e-9 {
                let ratio = coarse / fine;
                assert!((3.5..=4.5).contains(&ratio), "{model:?} v0 = {v0}: ratio {ratio}");
                compared += 1;
            }
        }
        assert!(compared >= 4, "the Stribeck curve bends at most of the velocities");
    }
}

/// A kick that would carry a sliding rod through zero stops it at zero, and a stuck rod stays
/// stuck under a force below breakaway (exactly: not a bit of motion).
#[test]
fn kicks_stop_at_zero_and_stuck_rods_stay_put() {
    let mut plant = Plant::new(testbed(20.4), 0.25);
    plant.relax = plant.relaxation(5e-4);
    let c = plant.circuit;
    let (pa, pb) = (plant.state().pressure_a_pa, plant.state().pressure_b_pa);
    // Balanced load: a slowly extending rod decelerates by friction to a stop.
    let k = plant.half_kick::<true>(0.25, 1e-4, pa, pb);
    assert_eq!(1e-4 + k.dv, 0.0);
    let stuck = plant.half_kick::<true>(0.25, 0.0, pa + 3e5, pb);
    assert!(c.friction.holds(c.applied_force(pa + 3e5, pb, 0.0)));
    assert_eq!(stuck.dv, 0.0);
    // Past breakaway the rod leaves in the direction of the force.
    let away = plant.half_kick::<true>(0.25, 0.0, pa + 6e5, pb);
    assert!(away.dv > 0.0);
    let down = plant.half_kick::<true>(0.25, 0.0, pa - 6e5, pb);
    assert!(down.dv < 0.0);
}

#[test]
fn phi1_series_is_phi1_to_its_truncation_error() {
    for z in crate::exp::grid(-0.0499, 0.0499, 20_001) {
        let reference = if z == 0.0 { 1.0 } else { z.exp_m1() / z };
        assert!(
            (semi_implicit::phi1_series(z) - reference).abs() < 4e-12 * reference,
            "z = {z}"
        );
    }
    assert_eq!(semi_implicit::phi1_series(0.0), 1.0);
}
