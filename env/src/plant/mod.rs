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
//! τ_v·dw_k/dt = u_k − w_k
//! ```
//!
//! The model is written once, and each integrator and the bookkeeping are their own module:
//! - `circuit`: every flow and force of the equations above (read the physics there);
//! - `friction`: the Stribeck curve with true stiction (stick state and breakaway test);
//! - `semi_implicit`: the default fixed-cost scheme ([`Integrator::SemiImplicit`]);
//! - `rk4`: the reference, classical RK4 at a small step with the stick–slip switches located
//!   inside the step ([`Integrator::Rk4`]);
//! - `energy`: the energy account ([`EnergyAccount`]);
//! - `dispatch`: the semi-implicit period loop compiled for the CPU and model features at hand.

mod circuit;
mod dispatch;
mod energy;
mod friction;
mod rk4;
mod semi_implicit;
#[cfg(test)]
mod tests;

pub use circuit::{Flows, analytic_charge_ports};
pub use energy::EnergyAccount;

use circuit::Circuit;
use energy::PowerSums;
use semi_implicit::Relaxation;

use crate::params::PlantParams;
use serde::{Deserialize, Serialize};

/// Commands held over one control period (ZOH, DESIGN §2.4).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// Pump solenoid current [mA], positive extends; saturates at ±i_max.
    pub pump_current_ma: f64,
    /// Flow-control valve 4a command (opening fraction, clamped to [0, 1]; without effect on a
    /// circuit without flow-control valves).
    pub valve_a: f64,
    /// Flow-control valve 4b command (opening fraction, clamped to [0, 1]).
    pub valve_b: f64,
}

impl Command {
    /// The rule for every command that enters a simulation ([`crate::env::Env::step`] applies
    /// it): each entry finite; an error names the entry and its value. Finite values out of
    /// range are not errors: the current saturates and the openings are clamped.
    pub fn check_finite(&self) -> crate::error::Result<()> {
        for (field, value) in [
            ("pump_current_ma", self.pump_current_ma),
            ("valve_a", self.valve_a),
            ("valve_b", self.valve_b),
        ] {
            if !value.is_finite() {
                return Err(crate::error::EnvError::InvalidInput {
                    field,
                    value,
                    reason: "commands must be finite",
                });
            }
        }
        Ok(())
    }
}

/// The true state of the plant (SI, gauge pressures).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlantState {
    /// Rod position x [m], 0 = fully retracted.
    pub position_m: f64,
    /// Rod velocity v [m/s], positive extends; exactly 0 while the rod sticks.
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

impl PeriodSummary {
    /// The summary before the first substep from the state `s0`. A NaN pressure (only possible in
    /// a state set from outside) starts an empty range, as [`f64::min`] and [`f64::max`] would
    /// skip it.
    fn starting_at(s0: &PlantState) -> Self {
        let range = |p: f64| {
            if p.is_nan() {
                [f64::INFINITY, f64::NEG_INFINITY]
            } else {
                [p; 2]
            }
        };
        Self {
            pressure_a_range_pa: range(s0.pressure_a_pa),
            pressure_b_range_pa: range(s0.pressure_b_pa),
            ..Self::default()
        }
    }

    /// Widens the pressure ranges to `new` and counts a sign change of p_a − p_b. The integrators
    /// floor every new pressure at the cavitation pressure, so it is never NaN and plain
    /// comparisons give what [`f64::min`] and [`f64::max`] would.
    #[inline(always)]
    fn observe(&mut self, old: &PlantState, new: &PlantState) {
        let widen = |range: &mut [f64; 2], p: f64| {
            range[0] = if p < range[0] { p } else { range[0] };
            range[1] = if p > range[1] { p } else { range[1] };
        };
        widen(&mut self.pressure_a_range_pa, new.pressure_a_pa);
        widen(&mut self.pressure_b_range_pa, new.pressure_b_pa);
        let before = old.pressure_a_pa - old.pressure_b_pa;
        let after = new.pressure_a_pa - new.pressure_b_pa;
        self.pressure_crossings += u32::from(before * after < 0.0);
    }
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
    /// Explicit classical RK4 at ⌈dt / max_substep_s⌉ substeps with the stick–slip switches
    /// located inside them: the reference.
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

/// Default substep of the semi-implicit integrator [s]: 35 substeps per 50 Hz period (18 at
/// 100 Hz). The accuracy tests (`benchmarks/tests/numerics.rs`) pin it against the reference.
pub const DEFAULT_MAX_SUBSTEP_S: f64 = 5.75e-4;

/// Targets of the first-order actuators during one period.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Targets {
    /// Displacement fraction the pump approaches (after the dead zone).
    pub displacement: f64,
    /// Openings the flow-control valves approach.
    pub valve: [f64; 2],
}

/// The simulated circuit.
#[derive(Clone, Debug)]
pub struct Plant {
    params: PlantParams,
    circuit: Circuit,
    relax: Relaxation,
    state: PlantState,
    integrator: Integrator,
    shaft_speed_rpm: f64,
    /// Geometric pump flow at full displacement, D_max·n/60 [m³/s], kept with the shaft speed.
    full_pump_flow_m3_per_s: f64,
    external_force_n: f64,
    time_s: f64,
    energy: EnergyAccount,
    event_counts: EventCounts,
    /// The CPU runs the period loop compiled for x86-64-v3 (asked once per plant).
    vex_encoding: bool,
}

impl Plant {
    /// A plant at rest at `position_m` with the pump at zero and the line pressures at the
    /// static force balance (one line at charge pressure, the other carrying the load).
    pub fn new(params: PlantParams, position_m: f64) -> Self {
        let mut plant = Self {
            circuit: Circuit::new(&params),
            params,
            relax: Relaxation::default(),
            state: PlantState::default(),
            integrator: Integrator::default(),
            shaft_speed_rpm: 0.0,
            full_pump_flow_m3_per_s: 0.0,
            external_force_n: 0.0,
            time_s: 0.0,
            energy: EnergyAccount::default(),
            event_counts: EventCounts::default(),
            vex_encoding: dispatch::vex_encoding(),
        };
        plant.reset(position_m);
        plant
    }

    /// Puts the plant at rest at `position_m` (see [`Plant::new`]) and clears the energy account.
    pub fn reset(&mut self, position_m: f64) {
        let state = self.resting_state(position_m);
        self.set_state(state);
        self.set_shaft_speed_rpm(self.params.pump.shaft_speed_rpm);
        self.external_force_n = 0.0;
        self.time_s = 0.0;
        self.energy = EnergyAccount::default();
        self.event_counts = EventCounts::default();
    }

    /// The static equilibrium at `position_m`: v = 0, the pump at zero, the force balance
    /// A1·p_a − A2·p_b = m·g + F_ext with the lower line at charge pressure.
    pub fn resting_state(&self, position_m: f64) -> PlantState {
        let c = &self.circuit;
        let load = c.weight + self.external_force_n;
        let (pa, pb) = if load >= (c.a1 - c.a2) * c.charge {
            ((load + c.a2 * c.charge) / c.a1, c.charge)
        } else {
            (c.charge, (c.a1 * c.charge - load) / c.a2)
        };
        PlantState {
            position_m,
            pressure_a_pa: pa,
            pressure_b_pa: pb,
            filtered_pressure_a_pa: pa,
            filtered_pressure_b_pa: pb,
            shuttle_spool: c.spool_target(pa - pb, 0.0, false),
            ..PlantState::default()
        }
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
        self.full_pump_flow_m3_per_s = self.circuit.flow_per_rev * speed_rpm / 60.0;
    }

    /// The pump shaft speed [rpm].
    pub fn shaft_speed_rpm(&self) -> f64 {
        self.shaft_speed_rpm
    }

    /// Sets the external force F_ext [N] from now on (positive pushes the rod in).
    pub fn set_external_force_n(&mut self, force_n: f64) {
        self.external_force_n = force_n;
    }

    /// The external force F_ext [N].
    pub fn external_force_n(&self) -> f64 {
        self.external_force_n
    }

    /// The energy account since the last reset.
    pub fn energy(&self) -> &EnergyAccount {
        &self.energy
    }

    /// Periods with each safety event since the last reset.
    pub fn event_counts(&self) -> &EventCounts {
        &self.event_counts
    }

    /// Effective bulk modulus at gauge pressure `p` [Pa] (constant unless the entrained-air
    /// model is on, see [`crate::params::FluidParams::entrained_air_drop`]).
    pub fn bulk_modulus_pa(&self, p: f64) -> f64 {
        self.circuit.bulk_modulus_pa(p)
    }

    /// How far the valve in the shuttle's place (the shuttle, Hewett's valve or the P.O. valves)
    /// opens line A and B to the charge line at state `s`, each in [0, 1].
    pub fn charge_openings(&self, s: &PlantState) -> [f64; 2] {
        self.circuit.charge_openings(s)
    }

    /// All flows at state `s` (DESIGN §2.2).
    pub fn flows(&self, s: &PlantState) -> Flows {
        self.circuit.flows(s, self.full_pump_flow_m3_per_s)
    }

    /// Advances the plant by one control period `dt_s` with `command` held (ZOH). The command
    /// must be finite ([`Command::check_finite`], which [`crate::env::Env::step`] applies); the
    /// current saturates at ±i_max and the valve commands are clamped to [0, 1].
    pub fn advance(&mut self, command: &Command, dt_s: f64) -> PeriodSummary {
        debug_assert!(command.check_finite().is_ok(), "{command:?}");
        let target = Targets {
            displacement: self.params.pump_dead_zone(command.pump_current_ma),
            // A circuit without flow-control valves leaves their commands without effect.
            valve: if self.circuit.kind.has_flow_control_valves() {
                [command.valve_a.clamp(0.0, 1.0), command.valve_b.clamp(0.0, 1.0)]
            } else {
                [0.0; 2]
            },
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
        let mut summary = PeriodSummary::starting_at(&s0);
        // The state and the power sums live in locals for the period: the substep loop then
        // keeps them in registers instead of storing them through `self` every substep.
        let mut state = self.state;
        let mut sums = PowerSums::default();
        let period = Period {
            state: &mut state,
            sums: &mut sums,
            summary: &mut summary,
            target: &target,
            h,
            substeps,
        };
        if rk4 {
            self.rk4_period(period);
        } else {
            self.semi_implicit_period(period);
        }
        self.close_period(&sums, h, &s0, &state);
        self.state = state;
        let events = summary.events;
        self.time_s += dt_s;
        self.event_counts.end_stop += u32::from(events.end_stop);
        self.event_counts.relief += u32::from(events.relief);
        self.event_counts.cavitation += u32::from(events.cavitation);
        summary
    }
}

/// What a period loop works on.
pub(crate) struct Period<'a> {
    pub state: &'a mut PlantState,
    pub sums: &'a mut PowerSums,
    pub summary: &'a mut PeriodSummary,
    pub target: &'a Targets,
    /// Substep [s].
    pub h: f64,
    pub substeps: usize,
}

impl Plant {
    /// Time constant 1/(2π·f_c) of the analog pressure low-pass [s] (0 = no filter).
    fn sensor_filter_time_constant_s(&self) -> f64 {
        let fc = self.params.sensors.pressure_filter_cutoff_hz;
        if fc > 0.0 && fc.is_finite() {
            1.0 / (std::f64::consts::TAU * fc)
        } else {
            0.0
        }
    }
}
