//! The reference integrator ([`super::Integrator::Rk4`]): classical explicit RK4 at a small
//! fixed step on the equations of `circuit`, with the switches of the friction law located
//! inside the step, so that the reference stays a reference where the rod sticks and slips.
//!
//! The friction law of `friction` has three motions: stuck (ẋ = 0, v̇ = 0, friction balancing
//! the applied force), sliding in a direction σ (the smooth Stribeck curve of that direction),
//! and the regularized law (smooth, no switches). A step is integrated in one motion; if it ends
//! where that motion no longer holds (a sliding velocity reached zero, or a stuck rod's applied
//! force passed the breakaway force), the instant is located by bisection on the step fraction,
//! the step is cut there (velocity set to exactly zero at a stop), the friction law decides the
//! next motion, and the rest of the step is integrated in it.

use super::energy::Dissipation;
use super::friction::FrictionLaw;
use super::{Period, Plant, PlantState, Targets};

/// How the rod moves during one RK4 step (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Motion {
    /// At rest, held by static friction.
    Stuck,
    /// Sliding in direction σ = ±1.
    Sliding(f64),
    /// The regularized law, which never sticks.
    Regularized,
}

/// Bisections of a step fraction at a friction switch: 2⁻³⁰ of the step (1e-14 s at 10 µs).
const BISECTIONS: usize = 30;
/// At most this many friction switches are located in one step; the rest of the step is
/// integrated in the last motion.
const MAX_SWITCHES: usize = 4;

impl Plant {
    /// `period.substeps` RK4 steps of `period.h`, booking energy and summary.
    pub(crate) fn rk4_period(&self, period: Period<'_>) {
        let c = &self.circuit;
        for _ in 0..period.substeps {
            let old = *period.state;
            let new = self.rk4_substep(&old, period.target, period.h);
            let stop = c.end_stop(new.position_m, new.velocity_m_per_s);
            let dissipation = Dissipation {
                friction_n: c.friction.sliding_force(new.velocity_m_per_s),
                sliding_velocity_m_per_s: new.velocity_m_per_s,
                stop_damping_w: stop.damping_power,
                in_contact: stop.in_contact,
                volumes: c.volumes(0.5 * (old.position_m + new.position_m)),
                shuttle_conductances: c.shuttle_conductances(
                    new.shuttle_spool,
                    new.pressure_a_pa,
                    new.pressure_b_pa,
                    false,
                ),
            };
            period
                .summary
                .events
                .merge(self.book::<false>(period.sums, &old, &new, dissipation));
            period.summary.observe(&old, &new);
            *period.state = new;
        }
    }

    /// The force the seal holds while the rod sticks at state `s`: applied force and end-stop
    /// spring [N].
    fn holding_force(&self, s: &PlantState) -> f64 {
        let c = &self.circuit;
        c.applied_force(s.pressure_a_pa, s.pressure_b_pa, self.external_force_n) + c.end_stop(s.position_m, 0.0).force
    }

    /// The motion of the rod at the start of a step from `s`.
    fn motion_at(&self, s: &PlantState) -> Motion {
        let law = &self.circuit.friction;
        if !law.stiction {
            return Motion::Regularized;
        }
        let v = s.velocity_m_per_s;
        if v != 0.0 {
            return Motion::Sliding(FrictionLaw::direction(v, 0.0));
        }
        let force = self.holding_force(s);
        if law.holds(force) {
            Motion::Stuck
        } else {
            Motion::Sliding(FrictionLaw::direction(0.0, force))
        }
    }

    /// The state `n` at the end of a step in `motion` lies past a friction switch.
    fn switched(&self, motion: Motion, n: &PlantState) -> bool {
        match motion {
            Motion::Sliding(sigma) => sigma * n.velocity_m_per_s <= 0.0,
            Motion::Stuck => !self.circuit.friction.holds(self.holding_force(n)),
            Motion::Regularized => false,
        }
    }

    /// One reference step of `h` from `s`, with the friction switches located inside it.
    fn rk4_substep(&self, s: &PlantState, target: &Targets, h: f64) -> PlantState {
        let mut s = *s;
        let mut left = h;
        let mut motion = self.motion_at(&s);
        for _ in 0..MAX_SWITCHES {
            let n = self.rk4_step(&s, target, left, motion);
            if !self.switched(motion, &n) {
                return n;
            }
            let (mut lo, mut hi) = (0.0, 1.0);
            for _ in 0..BISECTIONS {
                let mid = 0.5 * (lo + hi);
                if self.switched(motion, &self.rk4_step(&s, target, mid * left, motion)) {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            s = self.rk4_step(&s, target, hi * left, motion);
            left -= hi * left;
            motion = match motion {
                Motion::Sliding(_) => {
                    s.velocity_m_per_s = 0.0;
                    self.motion_at(&s)
                }
                _ => Motion::Sliding(FrictionLaw::direction(0.0, self.holding_force(&s))),
            };
            if left <= 0.0 {
                return s;
            }
        }
        self.rk4_step(&s, target, left, motion)
    }

    /// Time derivative of the continuous states in `motion`.
    fn derivative(&self, s: &PlantState, target: &Targets, motion: Motion) -> PlantState {
        let c = &self.circuit;
        let pv = &self.params;
        let q = self.flows(s);
        let (va, vb) = c.volumes(s.position_m);
        let v = s.velocity_m_per_s;
        let applied = c.applied_force(s.pressure_a_pa, s.pressure_b_pa, self.external_force_n);
        let stop = c.end_stop(s.position_m, v);
        let friction = match motion {
            Motion::Stuck => 0.0,
            Motion::Sliding(sigma) => c.friction.sliding(v, sigma, 0.0).force,
            Motion::Regularized => c.friction.regularized(v, 0.0).force,
        };
        let acceleration = if motion == Motion::Stuck {
            0.0
        } else {
            ((applied - c.friction.viscous * v) - friction + stop.force) * c.inv_mass
        };
        let q_pump = q.pump_geometric - q.cross_port_leakage;
        let dp = |p: f64, rate: f64| if p <= c.cavitation && rate < 0.0 { 0.0 } else { rate };
        let tau_filter = self.sensor_filter_time_constant_s();
        let filter_rate = |p: f64, pf: f64| if tau_filter > 0.0 { (p - pf) / tau_filter } else { 0.0 };
        let spool_rate = if c.spool_shuttle {
            (c.spool_target(s.pressure_a_pa - s.pressure_b_pa, s.shuttle_spool, false) - s.shuttle_spool)
                / pv.valves.shuttle_time_constant_s
        } else {
            0.0
        };
        PlantState {
            position_m: if motion == Motion::Stuck { 0.0 } else { v },
            velocity_m_per_s: acceleration,
            pressure_a_pa: dp(
                s.pressure_a_pa,
                c.bulk_modulus_pa(s.pressure_a_pa) / va * (q_pump - c.a1 * v + q.valve_inflow(0)),
            ),
            pressure_b_pa: dp(
                s.pressure_b_pa,
                c.bulk_modulus_pa(s.pressure_b_pa) / vb * (-q_pump + c.a2 * v + q.valve_inflow(1)),
            ),
            displacement_fraction: (target.displacement - s.displacement_fraction) / pv.pump.time_constant_s,
            shuttle_spool: spool_rate,
            valve_opening_a: (target.valve[0] - s.valve_opening_a) / pv.valves.flow_control_time_constant_s,
            valve_opening_b: (target.valve[1] - s.valve_opening_b) / pv.valves.flow_control_time_constant_s,
            shaft_angle_rad: self.shaft_speed_rpm * std::f64::consts::TAU / 60.0,
            filtered_pressure_a_pa: filter_rate(s.pressure_a_pa, s.filtered_pressure_a_pa),
            filtered_pressure_b_pa: filter_rate(s.pressure_b_pa, s.filtered_pressure_b_pa),
        }
    }

    /// One classical RK4 step of `h` in `motion`.
    fn rk4_step(&self, s: &PlantState, target: &Targets, h: f64, motion: Motion) -> PlantState {
        let k1 = self.derivative(s, target, motion);
        let k2 = self.derivative(&axpy(s, &k1, h / 2.0), target, motion);
        let k3 = self.derivative(&axpy(s, &k2, h / 2.0), target, motion);
        let k4 = self.derivative(&axpy(s, &k3, h), target, motion);
        let mut n = axpy(s, &k1, h / 6.0);
        n = axpy(&n, &k2, h / 3.0);
        n = axpy(&n, &k3, h / 3.0);
        n = axpy(&n, &k4, h / 6.0);
        let c = &self.circuit;
        if !c.spool_shuttle {
            n.shuttle_spool = c.spool_target(n.pressure_a_pa - n.pressure_b_pa, n.shuttle_spool, false);
        }
        n.pressure_a_pa = n.pressure_a_pa.max(c.cavitation);
        n.pressure_b_pa = n.pressure_b_pa.max(c.cavitation);
        n.shaft_angle_rad = n.shaft_angle_rad.rem_euclid(std::f64::consts::TAU);
        if self.sensor_filter_time_constant_s() == 0.0 {
            n.filtered_pressure_a_pa = n.pressure_a_pa;
            n.filtered_pressure_b_pa = n.pressure_b_pa;
        }
        n
    }
}

/// s + f·ds, field by field.
fn axpy(s: &PlantState, ds: &PlantState, f: f64) -> PlantState {
    PlantState {
        position_m: s.position_m + f * ds.position_m,
        velocity_m_per_s: s.velocity_m_per_s + f * ds.velocity_m_per_s,
        pressure_a_pa: s.pressure_a_pa + f * ds.pressure_a_pa,
        pressure_b_pa: s.pressure_b_pa + f * ds.pressure_b_pa,
        displacement_fraction: s.displacement_fraction + f * ds.displacement_fraction,
        shuttle_spool: s.shuttle_spool + f * ds.shuttle_spool,
        valve_opening_a: s.valve_opening_a + f * ds.valve_opening_a,
        valve_opening_b: s.valve_opening_b + f * ds.valve_opening_b,
        shaft_angle_rad: s.shaft_angle_rad + f * ds.shaft_angle_rad,
        filtered_pressure_a_pa: s.filtered_pressure_a_pa + f * ds.filtered_pressure_a_pa,
        filtered_pressure_b_pa: s.filtered_pressure_b_pa + f * ds.filtered_pressure_b_pa,
    }
}
