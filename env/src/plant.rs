//! The plant: the circuit of thesis Fig. 4.1 as a system of ODEs and its integrators.
//!
//! States (DESIGN §2.1): rod position x, velocity v, line pressures p_a (cap side) and p_b (rod
//! side), pump displacement fraction δ, shuttle spool s and flow-control valve openings w_a, w_b.
//!
//! ```text
//! m·dv/dt   = A1·p_a − A2·p_b − b·v − F_fric(v) − m·g − F_ext + F_stop(x, v)           (4.1)
//! (V_a/β)·dp_a/dt =  Q_p − A1·v − C_ext·p_a + Q_cv,a − Q_sh,a − Q_fcv,a − Q_rv,a        (4.5)
//! (V_b/β)·dp_b/dt = −Q_p + A2·v − C_ext·p_b + Q_cv,b − Q_sh,b − Q_fcv,b − Q_rv,b
//! Q_p = D_max·δ·n/60·(1 + ripple) − C_ip·(p_a − p_b)                                    (3.3b)
//! τ_p·dδ/dt = deadzone(i_cmd) − δ                                            (§7.1, Fig. 7.2)
//! ```
//! with the valve flows of DESIGN §2.2 (see [`Plant::flows`]).
//!
//! Two integrators ([`Integrator`]):
//! - [`Integrator::SemiImplicit`] (default, fixed cost): per substep h,
//!   1. the first-order states (pump displacement, spool, valve openings) advance exactly for
//!      their held targets, their mid-step values feeding the flows;
//!   2. half a velocity kick: an exponential-Euler step of m·dv/dt = F linearized in v,
//!      Δv = (h/2)·F/m·φ1((h/2)·∂F/∂v / m) with φ1(z) = (e^z − 1)/z — exact for the stiff slope
//!      of the regularized friction at standstill and stable on the falling Stribeck branch;
//!      in end-stop contact a linearly implicit step with the stop spring;
//!   3. the drift: x += h·v_½, and each pressure node by an implicit Euler step with the
//!      mid-step inflows, solved exactly for the piecewise-linear valve conductances (check,
//!      relief, shuttle, flow-control, leakage), so the stiff nodes (λ = β·G/V up to ~1e4 1/s)
//!      are stable at any step;
//!   4. the second half kick with the new pressures.
//!
//!   Kick–drift–kick is the Störmer–Verlet splitting: the hydraulic-mechanical mode (12–42 Hz)
//!   is neither damped nor excited by the scheme.
//! - [`Integrator::Rk4`]: classical explicit RK4 at a small step, the reference that the tests
//!   compare the default against (DESIGN §2.6, `benchmarks/tests/numerics.rs`).
//!
//! Every substep also books the energy account ([`EnergyAccount`]).

use crate::params::{PlantParams, ShuttleModel};
use serde::{Deserialize, Serialize};

/// Commands held over one control period (ZOH, DESIGN §2.4).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// Pump solenoid current [mA], positive extends; saturates at ±i_max.
    pub pump_current_ma: f64,
    /// Flow-control valve 4a command (opening fraction, clamped to [0, 1]).
    pub valve_a: f64,
    /// Flow-control valve 4b command (opening fraction, clamped to [0, 1]).
    pub valve_b: f64,
}

/// The true state of the plant (SI, gauge pressures).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlantState {
    /// Rod position x [m], 0 = fully retracted.
    pub position_m: f64,
    /// Rod velocity v [m/s], positive extends.
    pub velocity_m_per_s: f64,
    /// Line A (cap side) pressure p_a [Pa].
    pub pressure_a_pa: f64,
    /// Line B (rod side) pressure p_b [Pa].
    pub pressure_b_pa: f64,
    /// Pump displacement fraction δ ∈ [−1, 1].
    pub displacement_fraction: f64,
    /// Shuttle spool position s ∈ [−1, 1]; s > 0 opens line B to the charge line.
    pub shuttle_spool: f64,
    /// Flow-control valve 4a opening w_a ∈ [0, 1].
    pub valve_opening_a: f64,
    /// Flow-control valve 4b opening w_b ∈ [0, 1].
    pub valve_opening_b: f64,
    /// Pump shaft angle [rad] (for the flow ripple), wrapped to [0, 2π).
    pub shaft_angle_rad: f64,
    /// Output of the analog low-pass of pressure sensor A [Pa] (§5.1: π-filter), sampled by
    /// [`crate::sensors::Sensors`].
    pub filtered_pressure_a_pa: f64,
    /// Output of the analog low-pass of pressure sensor B [Pa].
    pub filtered_pressure_b_pa: f64,
}

/// All volume flows of the circuit at one instant [m³/s] (signs as in the module equations).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Flows {
    /// Geometric pump flow D_max·δ·n/60 (with ripple), B → A.
    pub pump_geometric: f64,
    /// Cross-port leakage C_ip·(p_a − p_b), A → B.
    pub cross_port_leakage: f64,
    /// Check valve flows from the charge line into line A and B.
    pub check: [f64; 2],
    /// Shuttle valve flows from line A and B to the charge line.
    pub shuttle: [f64; 2],
    /// Flow-control valve flows from line A and B to the charge line.
    pub flow_control: [f64; 2],
    /// Relief valve flows from line A and B to the charge line.
    pub relief: [f64; 2],
    /// Leakage of line A and B to the case drain.
    pub external_leakage: [f64; 2],
}

/// Energy booked since the plant was built or reset [J]. All terms are non-negative except the
/// stored-energy changes; see [`EnergyAccount::balance_residual_j`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EnergyAccount {
    /// Hydraulic energy the pump delivered in pumping mode, ∫ max(0, (p_a − p_b)·Q_geo) dt.
    pub pump_delivered_j: f64,
    /// Energy the pump regenerated in motoring mode, ∫ max(0, −(p_a − p_b)·Q_geo) dt (Fig. 5.16).
    pub pump_regenerated_j: f64,
    /// Energy the charge line supplied through the check valves, ∫ P0·Q_cv dt.
    pub charge_supplied_j: f64,
    /// Energy returned to the charge line through shuttle, flow-control and relief valves.
    pub charge_returned_j: f64,
    /// Throttling loss in the check valves.
    pub check_valve_loss_j: f64,
    /// Throttling loss in the shuttle valve.
    pub shuttle_valve_loss_j: f64,
    /// Throttling loss in the flow-control valves (the price of the virtual leakage).
    pub flow_control_loss_j: f64,
    /// Throttling loss in the relief valves.
    pub relief_loss_j: f64,
    /// Loss to cross-port and external leakage.
    pub leakage_loss_j: f64,
    /// Loss to Stribeck and viscous friction.
    pub friction_loss_j: f64,
    /// Loss in the end-stop dampers.
    pub end_stop_loss_j: f64,
    /// Work done against the external force, ∫ F_ext·v dt.
    pub external_work_j: f64,
    /// Work done compressing the oil, ∫ Σ (V/β)·p·dp.
    pub compression_j: f64,
    /// Kinetic energy change ½m(v² − v0²).
    pub kinetic_change_j: f64,
    /// Potential energy change m·g·(x − x0).
    pub potential_change_j: f64,
    /// Elastic energy change of the end-stop springs.
    pub end_stop_spring_change_j: f64,
}

impl EnergyAccount {
    /// Net energy put in: pump (delivered − regenerated) plus charge (supplied − returned).
    pub fn input_j(&self) -> f64 {
        self.pump_delivered_j - self.pump_regenerated_j + self.charge_supplied_j - self.charge_returned_j
    }

    /// Sum of all losses and of the work against the external force.
    pub fn losses_j(&self) -> f64 {
        self.check_valve_loss_j
            + self.shuttle_valve_loss_j
            + self.flow_control_loss_j
            + self.relief_loss_j
            + self.leakage_loss_j
            + self.friction_loss_j
            + self.end_stop_loss_j
            + self.external_work_j
    }

    /// Change of stored energy: kinetic, potential, compression and end-stop springs.
    pub fn stored_change_j(&self) -> f64 {
        self.kinetic_change_j + self.potential_change_j + self.compression_j + self.end_stop_spring_change_j
    }

    /// input − losses − stored change; zero for an exact integration.
    pub fn balance_residual_j(&self) -> f64 {
        self.input_j() - self.losses_j() - self.stored_change_j()
    }

    /// Gross energy throughput, the scale the residual is judged against.
    pub fn throughput_j(&self) -> f64 {
        self.pump_delivered_j + self.pump_regenerated_j + self.charge_supplied_j + self.charge_returned_j
    }
}

/// Safety events seen during one call of [`Plant::advance`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StepEvents {
    /// The rod touched an end stop.
    pub end_stop: bool,
    /// A relief valve opened (p_k > P_relief).
    pub relief: bool,
    /// A line pressure hit the cavitation floor.
    pub cavitation: bool,
}

/// What happened inside one control period, seen at every substep: the safety events and the
/// pressure excursions that a 50 Hz sample cannot resolve (limit cycles run at 12–42 Hz).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PeriodSummary {
    /// Safety events.
    pub events: StepEvents,
    /// Lowest and highest p_a during the period [Pa].
    pub pressure_a_range_pa: [f64; 2],
    /// Lowest and highest p_b during the period [Pa].
    pub pressure_b_range_pa: [f64; 2],
    /// How often the sign of p_a − p_b changed (the shuttle valve's switching, Fig. 4.12).
    pub pressure_crossings: u32,
}

impl StepEvents {
    /// True if any event occurred.
    pub fn any(&self) -> bool {
        self.end_stop || self.relief || self.cavitation
    }
    fn merge(&mut self, other: StepEvents) {
        self.end_stop |= other.end_stop;
        self.relief |= other.relief;
        self.cavitation |= other.cavitation;
    }
}

/// How [`Plant::advance`] integrates a control period.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Integrator {
    /// Fixed-cost linearly implicit scheme (the default); the period is cut into
    /// ⌈dt / max_substep_s⌉ equal substeps.
    SemiImplicit {
        /// Largest substep [s].
        max_substep_s: f64,
    },
    /// Explicit classical RK4 at ⌈dt / max_substep_s⌉ substeps: the reference.
    Rk4 {
        /// Largest substep [s].
        max_substep_s: f64,
    },
}

impl Default for Integrator {
    fn default() -> Self {
        Self::SemiImplicit {
            max_substep_s: DEFAULT_MAX_SUBSTEP_S,
        }
    }
}

/// Default substep of the semi-implicit integrator [s]: 40 substeps per 50 Hz period. The accuracy
/// tests (`tests/numerics.rs`) pin it against the reference.
pub const DEFAULT_MAX_SUBSTEP_S: f64 = 5e-4;

/// Quantities derived once from the parameters.
#[derive(Clone, Copy, Debug)]
struct Derived {
    a1: f64,
    a2: f64,
    stroke: f64,
    volume_a: f64,
    volume_b: f64,
    mass: f64,
    weight: f64,
    charge: f64,
    check_open_below: f64,
    flow_per_rev: f64,
}

impl Derived {
    fn new(p: &PlantParams) -> Self {
        Self {
            a1: p.cylinder.piston_area_m2(),
            a2: p.cylinder.annulus_area_m2(),
            stroke: p.cylinder.stroke_m,
            volume_a: p.lines.volume_a_m3,
            volume_b: p.lines.volume_b_m3,
            mass: p.load.moving_mass_kg(),
            weight: p.load.moving_mass_kg() * p.load.gravity_m_per_s2,
            charge: p.valves.charge_pressure_pa,
            check_open_below: p.valves.charge_pressure_pa - p.valves.check_valve_cracking_pressure_pa,
            flow_per_rev: p.pump.max_displacement_m3_per_rev,
        }
    }
}

impl Derived {
    /// (V_a, V_b) at position x, as [`PlantParams::chamber_volumes_m3`] without recomputing areas.
    fn volumes(&self, x: f64) -> (f64, f64) {
        let x = x.clamp(0.0, self.stroke);
        (self.volume_a + self.a1 * x, self.volume_b + self.a2 * (self.stroke - x))
    }
}

/// Exponential approach factors 1 − exp(−h/τ) of the first-order states for one substep.
#[derive(Clone, Copy, Debug, Default)]
struct Relaxation {
    substep_s: f64,
    pump: f64,
    shuttle: f64,
    flow_control: f64,
    sensor_filter: f64,
    pump_half: f64,
    shuttle_half: f64,
    flow_control_half: f64,
}

/// The simulated circuit.
#[derive(Clone, Debug)]
pub struct Plant {
    params: PlantParams,
    derived: Derived,
    relax: Relaxation,
    state: PlantState,
    integrator: Integrator,
    shaft_speed_rpm: f64,
    external_force_n: f64,
    time_s: f64,
    energy: EnergyAccount,
    event_counts: EventCounts,
}

/// Number of control periods in which each safety event occurred.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EventCounts {
    /// Periods with end-stop contact.
    pub end_stop: u32,
    /// Periods with a relief valve open.
    pub relief: u32,
    /// Periods with a line at the cavitation floor.
    pub cavitation: u32,
}

/// Forces on the rod and their slopes.
struct Forces {
    net: f64,
    /// ∂F/∂v of the dissipative terms that the implicit step treats implicitly (≤ 0).
    slope_v: f64,
    /// ∂F/∂x of the end-stop spring (≤ 0).
    slope_x: f64,
    friction: f64,
    /// ∂F_fric/∂v where positive (the part the implicit step uses), else 0.
    friction_slope: f64,
    /// ∂F/∂v of all velocity-dependent forces, unclipped (negative in the Stribeck region).
    slope_v_full: f64,
    stop_damping_power: f64,
    in_contact: bool,
}

/// The dissipation of one substep that the energy account needs from the mechanics.
#[derive(Clone, Copy, Debug)]
struct Dissipation {
    /// Friction force (Stribeck part) acting over the substep [N].
    friction_n: f64,
    /// Power lost in the end-stop damper [W].
    stop_damping_w: f64,
    /// The rod touched an end stop.
    in_contact: bool,
}

impl Plant {
    /// A plant at rest at `position_m` with the pump at zero and the line pressures at the
    /// static force balance (one line at charge pressure, the other carrying the load).
    pub fn new(params: PlantParams, position_m: f64) -> Self {
        let mut plant = Self {
            derived: Derived::new(&params),
            params,
            relax: Relaxation::default(),
            state: PlantState::default(),
            integrator: Integrator::default(),
            shaft_speed_rpm: params.pump.shaft_speed_rpm,
            external_force_n: 0.0,
            time_s: 0.0,
            energy: EnergyAccount::default(),
            event_counts: EventCounts::default(),
        };
        plant.reset(position_m);
        plant
    }

    /// Puts the plant at rest at `position_m` (see [`Plant::new`]) and clears the energy account.
    pub fn reset(&mut self, position_m: f64) {
        let state = self.resting_state(position_m);
        self.set_state(state);
        self.shaft_speed_rpm = self.params.pump.shaft_speed_rpm;
        self.external_force_n = 0.0;
        self.time_s = 0.0;
        self.energy = EnergyAccount::default();
        self.event_counts = EventCounts::default();
    }

    /// The static equilibrium at `position_m`: v = 0, the pump at zero, the force balance
    /// A1·p_a − A2·p_b = m·g + F_ext with the lower line at charge pressure.
    pub fn resting_state(&self, position_m: f64) -> PlantState {
        let d = &self.derived;
        let load = d.weight + self.external_force_n;
        let (pa, pb) = if load >= (d.a1 - d.a2) * d.charge {
            ((load + d.a2 * d.charge) / d.a1, d.charge)
        } else {
            (d.charge, (d.a1 * d.charge - load) / d.a2)
        };
        let mut state = PlantState {
            position_m,
            pressure_a_pa: pa,
            pressure_b_pa: pb,
            filtered_pressure_a_pa: pa,
            filtered_pressure_b_pa: pb,
            ..PlantState::default()
        };
        state.shuttle_spool = self.spool_target(&state);
        state
    }

    /// Replaces the state (e.g. to start from a recorded one).
    pub fn set_state(&mut self, state: PlantState) {
        self.state = state;
    }

    /// The current true state.
    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// The true parameters.
    pub fn params(&self) -> &PlantParams {
        &self.params
    }

    /// Simulated time since the last reset [s].
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Chooses the integrator.
    pub fn set_integrator(&mut self, integrator: Integrator) {
        self.integrator = integrator;
    }

    /// Sets the pump shaft speed n [rpm] from now on (e.g. the step of Fig. 7.12).
    pub fn set_shaft_speed_rpm(&mut self, speed_rpm: f64) {
        self.shaft_speed_rpm = speed_rpm;
    }

    /// The pump shaft speed [rpm].
    pub fn shaft_speed_rpm(&self) -> f64 {
        self.shaft_speed_rpm
    }

    /// Sets the external force F_ext [N] from now on (positive pushes the rod in).
    pub fn set_external_force_n(&mut self, force_n: f64) {
        self.external_force_n = force_n;
    }

    /// The energy account since the last reset.
    pub fn energy(&self) -> &EnergyAccount {
        &self.energy
    }

    /// Periods with each safety event since the last reset.
    pub fn event_counts(&self) -> &EventCounts {
        &self.event_counts
    }

    /// Advances the plant by one control period `dt_s` with `command` held (ZOH). Non-finite
    /// command entries are treated as zero; the current saturates at ±i_max and the valve
    /// commands are clamped to [0, 1].
    pub fn advance(&mut self, command: &Command, dt_s: f64) -> PeriodSummary {
        let finite = |x: f64| if x.is_finite() { x } else { 0.0 };
        let target = Targets {
            displacement: self.params.pump_dead_zone(finite(command.pump_current_ma)),
            valve: [
                finite(command.valve_a).clamp(0.0, 1.0),
                finite(command.valve_b).clamp(0.0, 1.0),
            ],
        };
        let (max_substep_s, rk4) = match self.integrator {
            Integrator::SemiImplicit { max_substep_s } => (max_substep_s, false),
            Integrator::Rk4 { max_substep_s } => (max_substep_s, true),
        };
        let substeps = (dt_s / max_substep_s).ceil().max(1.0) as usize;
        let h = dt_s / substeps as f64;
        if h != self.relax.substep_s {
            self.relax = self.relaxation(h);
        }
        let s0 = self.state;
        let mut summary = PeriodSummary {
            pressure_a_range_pa: [s0.pressure_a_pa; 2],
            pressure_b_range_pa: [s0.pressure_b_pa; 2],
            ..PeriodSummary::default()
        };
        for _ in 0..substeps {
            let old = self.state;
            let (new, dissipation) = if rk4 {
                let new = self.rk4_step(&old, &target, h);
                let f = self.forces(
                    new.position_m,
                    new.velocity_m_per_s,
                    new.pressure_a_pa,
                    new.pressure_b_pa,
                );
                let dissipation = Dissipation {
                    friction_n: f.friction,
                    stop_damping_w: f.stop_damping_power,
                    in_contact: f.in_contact,
                };
                (new, dissipation)
            } else {
                self.semi_implicit_step(&old, &target, h)
            };
            summary.events.merge(self.book(&old, &new, h, dissipation));
            summary.observe(&old, &new);
            self.state = new;
        }
        let events = summary.events;
        self.time_s += dt_s;
        self.event_counts.end_stop += u32::from(events.end_stop);
        self.event_counts.relief += u32::from(events.relief);
        self.event_counts.cavitation += u32::from(events.cavitation);
        summary
    }

    fn relaxation(&self, h: f64) -> Relaxation {
        let factor = |tau: f64| if tau > 0.0 { -(-h / tau).exp_m1() } else { 1.0 };
        let half = |tau: f64| if tau > 0.0 { -(-0.5 * h / tau).exp_m1() } else { 1.0 };
        Relaxation {
            substep_s: h,
            pump: factor(self.params.pump.time_constant_s),
            shuttle: factor(self.params.valves.shuttle_time_constant_s),
            flow_control: factor(self.params.valves.flow_control_time_constant_s),
            sensor_filter: factor(self.sensor_filter_time_constant_s()),
            pump_half: half(self.params.pump.time_constant_s),
            shuttle_half: half(self.params.valves.shuttle_time_constant_s),
            flow_control_half: half(self.params.valves.flow_control_time_constant_s),
        }
    }

    /// Time constant 1/(2π·f_c) of the analog pressure low-pass [s] (0 = no filter).
    fn sensor_filter_time_constant_s(&self) -> f64 {
        let fc = self.params.sensors.pressure_filter_cutoff_hz;
        if fc > 0.0 && fc.is_finite() {
            1.0 / (std::f64::consts::TAU * fc)
        } else {
            0.0
        }
    }

    /// Effective bulk modulus at gauge pressure `p` [Pa] (constant unless the entrained-air
    /// model is on, see [`crate::params::FluidParams::entrained_air_drop`]).
    pub fn bulk_modulus_pa(&self, p: f64) -> f64 {
        let f = &self.params.fluid;
        if f.entrained_air_drop == 0.0 {
            f.bulk_modulus_pa
        } else {
            f.bulk_modulus_pa * (1.0 - f.entrained_air_drop * (-p.max(0.0) / f.entrained_air_pressure_scale_pa).exp())
        }
    }

    /// Spool position the pressure difference drives the shuttle towards (spool model), or the
    /// switch position itself (ideal model).
    fn spool_target(&self, s: &PlantState) -> f64 {
        let dp = s.pressure_a_pa - s.pressure_b_pa;
        match self.params.valves.shuttle_model {
            ShuttleModel::Spool => (dp / self.params.valves.shuttle_full_shift_pressure_pa).clamp(-1.0, 1.0),
            ShuttleModel::Ideal => {
                if dp > 0.0 {
                    1.0
                } else if dp < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            }
        }
    }

    /// Shuttle conductances (to charge) of line A and B [m³/(s·Pa)] at spool position `spool`.
    ///
    /// Spool: opening_b = max(0, (s − s0)/(1 − s0)), opening_a = max(0, (−s − s0)/(1 − s0)).
    /// Ideal (Eq. 4.5): the lower line fully open, i.e. the spool model with s = ±1, s0 = 0.
    fn shuttle_conductances(&self, spool: f64) -> [f64; 2] {
        let v = &self.params.valves;
        let g_on = 1.0 / v.shuttle_on_resistance_pa_s_per_m3;
        let s0 = match v.shuttle_model {
            ShuttleModel::Spool => v.shuttle_overlap,
            ShuttleModel::Ideal => 0.0,
        };
        let opening = |s: f64| ((s - s0) / (1.0 - s0)).clamp(0.0, 1.0);
        [g_on * opening(-spool), g_on * opening(spool)]
    }

    /// Geometric pump flow B → A [m³/s] at displacement `delta` and shaft angle `angle`.
    fn pump_flow(&self, delta: f64, angle: f64) -> f64 {
        let q = self.derived.flow_per_rev * delta * self.shaft_speed_rpm / 60.0;
        let r = self.params.pump.flow_ripple_fraction;
        if r == 0.0 {
            q
        } else {
            q * (1.0 + r * (self.params.pump.piston_count * angle).sin())
        }
    }

    /// All flows at state `s` (DESIGN §2.2).
    pub fn flows(&self, s: &PlantState) -> Flows {
        let d = &self.derived;
        let v = &self.params.valves;
        let p = [s.pressure_a_pa, s.pressure_b_pa];
        let shuttle_g = self.shuttle_conductances(s.shuttle_spool);
        let opening = [s.valve_opening_a, s.valve_opening_b];
        let c_ext = self.params.lines.external_leakage_m3_per_s_pa;
        let per_line = |f: &dyn Fn(usize) -> f64| [f(0), f(1)];
        Flows {
            pump_geometric: self.pump_flow(s.displacement_fraction, s.shaft_angle_rad),
            cross_port_leakage: self.params.pump.cross_port_leakage_m3_per_s_pa * (p[0] - p[1]),
            check: per_line(&|k| v.check_valve_conductance_m3_per_s_pa * (d.check_open_below - p[k]).max(0.0)),
            shuttle: per_line(&|k| shuttle_g[k] * (p[k] - d.charge)),
            flow_control: per_line(&|k| v.flow_control_conductance_m3_per_s_pa * opening[k] * (p[k] - d.charge)),
            relief: per_line(&|k| v.relief_conductance_m3_per_s_pa * (p[k] - v.relief_pressure_pa).max(0.0)),
            external_leakage: per_line(&|k| c_ext * p[k]),
        }
    }

    /// Forces on the rod at (x, v) with line pressures `pa`, `pb`.
    fn forces(&self, x: f64, v: f64, pa: f64, pb: f64) -> Forces {
        let d = &self.derived;
        let f = &self.params.friction;
        let c = &self.params.cylinder;
        let scale = if v < 0.0 { f.retraction_scale } else { 1.0 };
        let (fs, fc) = (f.static_friction_n * scale, f.coulomb_friction_n * scale);
        let ratio = v / f.stribeck_velocity_m_per_s;
        // Past these bounds the terms are below 1e-21 of their scale (e^(−50), 1 − tanh(20)
        // rounds to 1): skip the transcendental calls while the rod slides.
        let stribeck = if ratio * ratio < 50.0 {
            (-ratio * ratio).exp()
        } else {
            0.0
        };
        let level = fc + (fs - fc) * stribeck;
        let u = v / f.regularization_velocity_m_per_s;
        let sign = if u.abs() < 20.0 { u.tanh() } else { u.signum() };
        let friction = level * sign;
        let friction_slope = level * (1.0 - sign * sign) / f.regularization_velocity_m_per_s
            - (fs - fc) * stribeck * 2.0 * ratio / f.stribeck_velocity_m_per_s * sign;
        let b = f.viscous_friction_n_s_per_m;
        let (mut stop, mut slope_x, mut stop_damping_power, mut in_contact) = (0.0, 0.0, 0.0, false);
        let mut slope_v_full = -(b + friction_slope);
        let friction_slope = friction_slope.max(0.0);
        let mut slope_v = -(b + friction_slope);
        let penetration = if x < 0.0 {
            -x
        } else if x > c.stroke_m {
            c.stroke_m - x
        } else {
            0.0
        };
        if penetration != 0.0 {
            // Spring-damper pushing the rod back in range; it never pulls the rod into the stop.
            let push = c.end_stop_stiffness_n_per_m * penetration - c.end_stop_damping_n_s_per_m * v;
            if push * penetration > 0.0 {
                stop = push;
                slope_v -= c.end_stop_damping_n_s_per_m;
                slope_v_full -= c.end_stop_damping_n_s_per_m;
                stop_damping_power = c.end_stop_damping_n_s_per_m * v * v;
            }
            slope_x = -c.end_stop_stiffness_n_per_m;
            in_contact = true;
        }
        Forces {
            net: d.a1 * pa - d.a2 * pb - d.weight - self.external_force_n - b * v - friction + stop,
            slope_v,
            slope_x,
            friction,
            friction_slope,
            slope_v_full,
            stop_damping_power,
            in_contact,
        }
    }

    /// One substep of the default scheme (see the module docs).
    fn semi_implicit_step(&self, s: &PlantState, target: &Targets, h: f64) -> (PlantState, Dissipation) {
        let d = &self.derived;
        let v = &self.params.valves;
        let mut n = *s;
        let (hp, hv, hs) = (
            self.relax.pump_half,
            self.relax.flow_control_half,
            self.relax.shuttle_half,
        );
        let delta_mid = s.displacement_fraction + (target.displacement - s.displacement_fraction) * hp;
        let wa_mid = s.valve_opening_a + (target.valve[0] - s.valve_opening_a) * hv;
        let wb_mid = s.valve_opening_b + (target.valve[1] - s.valve_opening_b) * hv;
        n.displacement_fraction += (target.displacement - s.displacement_fraction) * self.relax.pump;
        n.valve_opening_a += (target.valve[0] - s.valve_opening_a) * self.relax.flow_control;
        n.valve_opening_b += (target.valve[1] - s.valve_opening_b) * self.relax.flow_control;
        let spool_target = self.spool_target(s);
        let spool_mid = match v.shuttle_model {
            ShuttleModel::Spool => s.shuttle_spool + (spool_target - s.shuttle_spool) * hs,
            ShuttleModel::Ideal => spool_target,
        };
        n.shuttle_spool = match v.shuttle_model {
            ShuttleModel::Spool => s.shuttle_spool + (spool_target - s.shuttle_spool) * self.relax.shuttle,
            ShuttleModel::Ideal => spool_target,
        };
        let kick = |f: &Forces, v0: f64, dt: f64| {
            if f.in_contact {
                dt * (f.net + dt * f.slope_x * v0) / (d.mass - dt * f.slope_v - dt * dt * f.slope_x)
            } else {
                dt * f.net / d.mass * phi1(dt * f.slope_v_full / d.mass)
            }
        };
        let f0 = self.forces(s.position_m, s.velocity_m_per_s, s.pressure_a_pa, s.pressure_b_pa);
        let dv1 = kick(&f0, s.velocity_m_per_s, 0.5 * h);
        let v_half = s.velocity_m_per_s + dv1;
        n.position_m = s.position_m + h * v_half;
        let (va, vb) = d.volumes(s.position_m + 0.5 * h * v_half);
        let mut angle_mid = s.shaft_angle_rad;
        if self.params.pump.flow_ripple_fraction != 0.0 {
            let turn = h * self.shaft_speed_rpm * std::f64::consts::TAU / 60.0;
            angle_mid += 0.5 * turn;
            n.shaft_angle_rad = (s.shaft_angle_rad + turn).rem_euclid(std::f64::consts::TAU);
        }
        let q_pump = self.pump_flow(delta_mid, angle_mid)
            - self.params.pump.cross_port_leakage_m3_per_s_pa * (s.pressure_a_pa - s.pressure_b_pa);
        let shuttle_g = self.shuttle_conductances(spool_mid);
        let g_fcv = v.flow_control_conductance_m3_per_s_pa;
        let node = |p: f64, volume: f64, q_explicit: f64, g_linear: f64| NodeStep {
            kh: h * self.bulk_modulus_pa(p) / volume,
            p,
            q_explicit,
            g_linear,
        };
        n.pressure_a_pa = self.solve_node(node(
            s.pressure_a_pa,
            va,
            q_pump - d.a1 * v_half,
            shuttle_g[0] + g_fcv * wa_mid,
        ));
        n.pressure_b_pa = self.solve_node(node(
            s.pressure_b_pa,
            vb,
            -q_pump + d.a2 * v_half,
            shuttle_g[1] + g_fcv * wb_mid,
        ));
        let f1 = self.forces(n.position_m, v_half, n.pressure_a_pa, n.pressure_b_pa);
        let dv2 = kick(&f1, v_half, 0.5 * h);
        n.velocity_m_per_s = v_half + dv2;
        let dissipation = Dissipation {
            friction_n: 0.5 * (f0.friction + f0.friction_slope * dv1 + f1.friction + f1.friction_slope * dv2),
            stop_damping_w: if f1.in_contact {
                self.params.cylinder.end_stop_damping_n_s_per_m * n.velocity_m_per_s * n.velocity_m_per_s
            } else {
                0.0
            },
            in_contact: f0.in_contact || f1.in_contact,
        };
        n.filtered_pressure_a_pa += (n.pressure_a_pa - s.filtered_pressure_a_pa) * self.relax.sensor_filter;
        n.filtered_pressure_b_pa += (n.pressure_b_pa - s.filtered_pressure_b_pa) * self.relax.sensor_filter;
        (n, dissipation)
    }

    /// Solves `p' − p = kh·(q + g_lin·(P0 − p') − C_ext·p' + Q_cv(p') − Q_rv(p'))` exactly: the
    /// right side is monotone and piecewise linear in p', so the root lies in the region where
    /// the linear candidate without check and relief valve falls.
    fn solve_node(&self, n: NodeStep) -> f64 {
        let d = &self.derived;
        let v = &self.params.valves;
        let numerator = n.p + n.kh * (n.q_explicit + n.g_linear * d.charge);
        let denominator = 1.0 + n.kh * (n.g_linear + self.params.lines.external_leakage_m3_per_s_pa);
        let mut p = numerator / denominator;
        if p < d.check_open_below {
            let g = n.kh * v.check_valve_conductance_m3_per_s_pa;
            p = (numerator + g * d.check_open_below) / (denominator + g);
        } else if p > v.relief_pressure_pa {
            let g = n.kh * v.relief_conductance_m3_per_s_pa;
            p = (numerator + g * v.relief_pressure_pa) / (denominator + g);
        }
        p.max(self.params.fluid.cavitation_pressure_pa)
    }

    /// Time derivative of the continuous states (for the RK4 reference).
    fn derivative(&self, s: &PlantState, target: &Targets) -> PlantState {
        let d = &self.derived;
        let pv = &self.params;
        let q = self.flows(s);
        let (va, vb) = d.volumes(s.position_m);
        let f = self.forces(s.position_m, s.velocity_m_per_s, s.pressure_a_pa, s.pressure_b_pa);
        let v = s.velocity_m_per_s;
        let q_pump = q.pump_geometric - q.cross_port_leakage;
        let net = |k: usize| q.check[k] - q.shuttle[k] - q.flow_control[k] - q.relief[k] - q.external_leakage[k];
        let floor = pv.fluid.cavitation_pressure_pa;
        let dp = |p: f64, rate: f64| if p <= floor && rate < 0.0 { 0.0 } else { rate };
        let tau_filter = self.sensor_filter_time_constant_s();
        let filter_rate = |p: f64, pf: f64| if tau_filter > 0.0 { (p - pf) / tau_filter } else { 0.0 };
        let spool_rate = match pv.valves.shuttle_model {
            ShuttleModel::Spool => (self.spool_target(s) - s.shuttle_spool) / pv.valves.shuttle_time_constant_s,
            ShuttleModel::Ideal => 0.0,
        };
        PlantState {
            position_m: v,
            velocity_m_per_s: f.net / d.mass,
            pressure_a_pa: dp(
                s.pressure_a_pa,
                self.bulk_modulus_pa(s.pressure_a_pa) / va * (q_pump - d.a1 * v + net(0)),
            ),
            pressure_b_pa: dp(
                s.pressure_b_pa,
                self.bulk_modulus_pa(s.pressure_b_pa) / vb * (-q_pump + d.a2 * v + net(1)),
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

    /// One classical RK4 substep.
    fn rk4_step(&self, s: &PlantState, target: &Targets, h: f64) -> PlantState {
        let k1 = self.derivative(s, target);
        let k2 = self.derivative(&axpy(s, &k1, h / 2.0), target);
        let k3 = self.derivative(&axpy(s, &k2, h / 2.0), target);
        let k4 = self.derivative(&axpy(s, &k3, h), target);
        let mut n = axpy(s, &k1, h / 6.0);
        n = axpy(&n, &k2, h / 3.0);
        n = axpy(&n, &k3, h / 3.0);
        n = axpy(&n, &k4, h / 6.0);
        if self.params.valves.shuttle_model == ShuttleModel::Ideal {
            n.shuttle_spool = self.spool_target(&n);
        }
        let floor = self.params.fluid.cavitation_pressure_pa;
        n.pressure_a_pa = n.pressure_a_pa.max(floor);
        n.pressure_b_pa = n.pressure_b_pa.max(floor);
        n.shaft_angle_rad = n.shaft_angle_rad.rem_euclid(std::f64::consts::TAU);
        if self.sensor_filter_time_constant_s() == 0.0 {
            n.filtered_pressure_a_pa = n.pressure_a_pa;
            n.filtered_pressure_b_pa = n.pressure_b_pa;
        }
        n
    }

    /// Books the energy of the substep `old → new` and reports its events.
    fn book(&mut self, old: &PlantState, new: &PlantState, h: f64, dissipation: Dissipation) -> StepEvents {
        let d = self.derived;
        let q = self.flows(new);
        let p = [new.pressure_a_pa, new.pressure_b_pa];
        let v = new.velocity_m_per_s;
        let mut e = self.energy;
        let pump_power = (p[0] - p[1]) * q.pump_geometric;
        e.pump_delivered_j += h * pump_power.max(0.0);
        e.pump_regenerated_j += h * (-pump_power).max(0.0);
        #[allow(clippy::needless_range_loop)] // k indexes four per-line arrays at once
        for k in 0..2 {
            e.charge_supplied_j += h * d.charge * q.check[k];
            e.charge_returned_j += h * d.charge * (q.shuttle[k] + q.flow_control[k] + q.relief[k]);
            e.check_valve_loss_j += h * (d.charge - p[k]) * q.check[k];
            e.shuttle_valve_loss_j += h * (p[k] - d.charge) * q.shuttle[k];
            e.flow_control_loss_j += h * (p[k] - d.charge) * q.flow_control[k];
            e.relief_loss_j += h * (p[k] - d.charge) * q.relief[k];
            e.leakage_loss_j += h * p[k] * q.external_leakage[k];
        }
        e.leakage_loss_j += h * (p[0] - p[1]) * q.cross_port_leakage;
        e.friction_loss_j += h * (dissipation.friction_n + self.params.friction.viscous_friction_n_s_per_m * v) * v;
        e.end_stop_loss_j += h * dissipation.stop_damping_w;
        e.external_work_j += h * self.external_force_n * v;
        e.kinetic_change_j += 0.5 * d.mass * (v * v - old.velocity_m_per_s * old.velocity_m_per_s);
        e.potential_change_j += d.weight * (new.position_m - old.position_m);
        let (va, vb) = d.volumes(0.5 * (old.position_m + new.position_m));
        for (volume, p_old, p_new) in [(va, old.pressure_a_pa, p[0]), (vb, old.pressure_b_pa, p[1])] {
            let p_mid = 0.5 * (p_old + p_new);
            e.compression_j += volume / self.bulk_modulus_pa(p_mid) * p_mid * (p_new - p_old);
        }
        let spring = |x: f64| {
            let c = &self.params.cylinder;
            let pen = if x < 0.0 { -x } else { (x - c.stroke_m).max(0.0) };
            0.5 * c.end_stop_stiffness_n_per_m * pen * pen
        };
        e.end_stop_spring_change_j += spring(new.position_m) - spring(old.position_m);
        self.energy = e;
        let relief = self.params.valves.relief_pressure_pa;
        let floor = self.params.fluid.cavitation_pressure_pa;
        StepEvents {
            end_stop: dissipation.in_contact,
            relief: p.iter().any(|&pk| pk > relief),
            cavitation: p.iter().any(|&pk| pk <= floor),
        }
    }
}

impl PeriodSummary {
    fn observe(&mut self, old: &PlantState, new: &PlantState) {
        let widen = |range: &mut [f64; 2], p: f64| {
            range[0] = range[0].min(p);
            range[1] = range[1].max(p);
        };
        widen(&mut self.pressure_a_range_pa, new.pressure_a_pa);
        widen(&mut self.pressure_b_range_pa, new.pressure_b_pa);
        let before = old.pressure_a_pa - old.pressure_b_pa;
        let after = new.pressure_a_pa - new.pressure_b_pa;
        self.pressure_crossings += u32::from(before * after < 0.0);
    }
}

/// Targets of the first-order actuators during one period.
#[derive(Clone, Copy, Debug)]
struct Targets {
    displacement: f64,
    valve: [f64; 2],
}

/// The data of one implicit pressure-node update.
struct NodeStep {
    /// h·β/V [Pa/m³].
    kh: f64,
    /// Pressure at the start of the substep [Pa].
    p: f64,
    /// Explicit inflow (pump, cylinder, cross-port leakage) [m³/s].
    q_explicit: f64,
    /// Conductance to the charge line of shuttle and flow-control valve [m³/(s·Pa)].
    g_linear: f64,
}

/// φ1(z) = (e^z − 1)/z, the exponential-Euler weight (1 at z = 0).
fn phi1(z: f64) -> f64 {
    if z.abs() < 0.05 {
        // Taylor series to z⁵; the remainder z⁶/5040 is below 4e-12 here.
        1.0 + z * (1.0 / 2.0 + z * (1.0 / 6.0 + z * (1.0 / 24.0 + z * (1.0 / 120.0 + z / 720.0))))
    } else {
        z.exp_m1() / z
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
