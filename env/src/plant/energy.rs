//! The energy account of the circuit: every power of DESIGN §2.2's flows and forces, booked per
//! substep and integrated once per control period.
//!
//! ```text
//! input  = pump delivered − pump regenerated + P0·(Q_supplied − Q_returned) (Fig. 5.16: motoring
//!                                                                            regenerates)
//! losses = Σ_valves (p − P0)·Q + Σ_k p_k·C_ext·p_k + Δp·C_ip·Δp + (F_fric + b·v)·v + c_stop·v²
//!          + F_ext·v
//! stored = ½m·Δ(v²) + m·g·Δx + Σ_k ∫(V_k/β)·p_k dp_k + Δ(½k_stop·penetration²)
//! ```
//! and `input − losses − stored` ([`EnergyAccount::balance_residual_j`]) is zero for an exact
//! integration. A valve between a line and the charge line passes flow either way: whatever
//! enters a line from the charge line (check valves, and the make-up flow through the open
//! shuttle or a flow-control valve while the line is below P0) is supplied, whatever leaves a
//! line for it is returned, so both terms are non-negative and their sum is the gross exchange. Each power is integrated by the rectangle rule at the substep ends (the common
//! factor h applied once per period); the stored-energy changes that telescope over the substeps
//! are taken from the period's first and last state.

use super::circuit::at_least;
use super::{Plant, PlantState, StepEvents};
use serde::{Deserialize, Serialize};

/// Energy booked since the plant was built or reset [J]. All terms are non-negative except the
/// stored-energy changes; see [`EnergyAccount::balance_residual_j`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EnergyAccount {
    /// Hydraulic energy the pump delivered in pumping mode, ∫ max(0, (p_a − p_b)·Q_geo) dt.
    pub pump_delivered_j: f64,
    /// Energy the pump regenerated in motoring mode, ∫ max(0, −(p_a − p_b)·Q_geo) dt (Fig. 5.16).
    pub pump_regenerated_j: f64,
    /// Energy the charge line supplied, ∫ P0·Q_in dt, Q_in the flow into the lines through the
    /// check valves and through the shuttle and flow-control valves while a line is below P0
    /// (the make-up flow of Figs. 4.3–4.6).
    pub charge_supplied_j: f64,
    /// Energy returned to the charge line, ∫ P0·Q_out dt, Q_out the flow out of the lines
    /// through shuttle, flow-control and relief valves while a line is above P0.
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

/// The powers of one period's substeps, summed by [`Plant::book`] and turned into energy once per
/// period by [`Plant::close_period`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct PowerSums {
    pub pump_delivered_w: f64,
    pub pump_regenerated_w: f64,
    /// Flow from the charge line into the lines [m³/s] (times P0: the power supplied).
    pub supplied_flow_m3_per_s: f64,
    /// Flow from the lines to the charge line [m³/s].
    pub returned_flow_m3_per_s: f64,
    pub check_valve_loss_w: f64,
    pub shuttle_valve_loss_w: f64,
    pub flow_control_loss_w: f64,
    pub relief_loss_w: f64,
    pub leakage_loss_w: f64,
    pub friction_loss_w: f64,
    pub end_stop_loss_w: f64,
    /// Work compressing the oil, ∫ Σ (V/β)·p·dp, booked per substep [J].
    pub compression_j: f64,
}

/// The flows of one substep between the lines and the charge line, split by direction [m³/s].
#[derive(Clone, Copy, Debug, Default)]
struct ChargeExchange {
    /// Into the lines.
    supplied: f64,
    /// Out of the lines.
    returned: f64,
}

impl ChargeExchange {
    /// Books the flow `q` from a line to the charge line through a two-way valve (negative: the
    /// line draws make-up flow).
    #[inline(always)]
    fn add(&mut self, q: f64) {
        self.returned += at_least(q, 0.0);
        self.supplied += at_least(-q, 0.0);
    }
}

/// The dissipation of one substep that the energy account needs from the mechanics.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Dissipation {
    /// Friction force (Stribeck part) acting over the substep [N].
    pub friction_n: f64,
    /// The velocity friction and viscous damping work against over the substep [m/s]: the
    /// displacement of the substep over its length.
    pub sliding_velocity_m_per_s: f64,
    /// Power lost in the end-stop damper [W].
    pub stop_damping_w: f64,
    /// The rod touched an end stop.
    pub in_contact: bool,
    /// Line volumes (V_a, V_b) at the mid-substep position [m³].
    pub volumes: (f64, f64),
    /// The conductances of the valve in the shuttle's place that the pressure update used
    /// (at the mid-substep spool in the semi-implicit scheme), so that the booked flow is the
    /// one that flowed [m³/(s·Pa)].
    pub shuttle_conductances: [f64; 2],
}

impl Plant {
    /// Books the powers at the end of the substep `old → new` into `e` and reports its events.
    /// The check and relief valves are closed most of the time, so their flows (and the terms
    /// they enter) are formed only when open; skipping a zero term changes no sum (the sums are
    /// never −0). `DEFAULT`: the default model features ([`super::circuit::Circuit::default_features`]).
    #[inline(always)]
    pub(crate) fn book<const DEFAULT: bool>(
        &self,
        e: &mut PowerSums,
        old: &PlantState,
        new: &PlantState,
        dissipation: Dissipation,
    ) -> StepEvents {
        let c = &self.circuit;
        let p = [new.pressure_a_pa, new.pressure_b_pa];
        let above_charge = [p[0] - c.charge, p[1] - c.charge];
        let shuttle_g = dissipation.shuttle_conductances;
        let shuttle = [shuttle_g[0] * above_charge[0], shuttle_g[1] * above_charge[1]];
        let pump_flow = c.pump_flow(
            self.full_pump_flow_m3_per_s,
            new.displacement_fraction,
            new.shaft_angle_rad,
            DEFAULT,
        );
        let pump_power = (p[0] - p[1]) * pump_flow;
        if pump_power > 0.0 {
            e.pump_delivered_w += pump_power;
        } else if pump_power < 0.0 {
            e.pump_regenerated_w += -pump_power;
        }
        if p[0] < c.check_open_below || p[1] < c.check_open_below {
            let check = [c.check_flow(p[0]), c.check_flow(p[1])];
            e.supplied_flow_m3_per_s += check[0] + check[1];
            e.check_valve_loss_w += -above_charge[0] * check[0] - above_charge[1] * check[1];
        }
        let mut exchange = ChargeExchange::default();
        exchange.add(shuttle[0]);
        exchange.add(shuttle[1]);
        if new.valve_opening_a != 0.0 || new.valve_opening_b != 0.0 {
            let flow_control = [
                c.flow_control_conductance(new.valve_opening_a) * above_charge[0],
                c.flow_control_conductance(new.valve_opening_b) * above_charge[1],
            ];
            exchange.add(flow_control[0]);
            exchange.add(flow_control[1]);
            e.flow_control_loss_w += above_charge[0] * flow_control[0] + above_charge[1] * flow_control[1];
        }
        let relief_open = p[0] > c.relief_pressure || p[1] > c.relief_pressure;
        if relief_open {
            let relief = [c.relief_flow(p[0]), c.relief_flow(p[1])];
            exchange.returned += relief[0] + relief[1];
            e.relief_loss_w += above_charge[0] * relief[0] + above_charge[1] * relief[1];
        }
        e.returned_flow_m3_per_s += exchange.returned;
        e.supplied_flow_m3_per_s += exchange.supplied;
        e.shuttle_valve_loss_w += above_charge[0] * shuttle[0] + above_charge[1] * shuttle[1];
        let cross_port = c.cross_port_flow(p[0] - p[1]);
        e.leakage_loss_w +=
            (p[0] * c.external_leakage_flow(p[0]) + p[1] * c.external_leakage_flow(p[1])) + (p[0] - p[1]) * cross_port;
        let v = dissipation.sliding_velocity_m_per_s;
        e.friction_loss_w += (dissipation.friction_n + c.friction.viscous * v) * v;
        e.end_stop_loss_w += dissipation.stop_damping_w;
        let (va, vb) = dissipation.volumes;
        let compression = |volume: f64, p_old: f64, p_new: f64| {
            let p_mid = 0.5 * (p_old + p_new);
            let compliance = if DEFAULT || c.constant_bulk_modulus() {
                volume * c.inv_bulk_modulus
            } else {
                volume / c.bulk_modulus_pa(p_mid)
            };
            compliance * p_mid * (p_new - p_old)
        };
        e.compression_j += compression(va, old.pressure_a_pa, p[0]) + compression(vb, old.pressure_b_pa, p[1]);
        StepEvents {
            end_stop: dissipation.in_contact,
            relief: relief_open,
            cavitation: p[0] <= c.cavitation || p[1] <= c.cavitation,
        }
    }

    /// Books a period that went from `s0` to `s1` in substeps `h` into the energy account: the
    /// summed powers times h, and the stored-energy changes that telescope over the substeps
    /// (kinetic, potential, end-stop springs) together with the work against the held external
    /// force from the period's first and last state.
    pub(crate) fn close_period(&mut self, sums: &PowerSums, h: f64, s0: &PlantState, s1: &PlantState) {
        let c = &self.circuit;
        let e = &mut self.energy;
        e.pump_delivered_j += h * sums.pump_delivered_w;
        e.pump_regenerated_j += h * sums.pump_regenerated_w;
        e.charge_supplied_j += h * c.charge * sums.supplied_flow_m3_per_s;
        e.charge_returned_j += h * c.charge * sums.returned_flow_m3_per_s;
        e.check_valve_loss_j += h * sums.check_valve_loss_w;
        e.shuttle_valve_loss_j += h * sums.shuttle_valve_loss_w;
        e.flow_control_loss_j += h * sums.flow_control_loss_w;
        e.relief_loss_j += h * sums.relief_loss_w;
        e.leakage_loss_j += h * sums.leakage_loss_w;
        e.friction_loss_j += h * sums.friction_loss_w;
        e.end_stop_loss_j += h * sums.end_stop_loss_w;
        e.compression_j += sums.compression_j;
        let displacement_m = s1.position_m - s0.position_m;
        e.external_work_j += self.external_force_n * displacement_m;
        let (v0, v1) = (s0.velocity_m_per_s, s1.velocity_m_per_s);
        e.kinetic_change_j += 0.5 * c.mass * (v1 * v1 - v0 * v0);
        e.potential_change_j += c.weight * displacement_m;
        e.end_stop_spring_change_j += c.end_stop_energy_j(s1.position_m) - c.end_stop_energy_j(s0.position_m);
    }
}
