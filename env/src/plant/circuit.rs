//! The circuit's equations (DESIGN §2.2, thesis Fig. 4.1, and the circuits of §4.2 it is compared
//! with), written once: every valve's flow, the pump flow, the forces on the rod and the line
//! volumes. Both integrators evaluate the model
//! through these functions; where the semi-implicit scheme solves a pressure node implicitly it
//! uses the same conductances and opening pressures ([`Circuit::check_valve`],
//! [`Circuit::relief_valve`]).
//!
//! ```text
//! m·dv/dt = A1·p_a − A2·p_b − m·g − F_ext − b·v − F_fric(v) + F_stop(x, v)          (4.1)
//! (V_a/β)·dp_a/dt =  Q_p − A1·v − C_ext·p_a + Q_cv,a − Q_sh,a − Q_fcv,a − Q_rv,a     (4.5)
//! (V_b/β)·dp_b/dt = −Q_p + A2·v − C_ext·p_b + Q_cv,b − Q_sh,b − Q_fcv,b − Q_rv,b
//! V_a = V_line,a + A1·x,   V_b = V_line,b + A2·(L − x)
//! Q_p     = D_max·δ·n/60·(1 + ripple) − C_ip·(p_a − p_b)                             (3.3b)
//! Q_cv,k  = G_cv·max(0, P0 − p_crack − p_k)                              check valves 3a/3b
//! Q_fcv,k = G_fcv·w_k·(p_k − P0)                                 flow-control valves 4a/4b
//! Q_rv,k  = G_rv·max(0, p_k − P_relief)                                 relief valves 5a/5b
//! Q_sh,k  = opening_k(s)·(p_k − P0)/R_on                                    shuttle valve
//! opening_b = max(0, (s − s0)/(1 − s0)),  opening_a = max(0, (−s − s0)/(1 − s0))
//! τ_s·ds/dt = clamp((p_a − p_b)/Δp_s, −1, 1) − s     (spool; the ideal shuttle of Eq. 4.5 is
//!                                                       s = sign(p_a − p_b), s0 = 0)
//! F_stop  = k_stop·penetration − c_stop·v, pushing only          end stops at x = 0 and x = L
//! ```
//! The valve in the shuttle's place (Q_sh) depends on the circuit ([`CircuitKind`]); the
//! circuits without the flow-control valves have G_fcv = 0:
//! ```text
//! hewett (Fig. 2.5):     2-position spool, no overlap and no centre:
//!                        opening_b = max(0, s), opening_a = max(0, −s), τ_s·ds/dt = target − s,
//!                        target = sign(p_a − p_b) while |p_a − p_b| > Δp_s, else the end the
//!                        spool is nearer to (the spool stays where the pilot last pushed it)
//! po-ideal (Fig. 4.10):  opening_b = clamp((p_a − P01)/Δp_po, 0, 1),
//!                        opening_a = clamp((p_b − P01)/Δp_po, 0, 1)
//! po-common (Fig. 4.11): opening_b = clamp((p_a − p_b/α − P0)/Δp_po, 0, 1),
//!                        opening_a = clamp((p_b − p_a/α − P0)/Δp_po, 0, 1)
//! Q_po,k = opening_k·(p_k − P0)/R_po                       P.O. valves opened by their pilots
//! ```
//! The P.O. valves have no opening dynamics (§4.2 neglects them); their check function is the
//! check valves 3a/3b.
//! The friction law F_fric is [`super::friction`]; β(p) is [`Circuit::bulk_modulus_pa`].

use super::friction::FrictionLaw;
use crate::params::{CircuitKind, PlantParams, ShuttleModel};

/// The circuit's constants, derived once from the parameters, and its equations. Products and
/// reciprocals of parameters are kept so that the substep multiplies instead of dividing (each
/// differs from the quotient it replaces by at most one rounding).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Circuit {
    /// A1 [m²].
    pub a1: f64,
    /// A2 [m²].
    pub a2: f64,
    /// L [m].
    pub stroke: f64,
    /// V_line,a, V_line,b [m³].
    pub line_volume: [f64; 2],
    /// m [kg].
    pub mass: f64,
    /// 1/m [1/kg].
    pub inv_mass: f64,
    /// m·g [N].
    pub weight: f64,
    /// P0 [Pa].
    pub charge: f64,
    /// P0 − p_crack: the check valves open below it [Pa].
    pub check_open_below: f64,
    /// G_cv [m³/(s·Pa)].
    pub check_conductance: f64,
    /// P_relief [Pa].
    pub relief_pressure: f64,
    /// G_rv [m³/(s·Pa)].
    pub relief_conductance: f64,
    /// G_fcv [m³/(s·Pa)].
    pub flow_control_conductance: f64,
    /// C_ext [m³/(s·Pa)].
    pub external_leakage: f64,
    /// C_ip [m³/(s·Pa)].
    pub cross_port_leakage: f64,
    /// D_max [m³/rev].
    pub flow_per_rev: f64,
    /// Flow ripple amplitude (fraction of the mean flow) and piston count.
    pub ripple: (f64, f64),
    /// The circuit.
    pub kind: CircuitKind,
    /// The valve in the shuttle's place has spool dynamics (the spool shuttle and Hewett's valve;
    /// else the ideal switch of Eq. 4.5, or the P.O. valves without a spool).
    pub spool_shuttle: bool,
    /// P.O. valves: the pilot reference (P01 of `po-ideal`, P0 of `po-common`) [Pa].
    pub po_reference: f64,
    /// P.O. valves: the line pressure's weight in the opening condition (1/α of `po-common`,
    /// 0 for `po-ideal`).
    pub po_line_weight: f64,
    /// P.O. valves: 1/Δp_po [1/Pa].
    pub inv_po_full_opening_pressure: f64,
    /// P.O. valves: 1/R_po [m³/(s·Pa)].
    pub po_on_conductance: f64,
    /// 1/Δp_s [1/Pa].
    pub inv_shuttle_shift_pressure: f64,
    /// 1/R_on [m³/(s·Pa)].
    pub shuttle_on_conductance: f64,
    /// Spool overlap s0 of the active shuttle model (0 for the ideal one).
    pub shuttle_overlap: f64,
    /// 1/(1 − s0).
    pub inv_shuttle_span: f64,
    /// β [Pa] (the air-free value when the entrained-air model is on).
    pub bulk_modulus: f64,
    /// 1/β [1/Pa].
    pub inv_bulk_modulus: f64,
    /// Entrained-air drop r and pressure scale p_air [Pa] (r = 0: constant β).
    pub entrained_air: (f64, f64),
    /// Cavitation floor of the line pressures [Pa].
    pub cavitation: f64,
    /// End-stop stiffness [N/m] and damping [N·s/m].
    pub end_stop: (f64, f64),
    /// The friction law.
    pub friction: FrictionLaw,
}

/// The end stops' push on the rod at one state (zero in range).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct EndStop {
    /// F_stop [N].
    pub force: f64,
    /// ∂F_stop/∂x [N/m] while the rod is past a stop (−k_stop), else 0.
    pub slope_x: f64,
    /// ∂F_stop/∂v [N·s/m] while the damper pushes (−c_stop), else 0.
    pub slope_v: f64,
    /// Power lost in the damper [W].
    pub damping_power: f64,
    /// The rod is past a stop.
    pub in_contact: bool,
}

impl Circuit {
    pub fn new(p: &PlantParams) -> Self {
        let v = &p.valves;
        let kind = v.circuit;
        let spool_shuttle = match kind {
            CircuitKind::Shuttle => v.shuttle_model == ShuttleModel::Spool,
            CircuitKind::Hewett => true,
            CircuitKind::PoIdeal | CircuitKind::PoCommon => false,
        };
        let shuttle_overlap = if kind == CircuitKind::Shuttle && spool_shuttle {
            v.shuttle_overlap
        } else {
            0.0
        };
        let (po_reference, po_line_weight) = match kind {
            CircuitKind::PoIdeal => (v.po_reference_pressure_pa, 0.0),
            _ => (v.charge_pressure_pa, 1.0 / v.po_pilot_area_ratio),
        };
        let mass = p.load.moving_mass_kg();
        Self {
            a1: p.cylinder.piston_area_m2(),
            a2: p.cylinder.annulus_area_m2(),
            stroke: p.cylinder.stroke_m,
            line_volume: [p.lines.volume_a_m3, p.lines.volume_b_m3],
            mass,
            inv_mass: 1.0 / mass,
            weight: mass * p.load.gravity_m_per_s2,
            charge: v.charge_pressure_pa,
            check_open_below: v.charge_pressure_pa - v.check_valve_cracking_pressure_pa,
            check_conductance: v.check_valve_conductance_m3_per_s_pa,
            relief_pressure: v.relief_pressure_pa,
            relief_conductance: v.relief_conductance_m3_per_s_pa,
            flow_control_conductance: if kind.has_flow_control_valves() {
                v.flow_control_conductance_m3_per_s_pa
            } else {
                0.0
            },
            external_leakage: p.lines.external_leakage_m3_per_s_pa,
            cross_port_leakage: p.pump.cross_port_leakage_m3_per_s_pa,
            flow_per_rev: p.pump.max_displacement_m3_per_rev,
            ripple: (p.pump.flow_ripple_fraction, p.pump.piston_count),
            kind,
            spool_shuttle,
            po_reference,
            po_line_weight,
            inv_po_full_opening_pressure: 1.0 / v.po_full_opening_pressure_pa,
            po_on_conductance: 1.0 / v.po_on_resistance_pa_s_per_m3,
            inv_shuttle_shift_pressure: 1.0 / v.shuttle_full_shift_pressure_pa,
            shuttle_on_conductance: 1.0 / v.shuttle_on_resistance_pa_s_per_m3,
            shuttle_overlap,
            inv_shuttle_span: 1.0 / (1.0 - shuttle_overlap),
            bulk_modulus: p.fluid.bulk_modulus_pa,
            inv_bulk_modulus: 1.0 / p.fluid.bulk_modulus_pa,
            entrained_air: (p.fluid.entrained_air_drop, p.fluid.entrained_air_pressure_scale_pa),
            cavitation: p.fluid.cavitation_pressure_pa,
            end_stop: (
                p.cylinder.end_stop_stiffness_n_per_m,
                p.cylinder.end_stop_damping_n_s_per_m,
            ),
            friction: FrictionLaw::new(&p.friction),
        }
    }

    /// β does not depend on the pressure (no entrained air).
    pub fn constant_bulk_modulus(&self) -> bool {
        self.entrained_air.0 == 0.0
    }

    /// The parameters use only the default model features (the shuttle circuit with the spool
    /// shuttle, no flow ripple, constant β, stiction), for which the substep loop is compiled
    /// without their run-time checks.
    pub fn default_features(&self) -> bool {
        self.constant_bulk_modulus()
            && self.kind == CircuitKind::Shuttle
            && self.spool_shuttle
            && self.ripple.0 == 0.0
            && self.friction.stiction
    }

    /// 0 ≤ x ≤ L.
    #[inline(always)]
    pub fn in_range(&self, x: f64) -> bool {
        (0.0..=self.stroke).contains(&x)
    }

    /// (V_a, V_b) at position x (clamped to the stroke).
    #[inline(always)]
    pub fn volumes(&self, x: f64) -> (f64, f64) {
        let x = clamp(x, 0.0, self.stroke);
        (
            self.line_volume[0] + self.a1 * x,
            self.line_volume[1] + self.a2 * (self.stroke - x),
        )
    }

    /// Effective bulk modulus at gauge pressure `p` [Pa]: β·(1 − r·e^(−max(p, 0)/p_air)).
    pub fn bulk_modulus_pa(&self, p: f64) -> f64 {
        let (drop, scale) = self.entrained_air;
        if drop == 0.0 {
            self.bulk_modulus
        } else {
            self.bulk_modulus * (1.0 - drop * (-p.max(0.0) / scale).exp())
        }
    }

    /// The net force on the rod apart from friction, viscous damping and end stops,
    /// A1·p_a − A2·p_b − m·g − F_ext [N].
    #[inline(always)]
    pub fn applied_force(&self, pa: f64, pb: f64, external_force_n: f64) -> f64 {
        self.a1 * pa - self.a2 * pb - (self.weight + external_force_n)
    }

    /// The end stops' spring-damper at (x, v): it pushes the rod back in range and never pulls it
    /// into a stop.
    #[inline(always)]
    pub fn end_stop(&self, x: f64, v: f64) -> EndStop {
        let penetration = if x < 0.0 {
            -x
        } else if x > self.stroke {
            self.stroke - x
        } else {
            return EndStop::default();
        };
        let (k, c) = self.end_stop;
        let push = k * penetration - c * v;
        let pushing = push * penetration > 0.0;
        EndStop {
            force: if pushing { push } else { 0.0 },
            slope_x: -k,
            slope_v: if pushing { -c } else { 0.0 },
            damping_power: if pushing { c * v * v } else { 0.0 },
            in_contact: true,
        }
    }

    /// Elastic energy of the end-stop spring at x [J].
    pub fn end_stop_energy_j(&self, x: f64) -> f64 {
        let penetration = if x < 0.0 { -x } else { at_least(x - self.stroke, 0.0) };
        0.5 * self.end_stop.0 * penetration * penetration
    }

    /// Geometric pump flow B → A [m³/s] at displacement `delta` and shaft angle `angle`, given
    /// the full-displacement flow D_max·n/60. `default_features`: the ripple is known to be off.
    #[inline(always)]
    pub fn pump_flow(&self, full_flow: f64, delta: f64, angle: f64, default_features: bool) -> f64 {
        let q = full_flow * delta;
        if !default_features && self.ripple.0 != 0.0 {
            q * (1.0 + self.ripple.0 * (self.ripple.1 * angle).sin())
        } else {
            q
        }
    }

    /// Cross-port leakage A → B, C_ip·(p_a − p_b) [m³/s].
    #[inline(always)]
    pub fn cross_port_flow(&self, pressure_difference: f64) -> f64 {
        self.cross_port_leakage * pressure_difference
    }

    /// The check valve from the charge line into a line: conductance G_cv and the pressure below
    /// which it opens, Q_cv = G_cv·max(0, P_open − p).
    #[inline(always)]
    pub fn check_valve(&self) -> (f64, f64) {
        (self.check_conductance, self.check_open_below)
    }

    /// Check valve flow into a line at pressure `p` [m³/s].
    #[inline(always)]
    pub fn check_flow(&self, p: f64) -> f64 {
        let (g, open_below) = self.check_valve();
        g * at_least(open_below - p, 0.0)
    }

    /// The relief valve from a line to the charge line: conductance G_rv and its setting,
    /// Q_rv = G_rv·max(0, p − P_relief).
    #[inline(always)]
    pub fn relief_valve(&self) -> (f64, f64) {
        (self.relief_conductance, self.relief_pressure)
    }

    /// Relief valve flow out of a line at pressure `p` [m³/s].
    #[inline(always)]
    pub fn relief_flow(&self, p: f64) -> f64 {
        let (g, setting) = self.relief_valve();
        g * at_least(p - setting, 0.0)
    }

    /// Conductance to the charge line of the flow-control valve at opening `w` [m³/(s·Pa)]:
    /// Q_fcv = G_fcv·w·(p − P0).
    #[inline(always)]
    pub fn flow_control_conductance(&self, w: f64) -> f64 {
        self.flow_control_conductance * w
    }

    /// Leakage of a line at pressure `p` to the case drain, C_ext·p [m³/s].
    #[inline(always)]
    pub fn external_leakage_flow(&self, p: f64) -> f64 {
        self.external_leakage * p
    }

    /// Spool position the pressure difference p_a − p_b drives the valve in the shuttle's place
    /// towards from `spool` (spool model, Hewett's valve), or the switch position itself (ideal
    /// model; 0 on the P.O. circuits, which have no spool). `default_features`: the spool shuttle
    /// is known to be on.
    #[inline(always)]
    pub fn spool_target(&self, pressure_difference: f64, spool: f64, default_features: bool) -> f64 {
        let dp = pressure_difference;
        if default_features || (self.spool_shuttle && self.kind == CircuitKind::Shuttle) {
            return clamp(dp * self.inv_shuttle_shift_pressure, -1.0, 1.0);
        }
        let sign = |x: f64| {
            if x > 0.0 {
                1.0
            } else if x < 0.0 {
                -1.0
            } else {
                0.0
            }
        };
        match self.kind {
            CircuitKind::Shuttle => sign(dp),
            CircuitKind::Hewett if (dp * self.inv_shuttle_shift_pressure).abs() > 1.0 || spool == 0.0 => {
                if dp >= 0.0 {
                    1.0
                } else {
                    -1.0
                }
            }
            CircuitKind::Hewett => sign(spool),
            CircuitKind::PoIdeal | CircuitKind::PoCommon => 0.0,
        }
    }

    /// Conductances to charge of line A and B [m³/(s·Pa)] through the valve in the shuttle's
    /// place, Q_sh,k = G_k·(p_k − P0): the spool's at position `spool`, or the P.O. valves' at
    /// the pilot pressures `pa`, `pb`. `default_features`: the spool shuttle is known to be on.
    #[inline(always)]
    pub fn shuttle_conductances(&self, spool: f64, pa: f64, pb: f64, default_features: bool) -> [f64; 2] {
        if !default_features && self.kind.pilot_operated() {
            let opening = |pilot: f64, line: f64| {
                clamp(
                    (pilot - self.po_line_weight * line - self.po_reference) * self.inv_po_full_opening_pressure,
                    0.0,
                    1.0,
                )
            };
            return [
                self.po_on_conductance * opening(pb, pa),
                self.po_on_conductance * opening(pa, pb),
            ];
        }
        let opening = |s: f64| clamp((s - self.shuttle_overlap) * self.inv_shuttle_span, 0.0, 1.0);
        [
            self.shuttle_on_conductance * opening(-spool),
            self.shuttle_on_conductance * opening(spool),
        ]
    }
}

/// The lines the logic of `params`' circuit connects to the charge line at the gauge pressures
/// (p_a, p_b), by the analytic working regions of §4.2 (cracking pressures zero, valve dynamics
/// neglected, a P.O. valve open as soon as its condition holds): [line A, line B]. On the P.O.
/// circuits line B open is region I of Figs. 4.10–4.11, line A open region II, both I ∩ II,
/// neither III; on the shuttle circuit (Fig. 4.12) line B open is I, line A open I', neither N
/// (p_a = p_b). Hewett's valve has the shuttle's regions (at p_a = p_b it keeps its position).
pub fn analytic_charge_ports(params: &PlantParams, pa: f64, pb: f64) -> [bool; 2] {
    let v = &params.valves;
    match v.circuit {
        CircuitKind::Shuttle | CircuitKind::Hewett => [pa < pb, pa > pb],
        CircuitKind::PoIdeal => [pb > v.po_reference_pressure_pa, pa > v.po_reference_pressure_pa],
        CircuitKind::PoCommon => {
            let (alpha, p0) = (v.po_pilot_area_ratio, v.charge_pressure_pa);
            [pb - pa / alpha > p0, pa - pb / alpha > p0]
        }
    }
}

impl Circuit {
    /// How far the valve in the shuttle's place opens line A and B to the charge line at state
    /// `s`, each in [0, 1].
    pub fn charge_openings(&self, s: &super::PlantState) -> [f64; 2] {
        let g = self.shuttle_conductances(s.shuttle_spool, s.pressure_a_pa, s.pressure_b_pa, false);
        let on = if self.kind.pilot_operated() {
            self.po_on_conductance
        } else {
            self.shuttle_on_conductance
        };
        g.map(|g| g / on)
    }
}

/// `x.clamp(lo, hi)` for `lo ≤ hi`, NaN staying NaN, without the checks of [`f64::clamp`]. Each
/// selection keeps `x` when the comparison fails, so it compiles to one branch-free max/min
/// instruction that passes a NaN on.
#[inline(always)]
pub(crate) fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    let x = if lo > x { lo } else { x };
    if hi < x { hi } else { x }
}

/// `x.max(floor)` for a non-NaN `floor`: NaN gives `floor`, like [`f64::max`] (only the sign of a
/// zero result may differ, which no sum it enters can see).
#[inline(always)]
pub(crate) fn at_least(x: f64, floor: f64) -> f64 {
    if x > floor { x } else { floor }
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
    /// Flows from line A and B to the charge line through the shuttle valve, or the valve in its
    /// place on another circuit (Hewett's valve, the P.O. valves opened by their pilots).
    pub shuttle: [f64; 2],
    /// Flow-control valve flows from line A and B to the charge line.
    pub flow_control: [f64; 2],
    /// Relief valve flows from line A and B to the charge line.
    pub relief: [f64; 2],
    /// Leakage of line A and B to the case drain.
    pub external_leakage: [f64; 2],
}

impl Flows {
    /// Net inflow of line k from its valves and leak to the case drain (pump and cylinder
    /// aside), Q_cv − Q_sh − Q_fcv − Q_rv − C_ext·p [m³/s].
    pub fn valve_inflow(&self, k: usize) -> f64 {
        self.check[k] - self.shuttle[k] - self.flow_control[k] - self.relief[k] - self.external_leakage[k]
    }
}

impl Circuit {
    /// Every flow at state `s` with the full-displacement pump flow `full_flow` = D_max·n/60.
    pub fn flows(&self, s: &super::PlantState, full_flow: f64) -> Flows {
        let p = [s.pressure_a_pa, s.pressure_b_pa];
        let shuttle_g = self.shuttle_conductances(s.shuttle_spool, p[0], p[1], false);
        let opening = [s.valve_opening_a, s.valve_opening_b];
        let per_line = |f: &dyn Fn(usize) -> f64| [f(0), f(1)];
        Flows {
            pump_geometric: self.pump_flow(full_flow, s.displacement_fraction, s.shaft_angle_rad, false),
            cross_port_leakage: self.cross_port_flow(p[0] - p[1]),
            check: per_line(&|k| self.check_flow(p[k])),
            shuttle: per_line(&|k| shuttle_g[k] * (p[k] - self.charge)),
            flow_control: per_line(&|k| self.flow_control_conductance(opening[k]) * (p[k] - self.charge)),
            relief: per_line(&|k| self.relief_flow(p[k])),
            external_leakage: per_line(&|k| self.external_leakage_flow(p[k])),
        }
    }
}
