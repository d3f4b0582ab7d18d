//! Physical parameters of the circuit of thesis Fig. 4.1, in SI units.
//!
//! One `Copy` struct per component; [`PlantParams`] bundles them. Every field is named with its
//! unit. Values come from preset data files (`env/presets/*.toml`, see [`crate::config`]), each
//! value there with its source in the thesis or its calibration reasoning. Derived quantities
//! (areas, critical mass) are methods, so a file never states a value twice.
//!
//! All pressures are **gauge** pressures [Pa]. The sign convention is the thesis' (Fig. 4.2):
//! positive pump displacement moves fluid from line B to line A and extends the cylinder.

use serde::{Deserialize, Serialize};

/// Standard gravity [m/s²].
pub const STANDARD_GRAVITY_M_PER_S2: f64 = 9.80665;
/// Atmospheric pressure [Pa], to turn gauge pressures into absolute ones.
pub const ATMOSPHERIC_PRESSURE_PA: f64 = 101_325.0;

/// Single-rod cylinder geometry and end stops (Ch. 5.1: piston 1.5 in, rod 1 in, stroke 20 in).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CylinderParams {
    /// Piston (bore) diameter [m]; the cap-side area is A1 = π/4·d².
    pub piston_diameter_m: f64,
    /// Rod diameter [m]; the annulus area is A2 = A1 − π/4·d_rod².
    pub rod_diameter_m: f64,
    /// Stroke L [m]; the rod moves in 0 ≤ x ≤ L.
    pub stroke_m: f64,
    /// Stiffness of the end-stop spring engaged outside [0, L] [N/m].
    pub end_stop_stiffness_n_per_m: f64,
    /// Damping of the end stop while engaged [N·s/m].
    pub end_stop_damping_n_s_per_m: f64,
}

impl CylinderParams {
    /// Cap-side piston area A1 [m²].
    pub fn piston_area_m2(&self) -> f64 {
        std::f64::consts::FRAC_PI_4 * self.piston_diameter_m * self.piston_diameter_m
    }
    /// Rod-side annulus area A2 [m²].
    pub fn annulus_area_m2(&self) -> f64 {
        self.piston_area_m2() - std::f64::consts::FRAC_PI_4 * self.rod_diameter_m * self.rod_diameter_m
    }
    /// Area ratio α = A2 / A1 (Eq. 4.2).
    pub fn area_ratio(&self) -> f64 {
        self.annulus_area_m2() / self.piston_area_m2()
    }
}

/// The moving load: platform (with rod) plus added weights (Ch. 5.3).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoadParams {
    /// Mass of the platform and rod that always moves [kg] (testbed: about 15 kg).
    pub platform_mass_kg: f64,
    /// Added weights [kg] (testbed: 0…7 pieces of 20.4 kg). Thesis tables quote this mass.
    pub added_mass_kg: f64,
    /// Gravitational acceleration along the rod, positive when it pulls the rod in [m/s²].
    pub gravity_m_per_s2: f64,
}

impl LoadParams {
    /// Total moving mass m = platform + added [kg]; the mass of Eq. 4.1.
    pub fn moving_mass_kg(&self) -> f64 {
        self.platform_mass_kg + self.added_mass_kg
    }
}

/// Friction of cylinder and guide (DESIGN §2.2; the law and its literature: `plant::friction`).
///
/// While the rod slides, `F_fric(v) = (F_c + (F_s − F_c)·exp(−(v/v_str)²))·sign(v)` (the Stribeck
/// curve) plus the viscous `b·v`; at rest ([`FrictionModel::Stiction`], the default) any net force
/// up to the breakaway force F_s is held. The forces are scaled by `retraction_scale` while the rod
/// retracts (v < 0, or at rest pushed inwards; 1 = symmetric; the tilting cart of Fig. 7.24 needs
/// a value ≠ 1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrictionParams {
    /// How the friction law treats standstill.
    pub model: FrictionModel,
    /// Static (breakaway) friction F_s [N].
    pub static_friction_n: f64,
    /// Coulomb (sliding) friction F_c [N].
    pub coulomb_friction_n: f64,
    /// Viscous friction coefficient b [N·s/m] (Eq. 4.1).
    pub viscous_friction_n_s_per_m: f64,
    /// Stribeck velocity v_str [m/s]: how fast friction falls from F_s to F_c.
    pub stribeck_velocity_m_per_s: f64,
    /// Regularization velocity v_eps of sign(v) ≈ tanh(v/v_eps) [m/s]
    /// ([`FrictionModel::Regularized`] only).
    pub regularization_velocity_m_per_s: f64,
    /// Factor on F_s and F_c while retracting (1 = direction independent).
    pub retraction_scale: f64,
}

/// How the friction law treats standstill (DESIGN §2.2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FrictionModel {
    /// True stiction (the default): a stick state with a breakaway test (Karnopp 1985). At rest
    /// the rod holds any net force up to F_s without drift.
    Stiction,
    /// sign(v) regularized as tanh(v/v_eps): a smooth law that cannot hold a force below F_s at
    /// zero speed (the rod creeps at the v where the law gives the force). For comparison.
    Regularized,
}

/// An enumerated parameter: its variants and their names in files and messages.
pub trait Choice: Sized + Copy + PartialEq + 'static {
    /// Every variant.
    const VALUES: &'static [Self];
    /// The name of each variant of [`Choice::VALUES`], in the same order.
    const NAMES: &'static [&'static str];

    /// The name of this variant.
    fn name(self) -> &'static str {
        let k = Self::VALUES.iter().position(|v| *v == self).unwrap_or(0);
        Self::NAMES[k]
    }

    /// The variant named `name`.
    fn from_name(name: &str) -> Option<Self> {
        Self::NAMES.iter().position(|n| *n == name).map(|k| Self::VALUES[k])
    }
}

impl Choice for FrictionModel {
    const VALUES: &'static [Self] = &[FrictionModel::Stiction, FrictionModel::Regularized];
    const NAMES: &'static [&'static str] = &["stiction", "regularized"];
}

impl Choice for ShuttleModel {
    const VALUES: &'static [Self] = &[ShuttleModel::Ideal, ShuttleModel::Spool];
    const NAMES: &'static [&'static str] = &["ideal", "spool"];
}

/// Variable displacement pump (Sauer-Danfoss H1-045 on the testbed; §7.1, Fig. 7.2).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PumpParams {
    /// Maximum displacement D_max [m³/rev].
    pub max_displacement_m3_per_rev: f64,
    /// Shaft speed n [rpm] unless a scenario schedules another.
    pub shaft_speed_rpm: f64,
    /// Time constant τ_p of the first-order displacement response [s] (bandwidth < 1 Hz, §7.1).
    pub time_constant_s: f64,
    /// Current i_a where the dead zone ends and displacement starts [mA] (Fig. 7.2: 630 mA).
    pub dead_zone_start_ma: f64,
    /// Current i_b of full displacement [mA] (Fig. 7.2: 1650 mA).
    pub full_displacement_current_ma: f64,
    /// Saturation ±i_max of the current driver [mA].
    pub max_current_ma: f64,
    /// Cross-port leakage C_ip [m³/(s·Pa)], c_l of Eq. 3.3b / Table 3.1.
    pub cross_port_leakage_m3_per_s_pa: f64,
    /// Amplitude of the flow ripple as a fraction of the mean flow (0 = off).
    pub flow_ripple_fraction: f64,
    /// Number of pistons, which sets the ripple frequency n/60·z [-].
    pub piston_count: f64,
}

/// Hydraulic fluid (β = 6.89e8 Pa, Table 3.1) and its optional entrained-air model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FluidParams {
    /// Effective bulk modulus β [Pa] (the air-free value when the air model is on).
    pub bulk_modulus_pa: f64,
    /// Relative drop r of the bulk modulus near atmosphere (0 = constant β, the default).
    ///
    /// β(p) = β·(1 − r·exp(−p/p_air)) with p the gauge pressure (floored at 0); r = 0.335,
    /// p_air = 2.33 MPa fit the measurements the
    /// thesis quotes in §2.1.1 (1132 MPa near atmosphere, 1631 MPa at 5 MPa, 1686 MPa at 10 MPa,
    /// air-free 1701 MPa) within 0.5%.
    pub entrained_air_drop: f64,
    /// Pressure scale p_air of the entrained-air model [Pa].
    pub entrained_air_pressure_scale_pa: f64,
    /// Gauge pressure floor where the oil cavitates [Pa] (negative: below atmosphere).
    pub cavitation_pressure_pa: f64,
}

/// The two power lines (hoses between pump, valve block and cylinder).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LineParams {
    /// Dead volume of line A at x = 0 [m³] (V_line,a).
    pub volume_a_m3: f64,
    /// Dead volume of line B at x = L [m³] (V_line,b).
    pub volume_b_m3: f64,
    /// Leakage of each line to the case drain C_ext [m³/(s·Pa)] (the C of Eq. 4.5).
    pub external_leakage_m3_per_s_pa: f64,
}

/// Which shuttle valve model the plant uses (DESIGN §2.2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShuttleModel {
    /// Eq. 4.5: the lower-pressure line is connected through R_on at once.
    Ideal,
    /// A spool with first-order dynamics and overlap (the default).
    Spool,
}

/// The circuit that balances the differential flow of the single-rod cylinder against the
/// charge line (§2.2, §4.2). Every circuit has the check valves 3a/3b (make-up from the charge
/// line; on the P.O. circuits they are the check function of the P.O. valves) and the relief
/// valves 5a/5b; they differ in the logic that returns the hot oil.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CircuitKind {
    /// Fig. 4.1: the 3-position 3-way shuttle valve (`shuttle_model`) and the flow-control
    /// valves 4a/4b (the default).
    Shuttle,
    /// Fig. 4.9 with "ideal" pilot-operated check valves (Sun CKCV): each line's valve opens it
    /// to the charge line while the other line's pressure exceeds a constant reference P01
    /// (Fig. 4.10). No flow-control valves.
    PoIdeal,
    /// Fig. 4.9 with "common" P.O. check valves (Parker CPH124P): line k opens while
    /// p_j − p_k/α > P0, p_j the other line, α the pilot area ratio (Fig. 4.11). No flow-control
    /// valves.
    PoCommon,
    /// Fig. 2.5: Hewett's 2-position 3-way valve, which connects one line or the other to the
    /// charge line and has no closed centre. No flow-control valves.
    Hewett,
}

impl CircuitKind {
    /// The circuit has the flow-control valves 4a/4b of Fig. 4.1 (the virtual leakage of §4.4).
    pub fn has_flow_control_valves(self) -> bool {
        self == CircuitKind::Shuttle
    }

    /// The two line valves are pilot-operated check valves (Fig. 4.9).
    pub fn pilot_operated(self) -> bool {
        matches!(self, CircuitKind::PoIdeal | CircuitKind::PoCommon)
    }
}

impl Choice for CircuitKind {
    const VALUES: &'static [Self] = &[
        CircuitKind::Shuttle,
        CircuitKind::PoIdeal,
        CircuitKind::PoCommon,
        CircuitKind::Hewett,
    ];
    const NAMES: &'static [&'static str] = &["shuttle", "po-ideal", "po-common", "hewett"];
}

/// Check, relief, shuttle and flow-control valves and the charge line (Fig. 4.1, Table 5.1), or
/// the valves of another circuit ([`CircuitKind`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValveParams {
    /// Charge pressure P0 [Pa] (150 psi on the testbed).
    pub charge_pressure_pa: f64,
    /// Check valve (3a/3b) flow conductance G_cv [m³/(s·Pa)].
    pub check_valve_conductance_m3_per_s_pa: f64,
    /// Check valve cracking pressure p_crack [Pa].
    pub check_valve_cracking_pressure_pa: f64,
    /// Relief valve (5a/5b) setting P_relief [Pa] (1500 psi on the testbed).
    pub relief_pressure_pa: f64,
    /// Relief valve conductance above its setting G_rv [m³/(s·Pa)].
    pub relief_conductance_m3_per_s_pa: f64,
    /// Shuttle valve model.
    pub shuttle_model: ShuttleModel,
    /// Flow resistance of the open shuttle valve R_on [Pa·s/m³] (Eq. 4.5).
    pub shuttle_on_resistance_pa_s_per_m3: f64,
    /// Time constant of the spool τ_s [s] (spool model).
    pub shuttle_time_constant_s: f64,
    /// Pressure difference that shifts the spool fully Δp_s [Pa] (spool model).
    pub shuttle_full_shift_pressure_pa: f64,
    /// Spool overlap s_0 ∈ [0, 1): the fraction of travel before a port opens (spool model).
    pub shuttle_overlap: f64,
    /// The circuit (the default: Fig. 4.1's shuttle circuit).
    pub circuit: CircuitKind,
    /// Reference pressure P01 above which the pilot opens an ideal P.O. check valve [Pa]
    /// (`po-ideal`, Fig. 4.10).
    pub po_reference_pressure_pa: f64,
    /// Pilot area ratio α of a common P.O. check valve (`po-common`, Fig. 4.11: α = 3).
    pub po_pilot_area_ratio: f64,
    /// Flow resistance of a fully opened P.O. check valve [Pa·s/m³].
    pub po_on_resistance_pa_s_per_m3: f64,
    /// Pilot pressure above the opening condition that opens a P.O. check valve fully [Pa]
    /// (the poppet's lift; the valve opens in proportion below it).
    pub po_full_opening_pressure_pa: f64,
    /// Flow-control valve (4a/4b) conductance when fully open G_fcv [m³/(s·Pa)].
    pub flow_control_conductance_m3_per_s_pa: f64,
    /// Time constant of the flow-control valve opening τ_v [s].
    pub flow_control_time_constant_s: f64,
}

/// Sensors and their signal chain (DESIGN §2.4: MTS position, Hydac pressure, motor drive).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorParams {
    /// Standard deviation of the position noise [m].
    pub position_noise_m: f64,
    /// Position resolution (quantization step) [m].
    pub position_resolution_m: f64,
    /// Standard deviation of the pressure noise (EMI) before the low-pass [Pa].
    pub pressure_noise_pa: f64,
    /// Corner frequency of the analog pressure low-pass [Hz] (§5.1: π-filter at 200 Hz).
    pub pressure_filter_cutoff_hz: f64,
    /// ADC quantization step of the pressures [Pa].
    pub pressure_resolution_pa: f64,
    /// Standard deviation of the shaft speed reading [rpm].
    pub shaft_speed_noise_rpm: f64,
    /// Transport delay in whole control periods [-].
    pub delay_periods: u32,
}

/// Every parameter of the plant (true values in a simulation, a nominal prior for controllers).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlantParams {
    /// Cylinder geometry and end stops.
    pub cylinder: CylinderParams,
    /// Moving load.
    pub load: LoadParams,
    /// Friction.
    pub friction: FrictionParams,
    /// Variable displacement pump.
    pub pump: PumpParams,
    /// Fluid.
    pub fluid: FluidParams,
    /// Power lines.
    pub lines: LineParams,
    /// Valves and charge line.
    pub valves: ValveParams,
    /// Sensors.
    pub sensors: SensorParams,
}

impl PlantParams {
    /// Critical mass m_c = (1 − α)·A1·P0 / g [kg] of **total** moving mass (Eq. 4.2): the load
    /// that both ports at charge pressure just hold.
    pub fn critical_mass_kg(&self) -> f64 {
        (1.0 - self.cylinder.area_ratio()) * self.cylinder.piston_area_m2() * self.valves.charge_pressure_pa
            / self.load.gravity_m_per_s2
    }

    /// Line volumes (V_a, V_b) [m³] at rod position `position_m` (DESIGN §2.2).
    pub fn chamber_volumes_m3(&self, position_m: f64) -> (f64, f64) {
        let x = position_m.clamp(0.0, self.cylinder.stroke_m);
        (
            self.lines.volume_a_m3 + self.cylinder.piston_area_m2() * x,
            self.lines.volume_b_m3 + self.cylinder.annulus_area_m2() * (self.cylinder.stroke_m - x),
        )
    }

    /// Small-signal hydraulic natural frequency √(β·(A1²/V_a + A2²/V_b)/m) [Hz] at a position.
    pub fn hydraulic_natural_frequency_hz(&self, position_m: f64) -> f64 {
        let (va, vb) = self.chamber_volumes_m3(position_m);
        let a1 = self.cylinder.piston_area_m2();
        let a2 = self.cylinder.annulus_area_m2();
        let stiffness = self.fluid.bulk_modulus_pa * (a1 * a1 / va + a2 * a2 / vb);
        (stiffness / self.load.moving_mass_kg()).sqrt() / std::f64::consts::TAU
    }

    /// Pump displacement fraction δ_target ∈ [−1, 1] the current `current_ma` asks for, through
    /// the saturation ±i_max and the dead zone of Fig. 7.2.
    pub fn pump_dead_zone(&self, current_ma: f64) -> f64 {
        let p = &self.pump;
        let i = current_ma.clamp(-p.max_current_ma, p.max_current_ma);
        let magnitude = ((i.abs() - p.dead_zone_start_ma) / (p.full_displacement_current_ma - p.dead_zone_start_ma))
            .clamp(0.0, 1.0);
        magnitude.copysign(i)
    }
}
