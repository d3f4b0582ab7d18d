//! The default integrator: a fixed-cost, linearly implicit kick–drift–kick scheme (DESIGN §2.6).
//!
//! Per substep h, on the equations of `circuit` and the law of `friction`:
//! 1. the first-order states (pump displacement, spool, valve openings) advance exactly for
//!    their held targets, their mid-step values feeding the flows;
//! 2. half a velocity kick: an exponential-Euler step of m·dv/dt = F linearized in v,
//!    Δv = (h/2)·F/m·φ1((h/2)·∂F/∂v / m) with φ1(z) = (e^z − 1)/z, where the derivative it adds
//!    is the slope of the friction curve and the viscous b (stable on the falling Stribeck
//!    branch, exact for a linear law); in end-stop contact a linearly implicit step with the
//!    stop spring and damper. A stuck rod stays stuck while the friction law holds the applied
//!    force, and a kick that would carry the velocity through zero stops at zero, where the next
//!    kick tests for sticking or breakaway (`friction`);
//! 3. the drift: x += h·v_½, and each pressure node by an implicit Euler step with the
//!    mid-step inflows (the cross-port leakage extrapolated to mid-step,
//!    [`mid_step_pressure_difference`]), solved exactly for the piecewise-linear valve
//!    conductances of `circuit` (check, relief, shuttle, flow-control, leakage), so the stiff
//!    nodes (λ = β·G/V up to ~1e4 1/s) are stable at any step;
//! 4. the second half kick with the new pressures. While the rod slides on one side of zero it
//!    integrates the friction law as the first half kick linearized it, reusing its weight
//!    (the error is O(Δv²)); otherwise it evaluates the law afresh.
//!
//! Kick–drift–kick is the Störmer–Verlet splitting: the hydraulic-mechanical mode (12–42 Hz)
//! is neither damped nor excited by the scheme.
//!
//! Cost (DESIGN §8): the substep is written for few instructions, because its loop is bound by
//! the instruction count more than by its dependency chain: one friction evaluation and one
//! exponential-Euler weight per substep while the rod slides; reciprocals and products of
//! parameters derived once (`Circuit`, [`Relaxation`], the full pump flow kept with the shaft
//! speed); the exponentials evaluated inline with an error bound of a few ulp (`crate::exp`)
//! instead of by libm calls, which also makes the results the same on every IEEE-754 machine.
//! All of these change results only by rounding (the unit tests pin the pieces against their
//! textbook forms).

use super::circuit::{Circuit, at_least, clamp};
use super::energy::Dissipation;
use super::friction::FrictionLaw;
use super::{Period, Plant, PlantState, Targets};
use crate::exp::{EXP_ARGUMENT_LIMIT, exp_m1, exp_parts};

/// Exponential approach factors 1 − exp(−h/τ) of the first-order states for one substep, and the
/// other products of the substep h with constants.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Relaxation {
    pub substep_s: f64,
    pump: f64,
    shuttle: f64,
    flow_control: f64,
    pub sensor_filter: f64,
    pump_half: f64,
    shuttle_half: f64,
    flow_control_half: f64,
    /// h/2 [s].
    half_substep_s: f64,
    /// h·β at the nominal bulk modulus [Pa·s].
    substep_bulk_modulus: f64,
    /// (h/2)/m [s/kg], the factor of a half kick.
    half_kick: f64,
    /// φ1(−(h/2)/m·b), the kick weight while the rod slides fast (see [`super::friction::Friction::saturated`]).
    sliding_weight: f64,
}

/// One half kick and the friction it saw.
pub(crate) struct Kick {
    /// Velocity increment [m/s].
    pub dv: f64,
    /// Friction force at the start of the kick [N] (the static friction while stuck).
    pub friction: f64,
    /// ∂F_fric/∂v where positive (the part the implicit step uses), else 0 [N·s/m].
    pub friction_slope: f64,
    /// The linearized friction law the kick integrated ([`FrictionLinearization::NONE`] while
    /// stuck and in end-stop contact).
    pub law: FrictionLinearization,
    /// The rod touched an end stop.
    pub in_contact: bool,
    /// The force the seal held while the rod stuck (applied force and end-stop spring) [N];
    /// NaN if the rod did not stick.
    pub held_n: f64,
    /// The velocity the kick would have ended at had it not stopped the rod at zero [m/s]
    /// (of the opposite sign to its start), or 0 if it did not stop it (see [`through_zero`]).
    pub overshoot_m_per_s: f64,
}

impl Kick {
    /// The kick of a stuck rod: no motion, friction balancing the applied force.
    fn stuck(applied: f64, in_contact: bool) -> Self {
        Self {
            dv: 0.0,
            friction: applied,
            friction_slope: 0.0,
            law: FrictionLinearization::NONE,
            in_contact,
            held_n: applied,
            overshoot_m_per_s: 0.0,
        }
    }
}

/// With stiction, the kick `dv` from `v0` in direction `sigma` under the force `force` the seal
/// would have to hold at rest, when it carries the velocity through zero: the rod reaches zero
/// after the fraction θ = v0/(v0 − v_o) of the kick (v_o = v0 + dv, linear in time); it stays
/// there if the friction law holds the force, and otherwise slides on the other way for the rest
/// of the kick, from the breakaway force of that direction, with `kick` = Δt/m of the whole
/// kick. Returns the increment and, if the rod stopped, the overshoot velocity v_o (else 0).
#[inline(always)]
fn through_zero(law: &FrictionLaw, v0: f64, dv: f64, sigma: f64, force: f64, kick: f64) -> (f64, f64) {
    let overshoot = v0 + dv;
    if overshoot * sigma > 0.0 || v0 == 0.0 {
        return (dv, 0.0);
    }
    if law.holds(force) {
        return (-v0, overshoot);
    }
    let back = FrictionLaw::direction(0.0, force);
    let rest = 1.0 - v0 / (v0 - overshoot);
    (-v0 + (force - back * law.breakaway(back)) * kick * rest, 0.0)
}

/// The friction law linearized at one velocity, with the weight of a half kick (see
/// [`Plant::linearize_friction`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct FrictionLinearization {
    /// Where the law is linearized [m/s].
    velocity_m_per_s: f64,
    /// The direction of motion σ = ±1 it belongs to.
    direction: f64,
    /// F_fric there [N].
    force_n: f64,
    /// ∂F_fric/∂v there [N·s/m].
    slope_n_s_per_m: f64,
    /// The exponential-Euler weight φ1(z) of a half kick with this slope.
    weight: f64,
}

impl FrictionLinearization {
    /// No linearization: it serves no velocity.
    const NONE: Self = Self {
        velocity_m_per_s: f64::NAN,
        direction: f64::NAN,
        force_n: f64::NAN,
        slope_n_s_per_m: f64::NAN,
        weight: f64::NAN,
    };

    /// The linearization may stand in for the law at `v`, with an error O((v − v_l)²): with
    /// stiction, `v` slides the same way (the curve is smooth on each side of zero); with the
    /// regularized law both velocities lie past [`SLIDING_REGULARIZATIONS`]·v_eps on one side,
    /// where tanh is flat.
    #[inline(always)]
    pub(crate) fn serves<const DEFAULT: bool>(&self, v: f64, law: &FrictionLaw) -> bool {
        if DEFAULT || law.stiction {
            return self.direction * v > 0.0;
        }
        let limit = SLIDING_REGULARIZATIONS;
        self.velocity_m_per_s * v > 0.0
            && (self.velocity_m_per_s * law.inv_regularization_velocity).abs() >= limit
            && (v * law.inv_regularization_velocity).abs() >= limit
    }
}

/// Speeds above this many regularization velocities count as sliding for the reuse of a friction
/// linearization of the regularized law: tanh(20) = 1 − 8e-18, so the regularized sign is flat.
const SLIDING_REGULARIZATIONS: f64 = 20.0;

/// The data of one implicit pressure-node update.
struct NodeStep {
    /// h·β [Pa·s].
    h_bulk: f64,
    /// Line volume V [m³].
    volume: f64,
    /// Pressure at the start of the substep [Pa].
    p: f64,
    /// Explicit inflow (pump, cylinder, cross-port leakage) [m³/s].
    q_explicit: f64,
    /// Conductance to the charge line of shuttle and flow-control valve [m³/(s·Pa)].
    g_linear: f64,
}

impl Plant {
    pub(crate) fn relaxation(&self, h: f64) -> Relaxation {
        let factor = |tau: f64| if tau > 0.0 { -(-h / tau).exp_m1() } else { 1.0 };
        let half = |tau: f64| if tau > 0.0 { -(-0.5 * h / tau).exp_m1() } else { 1.0 };
        let (pump, valves) = (&self.params.pump, &self.params.valves);
        Relaxation {
            substep_s: h,
            pump: factor(pump.time_constant_s),
            shuttle: factor(valves.shuttle_time_constant_s),
            flow_control: factor(valves.flow_control_time_constant_s),
            sensor_filter: factor(self.sensor_filter_time_constant_s()),
            pump_half: half(pump.time_constant_s),
            shuttle_half: half(valves.shuttle_time_constant_s),
            flow_control_half: half(valves.flow_control_time_constant_s),
            half_substep_s: 0.5 * h,
            substep_bulk_modulus: h * self.circuit.bulk_modulus,
            half_kick: 0.5 * h * self.circuit.inv_mass,
            sliding_weight: phi1(-(0.5 * h * self.circuit.inv_mass * self.circuit.friction.viscous)),
        }
    }

    /// `substeps` substeps of the default scheme, booking energy and summary. `DEFAULT`: the
    /// parameters use only the default model features ([`Circuit::default_features`]).
    #[inline(always)]
    pub(crate) fn semi_implicit_loop<const DEFAULT: bool>(&self, period: Period<'_>) {
        let mut s = *period.state;
        let mut e = *period.sums;
        let mut sm = *period.summary;
        let mut previous = None;
        let valves_closed = period.target.valve == [0.0; 2] && s.valve_opening_a == 0.0 && s.valve_opening_b == 0.0;
        for _ in 0..period.substeps {
            let difference = s.pressure_a_pa - s.pressure_b_pa;
            let leakage_difference = mid_step_pressure_difference(difference, previous);
            let (new, dissipation) =
                self.semi_implicit_step::<DEFAULT>(&s, period.target, period.h, leakage_difference, valves_closed);
            sm.events.merge(self.book::<DEFAULT>(&mut e, &s, &new, dissipation));
            sm.observe(&s, &new);
            previous = Some(difference);
            s = new;
        }
        *period.state = s;
        *period.sums = e;
        *period.summary = sm;
    }

    /// h·β(p) for the substep h [Pa·s].
    #[inline(always)]
    fn substep_bulk_modulus<const DEFAULT: bool>(&self, h: f64, p: f64) -> f64 {
        if DEFAULT || self.circuit.constant_bulk_modulus() {
            self.relax.substep_bulk_modulus
        } else {
            h * self.circuit.bulk_modulus_pa(p)
        }
    }

    /// Half a velocity kick from velocity `v0` at position `x` with the line pressures `pa`, `pb`
    /// (see the module docs).
    #[inline(always)]
    pub(crate) fn half_kick<const DEFAULT: bool>(&self, x: f64, v0: f64, pa: f64, pb: f64) -> Kick {
        let c = &self.circuit;
        let applied = c.applied_force(pa, pb, self.external_force_n);
        if x < 0.0 || x > c.stroke {
            return self.contact_kick::<DEFAULT>(x, v0, applied);
        }
        if (DEFAULT || c.friction.stiction) && v0 == 0.0 && c.friction.holds(applied) {
            return Kick::stuck(applied, false);
        }
        let law = self.linearize_friction::<DEFAULT>(v0, FrictionLaw::direction(v0, applied));
        self.kick_with::<DEFAULT>(law, v0, law.force_n, applied)
    }

    /// Half a kick in end-stop contact: linearly implicit in the stop spring and damper and the
    /// rising part of the friction slope (the stop makes the step stiff: 1e7 N/m).
    #[inline(always)]
    fn contact_kick<const DEFAULT: bool>(&self, x: f64, v0: f64, applied: f64) -> Kick {
        let c = &self.circuit;
        let stop = c.end_stop(x, v0);
        let total = applied + stop.force;
        let stiction = DEFAULT || c.friction.stiction;
        if stiction && v0 == 0.0 && c.friction.holds(total) {
            return Kick::stuck(total, true);
        }
        let direction = FrictionLaw::direction(v0, total);
        let fr = if stiction {
            c.friction.sliding(v0, direction, 0.0)
        } else {
            c.friction.regularized(v0, 0.0)
        };
        let friction_slope = FrictionLaw::implicit_slope(fr.slope);
        let slope_v = -(c.friction.viscous + friction_slope) + stop.slope_v;
        let net = (applied - c.friction.viscous * v0 - fr.force) + stop.force;
        let dt = self.relax.half_substep_s;
        let dv = dt * (net + dt * stop.slope_x * v0) / (c.mass - dt * slope_v - dt * dt * stop.slope_x);
        let (dv, overshoot_m_per_s) = if stiction {
            through_zero(&c.friction, v0, dv, direction, total, dt * c.inv_mass)
        } else {
            (dv, 0.0)
        };
        Kick {
            dv,
            friction: fr.force,
            friction_slope,
            law: FrictionLinearization::NONE,
            in_contact: true,
            held_n: f64::NAN,
            overshoot_m_per_s,
        }
    }

    /// The friction law linearized at velocity `v` in direction `sigma` and the exponential-Euler
    /// weight φ1(z) of a half kick, z = −(h/2)/m·(b + ∂F_fric/∂v).
    #[inline(always)]
    pub(crate) fn linearize_friction<const DEFAULT: bool>(&self, v: f64, sigma: f64) -> FrictionLinearization {
        let law = &self.circuit.friction;
        let fr = if DEFAULT || law.stiction {
            law.sliding(v, sigma, self.relax.half_kick)
        } else {
            law.regularized(v, self.relax.half_kick)
        };
        let z = fr.kick_exponent;
        let weight = if fr.saturated {
            self.relax.sliding_weight
        } else if z.abs() < 0.05 {
            phi1_series(z)
        } else if z.abs() < EXP_ARGUMENT_LIMIT {
            // (e^z − 1)/z = (S − 1)·w + (S·w)·m with e^z = S·(1 + m) and w = 1/z: the division
            // runs alongside the exponential, and one multiply-add follows m.
            let (scale, m) = exp_parts(z, fr.kick_exponent_target);
            let w = 1.0 / z;
            (scale - 1.0) * w + (scale * w) * m
        } else {
            z.exp_m1() / z
        };
        FrictionLinearization {
            velocity_m_per_s: v,
            direction: sigma,
            force_n: fr.force,
            slope_n_s_per_m: fr.slope,
            weight,
        }
    }

    /// Half a kick off the end stops from `v0` under the applied force `applied` with the friction
    /// law linearized as in `law`: exponential Euler, exact for the linearized law
    /// F_fric(v) ≈ F_fric(v_l) + ∂F_fric/∂v·(v − v_l). At v0 = v_l this is the kick of the law
    /// itself.
    #[inline(always)]
    pub(crate) fn linearized_half_kick<const DEFAULT: bool>(
        &self,
        law: FrictionLinearization,
        v0: f64,
        applied: f64,
    ) -> Kick {
        let friction = law.force_n + law.slope_n_s_per_m * (v0 - law.velocity_m_per_s);
        self.kick_with::<DEFAULT>(law, v0, friction, applied)
    }

    /// The exponential-Euler half kick from `v0` with the weight of `law` and the friction force
    /// `friction_n` at `v0`; with stiction it stops at zero velocity instead of passing it.
    #[inline(always)]
    fn kick_with<const DEFAULT: bool>(
        &self,
        law: FrictionLinearization,
        v0: f64,
        friction_n: f64,
        applied: f64,
    ) -> Kick {
        let c = &self.circuit;
        let impulse = ((applied - c.friction.viscous * v0) - friction_n) * self.relax.half_kick;
        let dv = impulse * law.weight;
        let (dv, overshoot_m_per_s) = if DEFAULT || c.friction.stiction {
            through_zero(&c.friction, v0, dv, law.direction, applied, self.relax.half_kick)
        } else {
            (dv, 0.0)
        };
        Kick {
            dv,
            friction: friction_n,
            friction_slope: FrictionLaw::implicit_slope(law.slope_n_s_per_m),
            law,
            in_contact: false,
            held_n: f64::NAN,
            overshoot_m_per_s,
        }
    }

    /// One substep of the default scheme (see the module docs), the cross-port leakage driven
    /// by `leakage_pressure_difference_pa` (see [`mid_step_pressure_difference`]).
    /// `valves_closed`: both flow-control valves are closed and commanded closed, so their
    /// openings stay zero (most controllers and pump-only policies never open them).
    #[inline(always)]
    pub(crate) fn semi_implicit_step<const DEFAULT: bool>(
        &self,
        s: &PlantState,
        target: &Targets,
        h: f64,
        leakage_pressure_difference_pa: f64,
        valves_closed: bool,
    ) -> (PlantState, Dissipation) {
        let c = &self.circuit;
        let r = &self.relax;
        let mut n = *s;
        let (hp, hv, hs) = (r.pump_half, r.flow_control_half, r.shuttle_half);
        let delta_mid = s.displacement_fraction + (target.displacement - s.displacement_fraction) * hp;
        n.displacement_fraction += (target.displacement - s.displacement_fraction) * r.pump;
        let (wa_mid, wb_mid) = if valves_closed {
            (0.0, 0.0)
        } else {
            n.valve_opening_a += (target.valve[0] - s.valve_opening_a) * r.flow_control;
            n.valve_opening_b += (target.valve[1] - s.valve_opening_b) * r.flow_control;
            (
                s.valve_opening_a + (target.valve[0] - s.valve_opening_a) * hv,
                s.valve_opening_b + (target.valve[1] - s.valve_opening_b) * hv,
            )
        };
        let spool_target = c.spool_target(s.pressure_a_pa - s.pressure_b_pa, s.shuttle_spool, DEFAULT);
        let (spool_mid, spool_new) = if DEFAULT || c.spool_shuttle {
            (
                s.shuttle_spool + (spool_target - s.shuttle_spool) * hs,
                s.shuttle_spool + (spool_target - s.shuttle_spool) * r.shuttle,
            )
        } else {
            (spool_target, spool_target)
        };
        n.shuttle_spool = spool_new;
        let k0 = self.half_kick::<DEFAULT>(s.position_m, s.velocity_m_per_s, s.pressure_a_pa, s.pressure_b_pa);
        let v_half = s.velocity_m_per_s + k0.dv;
        // The drift's velocity: Verlet's v_½, or, if the first half kick stopped the rod, the mean
        // velocity over the substep of a rod that decelerates evenly to rest at the zero crossing
        // t_s = (h/2)·v/(v − v_overshoot) and then stays: v·t_s/(2h).
        let v_drift = if k0.overshoot_m_per_s != 0.0 {
            let v = s.velocity_m_per_s;
            0.25 * v * v / (v - k0.overshoot_m_per_s)
        } else {
            v_half
        };
        n.position_m = s.position_m + h * v_drift;
        let (va, vb) = c.volumes(s.position_m + r.half_substep_s * v_drift);
        let mut angle_mid = s.shaft_angle_rad;
        if !DEFAULT && c.ripple.0 != 0.0 {
            let turn = h * self.shaft_speed_rpm * std::f64::consts::TAU / 60.0;
            angle_mid += 0.5 * turn;
            n.shaft_angle_rad = (s.shaft_angle_rad + turn).rem_euclid(std::f64::consts::TAU);
        }
        let q_pump = c.pump_flow(self.full_pump_flow_m3_per_s, delta_mid, angle_mid, DEFAULT)
            - c.cross_port_flow(leakage_pressure_difference_pa);
        let shuttle_g = c.shuttle_conductances(spool_mid, s.pressure_a_pa, s.pressure_b_pa, DEFAULT);
        let node = |p: f64, volume: f64, q_explicit: f64, g_linear: f64| NodeStep {
            h_bulk: self.substep_bulk_modulus::<DEFAULT>(h, p),
            volume,
            p,
            q_explicit,
            g_linear,
        };
        let g_linear = |shuttle: f64, opening: f64| {
            if valves_closed {
                shuttle
            } else {
                shuttle + c.flow_control_conductance(opening)
            }
        };
        n.pressure_a_pa = solve_node(
            c,
            node(
                s.pressure_a_pa,
                va,
                q_pump - c.a1 * v_drift,
                g_linear(shuttle_g[0], wa_mid),
            ),
        );
        n.pressure_b_pa = solve_node(
            c,
            node(
                s.pressure_b_pa,
                vb,
                -q_pump + c.a2 * v_drift,
                g_linear(shuttle_g[1], wb_mid),
            ),
        );
        // While the rod slides, the second half kick integrates the law the first one linearized.
        let k1 = if k0.law.serves::<DEFAULT>(v_half, &c.friction) && c.in_range(n.position_m) {
            let applied = c.applied_force(n.pressure_a_pa, n.pressure_b_pa, self.external_force_n);
            self.linearized_half_kick::<DEFAULT>(k0.law, v_half, applied)
        } else {
            self.half_kick::<DEFAULT>(n.position_m, v_half, n.pressure_a_pa, n.pressure_b_pa)
        };
        let dv1 = if !k0.held_n.is_nan() && k1.held_n.is_nan() && v_half == 0.0 {
            k1.dv * self.share_after_breakaway(k0.held_n, &n)
        } else {
            k1.dv
        };
        n.velocity_m_per_s = v_half + dv1;
        let mut v_slid = v_drift;
        if k1.overshoot_m_per_s != 0.0 {
            let dx = travel_past_drift(r.half_substep_s, v_half, k1.overshoot_m_per_s);
            n.position_m += dx;
            // The lines take up the volume the piston swept.
            n.pressure_a_pa -= c.bulk_modulus_pa(n.pressure_a_pa) * c.a1 * dx / va;
            n.pressure_b_pa += c.bulk_modulus_pa(n.pressure_b_pa) * c.a2 * dx / vb;
            v_slid += dx / h;
        }
        let dissipation = Dissipation {
            friction_n: 0.5 * (k0.friction + k0.friction_slope * k0.dv + k1.friction + k1.friction_slope * k1.dv),
            sliding_velocity_m_per_s: v_slid,
            stop_damping_w: if k1.in_contact {
                c.end_stop(n.position_m, n.velocity_m_per_s).damping_power
            } else {
                0.0
            },
            in_contact: k0.in_contact || k1.in_contact,
            volumes: (va, vb),
            shuttle_conductances: shuttle_g,
        };
        n.filtered_pressure_a_pa += (n.pressure_a_pa - s.filtered_pressure_a_pa) * r.sensor_filter;
        n.filtered_pressure_b_pa += (n.pressure_b_pa - s.filtered_pressure_b_pa) * r.sensor_filter;
        (n, dissipation)
    }
}

impl Plant {
    /// A rod stuck at the start of the substep under the held force `held_start` [N] that broke
    /// away by its end `n`: the held force passed F_s at θ·h, θ = (F_s − |F_0|)/(|F_1| − |F_0|)
    /// by linear interpolation, and the net force has grown from zero since, so the rod gains
    /// (1 − θ) of the second half kick's velocity. Returns 1 − θ.
    #[inline(always)]
    fn share_after_breakaway(&self, held_start: f64, n: &PlantState) -> f64 {
        let c = &self.circuit;
        let held_end = c.applied_force(n.pressure_a_pa, n.pressure_b_pa, self.external_force_n)
            + c.end_stop(n.position_m, 0.0).force;
        let (f0, f1) = (held_start.abs(), held_end.abs());
        let limit = c.friction.breakaway(FrictionLaw::direction(0.0, held_end));
        if f1 > f0 {
            1.0 - clamp((limit - f0) / (f1 - f0), 0.0, 1.0)
        } else {
            1.0
        }
    }
}

/// How much farther than the drift a rod travelled that the second half kick stopped [m]. Its
/// velocity, taken as linear over each half substep (`half_substep_s` = h/2), would have gone
/// on from v_½ to the overshoot v_o, and the drift moved it by v_½ over the substep; it stopped
/// at τ = (h/2)·v_½/(v_½ − v_o) after the middle instead. The difference of the second halves'
/// integrals is τ·v_½/2 − (h/4)·(v_½ + v_o) = (h/4)·v_o²/(v_½ − v_o).
#[inline(always)]
fn travel_past_drift(half_substep_s: f64, v_half: f64, overshoot: f64) -> f64 {
    0.5 * half_substep_s * overshoot * overshoot / (v_half - overshoot)
}

/// Solves `p' − p = kh·(q + g_lin·(P0 − p') − C_ext·p' + Q_cv(p') − Q_rv(p'))` with kh = h·β/V
/// exactly, for the check valve Q_cv = G_cv·max(0, P_open − p') and the relief valve
/// Q_rv = G_rv·max(0, p' − P_relief) of [`Circuit`]: the right side is monotone and piecewise
/// linear in p', so the root lies in the region where the linear candidate without check and
/// relief valve falls. The derivative the implicit step adds is that of each active branch,
/// its conductance.
///
/// Both sides are multiplied by V (no division by the volume), and the region is chosen by
/// comparing the candidate's numerator with the bound times its denominator (> 0), so that
/// only the final solution is divided out. At a region boundary both formulas give the bound.
#[inline(always)]
fn solve_node(c: &Circuit, n: NodeStep) -> f64 {
    let numerator = n.p * n.volume + n.h_bulk * (n.q_explicit + n.g_linear * c.charge);
    let denominator = n.volume + n.h_bulk * (n.g_linear + c.external_leakage);
    let (check_g, open_below) = c.check_valve();
    let (relief_g, setting) = c.relief_valve();
    let (numerator, denominator) = if numerator < open_below * denominator {
        let g = n.h_bulk * check_g;
        (numerator + g * open_below, denominator + g)
    } else if numerator > setting * denominator {
        let g = n.h_bulk * relief_g;
        (numerator + g * setting, denominator + g)
    } else {
        (numerator, denominator)
    };
    at_least(numerator / denominator, c.cavitation)
}

/// The pressure difference p_a − p_b at the middle of a substep for the cross-port leakage,
/// extrapolated from its value `at_start` and `previous` (at the start of the substep before, if
/// the period had one) as in the second-order Adams–Bashforth rule, Δp_½ ≈ Δp + (Δp − Δp_prev)/2.
///
/// The leakage couples the two pressure nodes, which are solved one by one, so it is explicit;
/// taken at the start of the substep it would be a first-order term, the largest part of the
/// pressure error against the reference. It is not stiff (β·C_ip·(1/V_a + 1/V_b) ≈ 13 1/s), so
/// the extrapolation is stable.
#[inline(always)]
fn mid_step_pressure_difference(at_start: f64, previous: Option<f64>) -> f64 {
    match previous {
        Some(previous) => at_start + 0.5 * (at_start - previous),
        None => at_start,
    }
}

/// φ1(z) = (e^z − 1)/z, the exponential-Euler weight (1 at z = 0).
#[inline(always)]
fn phi1(z: f64) -> f64 {
    if z.abs() < 0.05 {
        phi1_series(z)
    } else if z.abs() < EXP_ARGUMENT_LIMIT {
        exp_m1(z) / z
    } else {
        z.exp_m1() / z
    }
}

/// φ1 by its Taylor series to z⁵ for |z| < 0.05, where the remainder z⁶/5040 is below 4e-12;
/// evaluated in Estrin's form (three dependent multiply-adds instead of five).
#[inline(always)]
pub(crate) fn phi1_series(z: f64) -> f64 {
    let z2 = z * z;
    (1.0 + z * (1.0 / 2.0)) + z2 * ((1.0 / 6.0 + z * (1.0 / 24.0)) + z2 * (1.0 / 120.0 + z * (1.0 / 720.0)))
}
