//! `sp`: the singular-perturbation design of Ch. 3 (Eqs. 3.13–3.26).
//!
//! The plant of Ch. 3 is the symmetric actuator of Eq. 3.3,
//! `M·ẍ = P·A − b·ẋ − F`, `ε·Ṗ = ω·D_p − A·ẋ − c_l·P` with ε = V/β. The pressure is the fast
//! mode; on the slow manifold `ω·D_p − A·ẋ − c_l·P̄ = 0` (3.23) and the reduced model is
//! `M·ẍ = P̄·A − b·ẋ − F` (3.11). The reference x_d, ẋ_d, ẍ_d comes shaped by Eq. 3.13 from the
//! reference generator ([`valveless_env::reference::Shaping`]); this controller implements
//!
//! ```text
//! e   = x − x_d                                              (3.14)  (note the thesis' sign)
//! s_l = ė + λ1·e                                             (3.15)
//! v   = ẋ_d − λ1·(x − x_d),   v̇ = ẍ_d − λ1·(ẋ − ẋ_d)          (3.16)
//! P_d·A = b·ẋ + F + M·v̇ − M·k·s_l                            (3.19)
//! case 1 (pump as a gain, 3.22a):      D_p = D_pd = (c_l·P_d + A_f·ẋ)/ω        (3.24)
//! case 2 (first-order pump, 3.22b):    u = (−λ2·(D_p − D_pd) + Ḋ_pd + α·D_p)/(α·k_p)   (3.26)
//! ```
//!
//! so that `M·(d/dt + k)(d/dt + λ1)·e = (P̄ − P_d)·A` (3.21) decays with the pressure error.
//!
//! # The thesis symbols on the nominal prior
//!
//! | symbol | here |
//! |---|---|
//! | M | nominal total moving mass (platform + added) |
//! | b | nominal viscous friction |
//! | F | "the Coulomb friction part and other external forces which are assumed to have been identified": the nominal weight M·g plus the nominal Coulomb friction F_c·sgn(ẋ) (scaled by the retraction factor when ẋ < 0), sgn regularized as tanh(ẋ/v_c) so that velocity noise does not chatter it |
//! | A, P | the single-rod plant has two areas. The thesis' testbed runs keep "the cap side pressure always higher than that of the rod side thus the effective cylinder area does not change. Otherwise, a correction factor should be applied" (§3.5). Here the lower line is at the charge pressure P_r (the shuttle valve, §3.1) and the hydraulic force A1·p_a − A2·p_b must equal the force F_req = b·ẋ + F + M·v̇ − M·k·s_l; if F_req ≥ (A1 − A2)·P_r line A is the high line, A = A1 and P_d = (F_req − (A1 − A2)·P_r)/A1 > 0; otherwise line B is the high line, A = A2 and P_d = (F_req − (A1 − A2)·P_r)/A2 < 0. P is p_a − p_b as in Eq. 3.5. On the symmetric `ch3` preset (A2 = 0.9993·A1) this is Eq. 3.19 as printed. The flow term of D_pd has its own area A_f, that of the line that is high now (below). |
//! | c_l | leakage of the high line: cross-port C_ip plus that line's case-drain leakage C_ext (Eq. 3.3b lumps "the cylinder leakage and the internal leakage of the pump"). The thesis ignores the static part c_l·P_r, "which is very small" (§3.1); so does this controller |
//! | ω | the measured shaft speed (the motor drive reports it) in rev/s, or the nominal one (`shaft_speed = "nominal"`); the flow is ω·D_p with D_p in m³/rev |
//! | k_p, u | u is the displacement fraction δ ∈ [−1, 1] and k_p = D_max per unit δ; the pump current is u through the nominal dead-zone inverse (§7.1), so k_p per mA is D_max/(i_b − i_a) outside the dead zone; δ saturates at ±1 |
//! | α | 1/τ_p of the nominal pump |
//! | ẋ | backward difference of the measured position through a first-order low-pass (τ_v); in the flow term A_f·ẋ led by τ_lead (below) |
//! | D_p | not measured (the thesis assumes it known): the nominal first-order pump `τ_p·Ḋ = D_max·deadzone(i) − D` is simulated on the commanded current, exactly for the held command (case 2 only) |
//! | Ḋ_pd | backward difference of D_pd through a first-order low-pass (τ_D), the last period's D_pd taken at this period's A_f |
//!
//! The law feeds back no pressure magnitude: the pressure is the fast mode it leaves alone. The
//! measured sign of p_a − p_b only names the closed line, whose area the flow term needs.
//!
//! # Sampled-data realization: the velocity lead
//!
//! The thesis assumes "system states of the slow time scale are available"; here ẋ is estimated
//! and the pump acts later, so the flow term A·ẋ works with the velocity of a time τ earlier,
//! A·(ẋ − τ·ẍ). That error is large against the flow c_l·P_d that carries all of the position
//! feedback: on Table 3.1 at 100 Hz A²·τ/M ≈ 2.8e-10 m³/(s·Pa) for τ = 21.5 ms, 29 times c_l.
//! The pressure then settles between P_d and the static pressure (b·ẋ + F)/A, and the reduced
//! loop sees ẍ = g·(v̇ − k·s_l) with g = (c_l + A²·τ_lead/M)/(c_l + A²·τ/M) instead of g = 1.
//! The error dynamics ė = s_l − λ1·e, ṡ_l = (g − 1)·v̇ − g·k·s_l stay exponentially stable for
//! any g > 0 (trace −g·(λ1 + k), determinant g·k·λ1), but with g ≈ 0.03 (no lead) their poles
//! are lightly damped, at 1.5 rad/s with real part −0.26 1/s for λ1 = k = 8, and on `ch3-step`
//! the rod falls 0.1 m behind (measured in `benchmarks/tests/thesis_controllers_ch3.rs`).
//!
//! So the flow term uses `ẋ + τ_lead·(v̇ − k·s_l)`: the velocity τ_lead ahead along the slow
//! manifold, where ẍ = v̇ − k·s_l (Eq. 3.20 with P̄ = P_d). With τ_lead = τ (g = 1) the lag turns
//! into a leakage on the pressure error, `ε·Ṗ = −(c_l + A²·τ/M)·(P − P_d)`, which moves the
//! fast mode from c_l/ε ≈ 5 1/s (Remark 3.1) to ≈ 160 1/s on Table 3.1 — the "secondary design
//! to increase c_l for transient performance" of Remark 3.2 obtained from the sampling lag
//! instead of a bypass valve. τ_lead defaults to the flow path's lag
//! ([`SingularPerturbation::flow_path_lag_s`]; 21.5 ms on `ch3` at 100 Hz, 1.0 mm peak error
//! on `ch3-step`, where a scan finds 0.65 mm at 20 ms); `velocity_lead_s = 0` gives the law as
//! printed.
//!
//! # The flow term's area: the line that is high now
//!
//! Eq. 3.3b is the flow balance of the closed line; the shuttle valve holds the other one at
//! P_r. It reads ε·Ṗ = ω·D_p − A1·ẋ − c_l·P while line A is high and ε·Ṗ = ω·D_p − A2·ẋ − c_l·P
//! while line B is (P < 0). The force of Eq. 3.19 takes the area of the line that must be high
//! for F_req; the flow term of D_pd takes A_f, the area of the line that is high: A1 if the
//! measured p_a − p_b ≥ 0, else A2, the "correction factor" of §3.5 for runs in which the
//! effective area changes. On the slow manifold the two agree. They differ while the pressure
//! has not yet followed P_d across zero: retracting near the critical mass, where the pump pulls
//! the load down with line B high (Fig. 5.15), or after a stick-slip burst that lifts p_b above
//! p_a. On `ch3` (A2 = 0.9993·A1) the choice is immaterial.
//!
//! The area decides the sign of the position feedback. Let the rod follow the flow into the high
//! line, ẋ = ω·D_p/A_p (stiff fluid), and the reference move at constant speed, so that
//! v̇ − k·s_l = −(λ1 + k)·ė − k·λ1·e. Then D_p = D_pd gives
//! `(A_p − A_f + (λ1 + k)·β)·ė = −k·λ1·β·e + (A_f − A_p)·ẋ_d` with β = A_f·τ_lead + c_l·M/A: the
//! position feedback, which passes through the lead and c_l·P_d alone, keeps its sign only while
//! A_f − A_p < (λ1 + k)·β. The lead is what gives the loop this margin; without it β = c_l·M/A,
//! and an A_f 1% too large reverses the feedback. On `two-sine-82kg` (96.6 kg, 50 Hz,
//! τ_lead = 16.4 ms) (λ1 + k)·β is 3.1e-4 m² for A_f = A1 and 1.8e-4 m² for A_f = A2: the loop
//! tolerates A_f/A_p up to 1.38 with line A high and 1.39 with line B high, and A1/A2 = 1.80 lies
//! beyond. The force's area A1 in the flow term while line B is high makes the error grow at
//! k·λ1·β/(A1 − A2 − (λ1 + k)·β) = 6.4 1/s until the pump saturates; the rod then falls at
//! 0.9–1 m/s, away from the reference on `two-sine-82kg` and into the bottom end stop on
//! `critical-mass-61kg` and `-68kg`. The sampled loop, this controller on the stiff-fluid plant
//! at 50 Hz, follows a ramp within 20 mm up to A_f = 1.2·A_p and falls into a limit cycle at full
//! displacement from 1.4·A_p on (`benchmarks/tests/controller_failures.rs`).
//!
//! When the high line changes, D_pd steps by (A1 − A2)·ẋ_lead/ω. The step is the plant's, not a
//! rate the pump could follow, so Ḋ_pd differences the last period's D_pd taken at the new A_f;
//! differencing the step itself would command up to full displacement for a period.
//!
//! # Steady state
//!
//! At rest the position stiffness of the loop is k·λ1·(A·τ_lead + c_l·M/A) in flow per metre:
//! a steady flow the prior lacks, ΔQ, leaves e_∞ = −ΔQ / (k·λ1·(A·τ_lead + c_l·M/A)). The
//! static leakage the thesis ignores is such a flow: here line A's case-drain leakage at the
//! return pressure, C_ext·P_r = 1e-7 m³/s on `ch3`, which leaves −0.06 mm with the defaults.

use crate::dead_zone::DeadZoneInverse;
use crate::filters::LowPass;
use crate::{Command, Controller, ControllerError, Diagnostic, Measurement, PlantParams, Range, Reference};
use serde::{Deserialize, Serialize};

/// Where ω of Eqs. 3.24–3.26 comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShaftSpeedSource {
    /// The measured shaft speed (the nominal one while the reading is not positive).
    Measured,
    /// The nominal shaft speed of the prior.
    Nominal,
}

/// Configuration of [`SingularPerturbation`].
///
/// Defaults are tuned on the `ch3` preset at 100 Hz (the Ch. 3 simulation, Table 3.1).
/// "The tracking reference should be kept below the half speed of the fast mode manifolds"
/// (§3.6): with the velocity lead the fast mode runs at ≈ 160 1/s on `ch3`, 80 1/s with β
/// halved and ≈ 80 1/s on the testbed at 157.8 kg (50 Hz), so λ1 = k = 8 1/s (the error of
/// Eq. 3.21 settles in about 0.5 s) stays at least a factor 5 below half of it. Measured on
/// `ch3-step` (peak |e|, static e): λ1 = k = 2: 3.4 mm, −1.06 mm; 4: 1.3 mm, −0.26 mm; 8:
/// 1.0 mm, −0.06 mm; 16: 0.7 mm, −0.02 mm; and on `step-143kg` 4 leaves −5.5 mm after 15 s
/// (the testbed's stiction against a soft position loop), 8 −0.3 mm. λ2 = 30 1/s lets the
/// pump estimate reach D_pd within about two periods at 100 Hz, below the `ch3` pump's
/// α = 62.5 1/s; the sampled law (3.26) is stable for λ2 < 2·α/(1 − e^(−α·dt)) ≈ 270 1/s
/// there, and with the default lead λ2 = 15 or 60 1/s changes the peak error by 0.2 mm.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SingularPerturbationConfig {
    /// Control law: 1 = Eq. 3.24 (pump as a gain), 2 = Eq. 3.26 (first-order pump). Default 2,
    /// the testbed's and the `ch3` preset's pumps have a lag.
    pub case: u8,
    /// λ1 of Eqs. 3.15–3.16 [1/s]. Default 8.
    pub lambda1_per_s: f64,
    /// k of Eqs. 3.18–3.19 [1/s]. Default 8.
    pub k_per_s: f64,
    /// λ2 of Eq. 3.26 [1/s] (case 2). Default 30.
    pub lambda2_per_s: f64,
    /// τ_v of the low-pass on the position difference that gives ẋ [s]. Default 0.01 (one
    /// period at 100 Hz).
    pub velocity_time_constant_s: f64,
    /// τ_D of the low-pass on the difference of D_pd that gives Ḋ_pd [s] (case 2). Default
    /// 0.01.
    pub displacement_rate_time_constant_s: f64,
    /// Source of ω. Default measured.
    pub shaft_speed: ShaftSpeedSource,
    /// v_c of the regularized Coulomb sign tanh(ẋ/v_c) [m/s]. Default 0.01.
    pub coulomb_velocity_m_per_s: f64,
    /// |δ| below which no current is commanded [-] ([`crate::dead_zone`]). Default 0: holding
    /// the load takes only the leakage flow c_l·P (1.1% of full displacement on `ch3`), and the
    /// position feedback acts through fractions of it, which a threshold would cut off.
    pub activation_threshold: f64,
    /// Lead τ_lead of the ẋ in the flow term A_f·ẋ [s] (module doc); `None` (default) is the
    /// flow path's lag [`SingularPerturbation::flow_path_lag_s`]; 0 is Eqs. 3.24/3.26 as
    /// printed.
    pub velocity_lead_s: Option<f64>,
}

impl Default for SingularPerturbationConfig {
    fn default() -> Self {
        Self {
            case: 2,
            lambda1_per_s: 8.0,
            k_per_s: 8.0,
            lambda2_per_s: 30.0,
            velocity_time_constant_s: 0.01,
            displacement_rate_time_constant_s: 0.01,
            shaft_speed: ShaftSpeedSource::Measured,
            coulomb_velocity_m_per_s: 0.01,
            activation_threshold: 0.0,
            velocity_lead_s: None,
        }
    }
}

/// The nominal quantities of Eq. 3.3 that the law uses, from the prior.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Nominal {
    mass_kg: f64,
    weight_n: f64,
    viscous_n_s_per_m: f64,
    coulomb_n: f64,
    retraction_scale: f64,
    piston_area_m2: f64,
    annulus_area_m2: f64,
    return_pressure_pa: f64,
    leakage_m3_per_s_pa: f64,
    max_displacement_m3_per_rev: f64,
    shaft_speed_rpm: f64,
    pump_rate_per_s: f64,
}

impl Nominal {
    fn from_prior(prior: &PlantParams) -> Self {
        let mass_kg = prior.load.moving_mass_kg();
        Self {
            mass_kg,
            weight_n: mass_kg * prior.load.gravity_m_per_s2,
            viscous_n_s_per_m: prior.friction.viscous_friction_n_s_per_m,
            coulomb_n: prior.friction.coulomb_friction_n,
            retraction_scale: prior.friction.retraction_scale,
            piston_area_m2: prior.cylinder.piston_area_m2(),
            annulus_area_m2: prior.cylinder.annulus_area_m2(),
            return_pressure_pa: prior.valves.charge_pressure_pa,
            leakage_m3_per_s_pa: prior.pump.cross_port_leakage_m3_per_s_pa + prior.lines.external_leakage_m3_per_s_pa,
            max_displacement_m3_per_rev: prior.pump.max_displacement_m3_per_rev,
            shaft_speed_rpm: prior.pump.shaft_speed_rpm,
            pump_rate_per_s: 1.0 / prior.pump.time_constant_s,
        }
    }
}

/// The slow-manifold quantities of one update (Eqs. 3.14–3.19 and D_pd).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SlowManifold {
    /// e = x − x_d [m] (3.14).
    pub error_m: f64,
    /// s_l = ė + λ1·e [m/s] (3.15).
    pub sliding_m_per_s: f64,
    /// v = ẋ_d − λ1·(x − x_d) [m/s] (3.16).
    pub v_m_per_s: f64,
    /// v̇ = ẍ_d − λ1·(ẋ − ẋ_d) [m/s²].
    pub v_dot_m_per_s2: f64,
    /// F_req = b·ẋ + F + M·v̇ − M·k·s_l: the force the hydraulics must supply [N].
    pub required_force_n: f64,
    /// The effective area A used (A1 or A2) [m²].
    pub area_m2: f64,
    /// P_d, the desired p_a − p_b (3.19) [Pa].
    pub desired_pressure_pa: f64,
    /// A_f, the area of the line that is high now (A1 or A2), in the flow term [m²].
    pub flow_area_m2: f64,
    /// ẋ + τ_lead·(v̇ − k·s_l), the velocity of the flow term [m/s].
    pub flow_velocity_m_per_s: f64,
    /// D_pd = (c_l·P_d + A_f·(ẋ + τ_lead·(v̇ − k·s_l)))/ω [m³/rev].
    pub desired_displacement_m3_per_rev: f64,
}

/// Eqs. 3.14–3.19 and D_pd for position x, velocity ẋ, the reference, gains λ1 and k, the
/// shaft speed ω in rev/s, the lead τ_lead and the measured p_a − p_b, whose sign names the high
/// line (see the module doc for the single-rod reading of A, A_f and P).
#[allow(clippy::too_many_arguments)]
fn slow_manifold(
    nominal: &Nominal,
    config: &SingularPerturbationConfig,
    position_m: f64,
    velocity_m_per_s: f64,
    reference: &Reference,
    shaft_speed_rev_per_s: f64,
    lead_s: f64,
    pressure_difference_pa: f64,
) -> SlowManifold {
    let n = nominal;
    let (lambda1, k) = (config.lambda1_per_s, config.k_per_s);
    let e = position_m - reference.position_m;
    let e_dot = velocity_m_per_s - reference.velocity_m_per_s;
    let s_l = e_dot + lambda1 * e;
    let v = reference.velocity_m_per_s - lambda1 * e;
    let v_dot = reference.acceleration_m_per_s2 - lambda1 * e_dot;
    let coulomb = if config.coulomb_velocity_m_per_s > 0.0 {
        (velocity_m_per_s / config.coulomb_velocity_m_per_s).tanh()
    } else {
        velocity_m_per_s.signum()
    };
    let coulomb_n = n.coulomb_n
        * coulomb
        * if velocity_m_per_s < 0.0 {
            n.retraction_scale
        } else {
            1.0
        };
    let load_n = n.weight_n + coulomb_n;
    let required = n.viscous_n_s_per_m * velocity_m_per_s + load_n + n.mass_kg * v_dot - n.mass_kg * k * s_l;
    let return_force = (n.piston_area_m2 - n.annulus_area_m2) * n.return_pressure_pa;
    let area = if required >= return_force {
        n.piston_area_m2
    } else {
        n.annulus_area_m2
    };
    let desired_pressure = (required - return_force) / area;
    let flow_velocity = velocity_m_per_s + lead_s * (v_dot - k * s_l);
    let flow_area = if pressure_difference_pa >= 0.0 {
        n.piston_area_m2
    } else {
        n.annulus_area_m2
    };
    SlowManifold {
        error_m: e,
        sliding_m_per_s: s_l,
        v_m_per_s: v,
        v_dot_m_per_s2: v_dot,
        required_force_n: required,
        area_m2: area,
        desired_pressure_pa: desired_pressure,
        flow_area_m2: flow_area,
        flow_velocity_m_per_s: flow_velocity,
        desired_displacement_m3_per_rev: desired_displacement(
            n,
            desired_pressure,
            flow_area,
            flow_velocity,
            shaft_speed_rev_per_s,
        ),
    }
}

/// D_pd = (c_l·P_d + A_f·v_f)/ω for desired pressure P_d, flow area A_f, flow velocity v_f and
/// shaft speed ω in rev/s [m³/rev].
fn desired_displacement(
    nominal: &Nominal,
    desired_pressure_pa: f64,
    flow_area_m2: f64,
    flow_velocity_m_per_s: f64,
    shaft_speed_rev_per_s: f64,
) -> f64 {
    (nominal.leakage_m3_per_s_pa * desired_pressure_pa + flow_area_m2 * flow_velocity_m_per_s) / shaft_speed_rev_per_s
}

/// Eq. 3.26: the displacement fraction u = (−λ2·(D_p − D_pd) + Ḋ_pd + α·D_p)/(α·k_p), with k_p
/// = D_max per unit fraction (not clamped).
fn case_2_fraction(
    displacement_m3_per_rev: f64,
    desired_m3_per_rev: f64,
    desired_rate_m3_per_rev_s: f64,
    lambda2_per_s: f64,
    alpha_per_s: f64,
    max_displacement_m3_per_rev: f64,
) -> f64 {
    (-lambda2_per_s * (displacement_m3_per_rev - desired_m3_per_rev)
        + desired_rate_m3_per_rev_s
        + alpha_per_s * displacement_m3_per_rev)
        / (alpha_per_s * max_displacement_m3_per_rev)
}

/// The singular-perturbation tracking controller of Ch. 3.
#[derive(Clone, Debug)]
pub struct SingularPerturbation {
    config: SingularPerturbationConfig,
    nominal: Nominal,
    prior: PlantParams,
    dead_zone: DeadZoneInverse,
    velocity: LowPass,
    desired_rate: LowPass,
    last_position_m: Option<f64>,
    /// The last period's slow manifold and ω [rev/s], for Ḋ_pd.
    last_slow: Option<(SlowManifold, f64)>,
    /// Estimate of D_p at the start of the next period (the nominal pump simulated) [m³/rev].
    displacement_m3_per_rev: f64,
    terms: Terms,
}

/// The terms of the last update.
#[derive(Clone, Copy, Debug, Default)]
struct Terms {
    velocity_m_per_s: f64,
    slow: SlowManifold,
    displacement_m3_per_rev: f64,
    desired_rate_m3_per_rev_s: f64,
    fraction: f64,
}

impl SingularPerturbation {
    /// An `sp` controller for the nominal plant `prior`; rejects a `case` other than 1 or 2,
    /// gains that are not positive and finite, negative or non-finite time constants, Coulomb
    /// velocity and velocity lead, and an activation threshold outside [0, 1).
    pub fn new(config: SingularPerturbationConfig, prior: &PlantParams) -> Result<Self, ControllerError> {
        let invalid = |message: String| ControllerError::InvalidConfig {
            controller: "sp".into(),
            message,
        };
        if !matches!(config.case, 1 | 2) {
            return Err(invalid(format!(
                "case = {}: must be 1 (Eq. 3.24) or 2 (Eq. 3.26)",
                config.case
            )));
        }
        let lead = config
            .velocity_lead_s
            .map(|lead| ("velocity_lead_s", lead, Range::NonNegative));
        let fields = [
            ("lambda1_per_s", config.lambda1_per_s, Range::Positive),
            ("k_per_s", config.k_per_s, Range::Positive),
            ("lambda2_per_s", config.lambda2_per_s, Range::Positive),
            (
                "velocity_time_constant_s",
                config.velocity_time_constant_s,
                Range::NonNegative,
            ),
            (
                "displacement_rate_time_constant_s",
                config.displacement_rate_time_constant_s,
                Range::NonNegative,
            ),
            (
                "coulomb_velocity_m_per_s",
                config.coulomb_velocity_m_per_s,
                Range::NonNegative,
            ),
            ("activation_threshold", config.activation_threshold, Range::Threshold),
        ];
        ControllerError::check("sp", &fields)?;
        ControllerError::check("sp", lead.as_slice())?;
        Ok(Self {
            nominal: Nominal::from_prior(prior),
            prior: *prior,
            dead_zone: DeadZoneInverse::from_prior(prior, config.activation_threshold),
            velocity: LowPass::new(config.velocity_time_constant_s),
            desired_rate: LowPass::new(config.displacement_rate_time_constant_s),
            last_position_m: None,
            last_slow: None,
            displacement_m3_per_rev: 0.0,
            config,
            terms: Terms::default(),
        })
    }

    /// The lag of the flow term's velocity behind the rod's at control period `dt_s` [s], the
    /// default lead τ_lead: dt/2 for the backward difference, τ_v/2 for its low-pass, plus the
    /// pump's — case 1: τ_p + dt/2, the first-order pump behind the held command, which
    /// Eq. 3.24 ignores; case 2: the sampled Eq. 3.26, whose held command moves the pump by
    /// (1 − e^(−α·dt))/(α·dt) of the continuous step, so that D_p trails a ramping D_pd by
    /// (α·dt/(1 − e^(−α·dt)) − 1)/λ2. The low-pass counts half its time constant, less than its
    /// delay, because the same filtered velocity also enters v̇ and s_l of the lead term (found
    /// by scanning τ_lead). With this lead the peak error on `ch3-step` stays within 1.2 mm for
    /// τ_v = 0, 10 and 20 ms, λ2 = 15, 30 and 60 1/s and both cases; the best lead of a scan lies
    /// 0–3.5 ms below the sum, with peaks of 0.3–0.9 mm.
    pub fn flow_path_lag_s(&self, dt_s: f64) -> f64 {
        let c = &self.config;
        let alpha = self.nominal.pump_rate_per_s;
        let pump = match c.case {
            1 => 1.0 / alpha + 0.5 * dt_s,
            _ => {
                let a = alpha * dt_s;
                (if a > 0.0 { -a / (-a).exp_m1() - 1.0 } else { 0.0 }) / c.lambda2_per_s
            }
        };
        0.5 * dt_s + 0.5 * c.velocity_time_constant_s + pump
    }

    /// ω in rev/s for this measurement.
    fn shaft_speed_rev_per_s(&self, measurement: &Measurement) -> f64 {
        let rpm = match self.config.shaft_speed {
            ShaftSpeedSource::Measured
                if measurement.shaft_speed_rpm > 0.0 && measurement.shaft_speed_rpm.is_finite() =>
            {
                measurement.shaft_speed_rpm
            }
            _ => self.nominal.shaft_speed_rpm,
        };
        rpm / 60.0
    }
}

impl Controller for SingularPerturbation {
    fn name(&self) -> String {
        "sp".into()
    }

    fn reset(&mut self) {
        self.velocity.reset();
        self.desired_rate.reset();
        self.last_position_m = None;
        self.last_slow = None;
        self.displacement_m3_per_rev = 0.0;
        self.terms = Terms::default();
    }

    fn update(&mut self, measurement: &Measurement, reference: &Reference, dt_s: f64) -> Command {
        let x = measurement.position_m;
        let difference = match self.last_position_m {
            Some(last) if dt_s > 0.0 => (x - last) / dt_s,
            _ => 0.0,
        };
        self.last_position_m = Some(x);
        let velocity = self.velocity.update(difference, dt_s);
        let omega = self.shaft_speed_rev_per_s(measurement);
        let lead = self
            .config
            .velocity_lead_s
            .unwrap_or_else(|| self.flow_path_lag_s(dt_s));
        let pressure_difference = measurement.pressure_a_pa - measurement.pressure_b_pa;
        let slow = slow_manifold(
            &self.nominal,
            &self.config,
            x,
            velocity,
            reference,
            omega,
            lead,
            pressure_difference,
        );
        let d_max = self.nominal.max_displacement_m3_per_rev;
        let desired = slow.desired_displacement_m3_per_rev;
        let desired_difference = match self.last_slow {
            Some((last, last_omega)) if dt_s > 0.0 => {
                // At this period's A_f: a change of the high line is a step, not a rate.
                let last_desired = desired_displacement(
                    &self.nominal,
                    last.desired_pressure_pa,
                    slow.flow_area_m2,
                    last.flow_velocity_m_per_s,
                    last_omega,
                );
                (desired - last_desired) / dt_s
            }
            _ => 0.0,
        };
        self.last_slow = Some((slow, omega));
        let desired_rate = self.desired_rate.update(desired_difference, dt_s);
        let displacement = self.displacement_m3_per_rev;
        let alpha = self.nominal.pump_rate_per_s;
        let fraction = match self.config.case {
            1 => desired / d_max,
            _ => case_2_fraction(
                displacement,
                desired,
                desired_rate,
                self.config.lambda2_per_s,
                alpha,
                d_max,
            ),
        }
        .clamp(-1.0, 1.0);
        let current = self.dead_zone.current_ma(fraction);
        // The nominal pump over the period: D → D_max·deadzone(i) with τ_p, exact for the hold.
        let target = d_max * self.prior.pump_dead_zone(current);
        self.displacement_m3_per_rev = displacement - (-alpha * dt_s).exp_m1() * (target - displacement);
        self.terms = Terms {
            velocity_m_per_s: velocity,
            slow,
            displacement_m3_per_rev: displacement,
            desired_rate_m3_per_rev_s: desired_rate,
            fraction,
        };
        Command {
            pump_current_ma: current,
            ..Command::default()
        }
    }

    fn config(&self) -> serde_json::Value {
        serde_json::to_value(self.config).unwrap_or_default()
    }

    fn diagnostics(&self, out: &mut Vec<Diagnostic>) {
        let t = &self.terms;
        out.push(("error_m", t.slow.error_m));
        out.push(("velocity_m_per_s", t.velocity_m_per_s));
        out.push(("s_l_m_per_s", t.slow.sliding_m_per_s));
        out.push(("v_m_per_s", t.slow.v_m_per_s));
        out.push(("v_dot_m_per_s2", t.slow.v_dot_m_per_s2));
        out.push(("required_force_n", t.slow.required_force_n));
        out.push(("area_m2", t.slow.area_m2));
        out.push(("flow_area_m2", t.slow.flow_area_m2));
        out.push(("desired_pressure_pa", t.slow.desired_pressure_pa));
        out.push((
            "desired_displacement_m3_per_rev",
            t.slow.desired_displacement_m3_per_rev,
        ));
        out.push(("desired_displacement_rate_m3_per_rev_s", t.desired_rate_m3_per_rev_s));
        out.push(("estimated_displacement_m3_per_rev", t.displacement_m3_per_rev));
        out.push(("displacement_demand", t.fraction));
    }
}

#[cfg(test)]
mod tests {
    //! The control-law algebra of Eqs. 3.14–3.26 on hand-computed numbers.

    use super::*;

    fn ch3() -> PlantParams {
        valveless_env::config::preset("ch3").unwrap()
    }

    fn diagnostic(c: &SingularPerturbation, name: &str) -> f64 {
        let mut out = Vec::new();
        c.diagnostics(&mut out);
        out.iter()
            .find(|(n, _)| *n == name)
            .unwrap_or_else(|| panic!("no `{name}`"))
            .1
    }

    #[test]
    fn slow_manifold_follows_eqs_3_14_to_3_19() {
        // A symmetric plant (A1 = A2 = A, P_r·(A1 − A2) = 0), M = 100 kg, b = 200 N·s/m,
        // g = 9.80665, no Coulomb friction, λ1 = 4, k = 4. At x = 0.21, ẋ = 0.05, x_d = 0.2,
        // ẋ_d = 0.1, ẍ_d = 0.3: e = 0.01, ė = −0.05, s_l = −0.05 + 0.04 = −0.01,
        // v = 0.1 − 0.04 = 0.06, v̇ = 0.3 + 0.2 = 0.5,
        // P_d·A = 200·0.05 + 980.665 + 100·0.5 + 100·4·0.01 = 1044.665 N.
        let mut prior = ch3();
        prior.cylinder.rod_diameter_m = 0.0;
        let nominal = Nominal::from_prior(&prior);
        let config = SingularPerturbationConfig {
            lambda1_per_s: 4.0,
            k_per_s: 4.0,
            ..SingularPerturbationConfig::default()
        };
        let r = Reference {
            position_m: 0.2,
            velocity_m_per_s: 0.1,
            acceleration_m_per_s2: 0.3,
        };
        let omega = 1000.0 / 60.0;
        let s = slow_manifold(&nominal, &config, 0.21, 0.05, &r, omega, 0.0, 1e6);
        let a = prior.cylinder.piston_area_m2();
        assert!((s.error_m - 0.01).abs() < 1e-15);
        assert!((s.sliding_m_per_s + 0.01).abs() < 1e-15);
        assert!((s.v_m_per_s - 0.06).abs() < 1e-15);
        assert!((s.v_dot_m_per_s2 - 0.5).abs() < 1e-14);
        assert!((s.required_force_n - 1044.665).abs() < 1e-9, "{}", s.required_force_n);
        assert_eq!(s.area_m2, a);
        assert!((s.desired_pressure_pa * a - 1044.665).abs() < 1e-9);
        // D_pd = (c_l·P_d + A·ẋ)/ω with c_l = C_ip + C_ext = 9.6e-12.
        let c_l = 9.5e-12 + 1e-13;
        let d_pd = (c_l * 1044.665 / a + a * 0.05) / omega;
        assert!((s.desired_displacement_m3_per_rev - d_pd).abs() < 1e-18);
        // With a lead of 20 ms the flow term's velocity moves along the slow manifold,
        // ẋ + τ·(v̇ − k·s_l) = 0.05 + 0.02·(0.5 + 0.04); P_d is unchanged.
        let led = slow_manifold(&nominal, &config, 0.21, 0.05, &r, omega, 0.02, 1e6);
        assert_eq!(led.desired_pressure_pa, s.desired_pressure_pa);
        let d_led = (c_l * 1044.665 / a + a * (0.05 + 0.02 * 0.54)) / omega;
        assert!((led.desired_displacement_m3_per_rev - d_led).abs() < 1e-18);
    }

    #[test]
    fn default_lead_is_the_lag_of_the_flow_path() {
        // ch3 at 100 Hz: dt/2 = 5 ms, τ_v/2 = 5 ms; case 2 with α = 62.5 1/s, λ2 = 30:
        // (0.625/(1 − e^(−0.625)) − 1)/30 = 11.5 ms; case 1: τ_p + dt/2 = 21 ms.
        let prior = ch3();
        let sp = SingularPerturbation::new(SingularPerturbationConfig::default(), &prior).unwrap();
        let pump = (0.625 / (1.0 - (-0.625f64).exp()) - 1.0) / 30.0;
        let lag = sp.flow_path_lag_s(0.01);
        assert!((lag - (0.01 + pump)).abs() < 1e-12, "{lag}");
        assert!((0.021..0.022).contains(&lag));
        let case_1 = SingularPerturbationConfig {
            case: 1,
            ..SingularPerturbationConfig::default()
        };
        let sp = SingularPerturbation::new(case_1, &prior).unwrap();
        assert!((sp.flow_path_lag_s(0.01) - (0.01 + 0.016 + 0.005)).abs() < 1e-12);
    }

    #[test]
    fn case_1_commands_eq_3_24() {
        // u = (c_l·P_d + A·ẋ)/(k_p·ω): the rod at rest on the reference (first update, ẋ = 0,
        // e = 0) needs P_d = (M·g − (A1 − A2)·P_r)/A1 and only the leakage flow c_l·P_d.
        let prior = ch3();
        let config = SingularPerturbationConfig {
            case: 1,
            ..SingularPerturbationConfig::default()
        };
        let mut sp = SingularPerturbation::new(config, &prior).unwrap();
        let m = Measurement {
            position_m: 0.3,
            shaft_speed_rpm: 1200.0,
            ..Measurement::default()
        };
        let r = Reference {
            position_m: 0.3,
            ..Reference::default()
        };
        let u = sp.update(&m, &r, 0.01);
        let (a1, a2) = (prior.cylinder.piston_area_m2(), prior.cylinder.annulus_area_m2());
        let p_r = prior.valves.charge_pressure_pa;
        let p_d = (100.0 * 9.80665 - (a1 - a2) * p_r) / a1;
        assert!((diagnostic(&sp, "desired_pressure_pa") - p_d).abs() < 1e-6);
        let c_l = 9.6e-12;
        let k_p = prior.pump.max_displacement_m3_per_rev; // per unit δ
        let omega = 1200.0 / 60.0; // measured, not the nominal 1000 rpm
        let delta = (c_l * p_d + a1 * 0.0) / (k_p * omega);
        assert!((diagnostic(&sp, "displacement_demand") - delta).abs() < 1e-15);
        // ch3 has no dead zone: i = δ·1000 mA.
        assert!((u.pump_current_ma - 1000.0 * delta).abs() < 1e-12);
        // Only the leakage flow, about 1% of full displacement at 1200 rpm.
        assert!(
            (0.005..0.015).contains(&delta),
            "holding takes only the leakage: {delta}"
        );
    }

    #[test]
    fn case_2_commands_eq_3_26() {
        // u = (−λ2·(D_p − D_pd) + Ḋ_pd + α·D_p)/(α·k_p): λ2 = 30, α = 1/0.016 = 62.5,
        // D_p = 10 cm³/rev, D_pd = 12 cm³/rev, Ḋ_pd = 50 cm³/rev/s, D_max = 45 cm³/rev:
        // (−30·(−2) + 50 + 625)/(62.5·45) = 735/2812.5.
        let u = case_2_fraction(10e-6, 12e-6, 50e-6, 30.0, 62.5, 45e-6);
        assert!((u - 735.0 / 2812.5).abs() < 1e-12, "{u}");
        // At D_p = D_pd and Ḋ_pd = 0 it holds the displacement: u·k_p = D_p.
        assert!((case_2_fraction(12e-6, 12e-6, 0.0, 30.0, 62.5, 45e-6) * 45e-6 - 12e-6).abs() < 1e-18);
    }

    #[test]
    fn case_2_pump_estimate_follows_the_nominal_first_order_pump() {
        // Case 2 in the controller: the first update has D̂_p = 0 and Ḋ_pd = 0, so
        // u = λ2·D_pd/(α·D_max); then D̂_p moves towards D_max·u by 1 − e^(−α·dt).
        let prior = ch3();
        let mut sp = SingularPerturbation::new(SingularPerturbationConfig::default(), &prior).unwrap();
        let m = Measurement {
            position_m: 0.3,
            shaft_speed_rpm: 1000.0,
            ..Measurement::default()
        };
        let r = Reference {
            position_m: 0.3,
            ..Reference::default()
        };
        sp.update(&m, &r, 0.01);
        let d_pd = diagnostic(&sp, "desired_displacement_m3_per_rev");
        let alpha = 62.5;
        let u = 30.0 * d_pd / (alpha * 45e-6);
        assert!((diagnostic(&sp, "displacement_demand") - u).abs() < 1e-15);
        assert_eq!(diagnostic(&sp, "estimated_displacement_m3_per_rev"), 0.0);
        sp.update(&m, &r, 0.01);
        let expected = 45e-6 * u * -(-alpha * 0.01f64).exp_m1();
        assert!((diagnostic(&sp, "estimated_displacement_m3_per_rev") - expected).abs() < 1e-18);
    }

    #[test]
    fn pulling_load_uses_the_rod_side_area() {
        // No gravity and a reference to retract at 1 m/s²: F_req < (A1 − A2)·P_r, so line B is
        // the high line, A = A2 and P_d < 0.
        let mut prior = valveless_env::config::preset("testbed").unwrap();
        prior.load.gravity_m_per_s2 = 0.0;
        let nominal = Nominal::from_prior(&prior);
        let config = SingularPerturbationConfig::default();
        let r = Reference {
            position_m: 0.2,
            velocity_m_per_s: 0.0,
            acceleration_m_per_s2: -1.0,
        };
        let s = slow_manifold(&nominal, &config, 0.2, 0.0, &r, 1000.0 / 60.0, 0.0, -1e5);
        let a2 = prior.cylinder.annulus_area_m2();
        assert_eq!(s.area_m2, a2);
        let return_force = (prior.cylinder.piston_area_m2() - a2) * prior.valves.charge_pressure_pa;
        assert!((s.desired_pressure_pa - (-15.0 - return_force) / a2).abs() < 1e-6);
    }

    #[test]
    fn flow_term_takes_the_area_of_the_line_that_is_high() {
        // Testbed with 81.6 kg added, on the reference while it retracts at 0.1 m/s: F_req ≥
        // (A1 − A2)·P_r, so the force asks for line A (A = A1, P_d > 0) whatever the pressures
        // say; the flow term takes A1 while p_a − p_b ≥ 0 and A2 while line B is high.
        let mut prior = valveless_env::config::preset("testbed").unwrap();
        prior.load.added_mass_kg = 81.6;
        let nominal = Nominal::from_prior(&prior);
        let config = SingularPerturbationConfig::default();
        let r = Reference {
            position_m: 0.2,
            velocity_m_per_s: -0.1,
            acceleration_m_per_s2: 0.0,
        };
        let omega = 1000.0 / 60.0;
        let (a1, a2) = (prior.cylinder.piston_area_m2(), prior.cylinder.annulus_area_m2());
        let a_high = slow_manifold(&nominal, &config, 0.2, -0.1, &r, omega, 0.015, 2e5);
        let b_high = slow_manifold(&nominal, &config, 0.2, -0.1, &r, omega, 0.015, -2e5);
        for s in [&a_high, &b_high] {
            assert_eq!(s.area_m2, a1);
            assert_eq!(s.desired_pressure_pa, a_high.desired_pressure_pa);
            assert!(s.desired_pressure_pa > 0.0);
        }
        assert_eq!((a_high.flow_area_m2, b_high.flow_area_m2), (a1, a2));
        let c_l = 9.5e-12 + 1e-13;
        for (s, area) in [(&a_high, a1), (&b_high, a2)] {
            let d_pd = (c_l * s.desired_pressure_pa + area * s.flow_velocity_m_per_s) / omega;
            assert!((s.desired_displacement_m3_per_rev - d_pd).abs() < 1e-18);
        }
    }

    #[test]
    fn a_change_of_the_high_line_is_a_step_of_d_pd_and_no_rate() {
        // The rod on a ramp reference at 0.05 m/s, line A high, until the velocity filter has
        // settled (Ḋ_pd → 0); then the pressures report line B high. D_pd steps by
        // (A2 − A1)·ẋ/ω, and Ḋ_pd stays at zero instead of that step over one period.
        let prior = valveless_env::config::preset("testbed").unwrap();
        let mut sp = SingularPerturbation::new(SingularPerturbationConfig::default(), &prior).unwrap();
        let dt = 0.02;
        let p0 = prior.valves.charge_pressure_pa;
        let update = |sp: &mut SingularPerturbation, k: usize, b_high: bool| {
            let t = k as f64 * dt;
            let m = Measurement {
                position_m: 0.2 + 0.05 * t,
                pressure_a_pa: if b_high { p0 } else { p0 + 5e5 },
                pressure_b_pa: if b_high { p0 + 5e5 } else { p0 },
                shaft_speed_rpm: 1000.0,
                ..Measurement::default()
            };
            let r = Reference {
                position_m: 0.2 + 0.05 * t,
                velocity_m_per_s: 0.05,
                acceleration_m_per_s2: 0.0,
            };
            sp.update(&m, &r, dt);
        };
        for k in 0..100 {
            update(&mut sp, k, false);
        }
        let before = diagnostic(&sp, "desired_displacement_m3_per_rev");
        assert!(diagnostic(&sp, "desired_displacement_rate_m3_per_rev_s").abs() < 1e-15);
        update(&mut sp, 100, true);
        let (a1, a2) = (prior.cylinder.piston_area_m2(), prior.cylinder.annulus_area_m2());
        let step = diagnostic(&sp, "desired_displacement_m3_per_rev") - before;
        assert!((step - (a2 - a1) * 0.05 / (1000.0 / 60.0)).abs() < 1e-12, "{step}");
        assert_eq!(diagnostic(&sp, "flow_area_m2"), a2);
        let rate = diagnostic(&sp, "desired_displacement_rate_m3_per_rev_s");
        assert!(rate.abs() < 1e-6 * step.abs() / dt, "{rate} against {}", step / dt);
    }

    #[test]
    fn invalid_configurations_name_the_field() {
        let prior = ch3();
        let err = SingularPerturbation::new(
            SingularPerturbationConfig {
                case: 3,
                ..Default::default()
            },
            &prior,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(err.contains("case = 3"), "{err}");
        let err = SingularPerturbation::new(
            SingularPerturbationConfig {
                k_per_s: -1.0,
                ..Default::default()
            },
            &prior,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(err.contains("k_per_s = -1"), "{err}");
        let d = SingularPerturbationConfig::default();
        let cases = [
            (
                SingularPerturbationConfig {
                    lambda1_per_s: f64::NAN,
                    ..d
                },
                "lambda1_per_s = NaN: must be finite and > 0",
            ),
            (
                SingularPerturbationConfig {
                    lambda2_per_s: 0.0,
                    ..d
                },
                "lambda2_per_s = 0: must be finite and > 0",
            ),
            (
                SingularPerturbationConfig {
                    velocity_time_constant_s: -0.01,
                    ..d
                },
                "velocity_time_constant_s = -0.01: must be finite and ≥ 0",
            ),
            (
                SingularPerturbationConfig {
                    displacement_rate_time_constant_s: f64::INFINITY,
                    ..d
                },
                "displacement_rate_time_constant_s = inf: must be finite and ≥ 0",
            ),
            (
                SingularPerturbationConfig {
                    coulomb_velocity_m_per_s: -1.0,
                    ..d
                },
                "coulomb_velocity_m_per_s = -1: must be finite and ≥ 0",
            ),
            (
                SingularPerturbationConfig {
                    activation_threshold: 1.0,
                    ..d
                },
                "activation_threshold = 1: must be in [0, 1)",
            ),
            (
                SingularPerturbationConfig {
                    velocity_lead_s: Some(-0.02),
                    ..d
                },
                "velocity_lead_s = -0.02: must be finite and ≥ 0",
            ),
            (
                SingularPerturbationConfig {
                    velocity_lead_s: Some(f64::NAN),
                    ..d
                },
                "velocity_lead_s = NaN: must be finite and ≥ 0",
            ),
        ];
        for (config, expected) in cases {
            let e = SingularPerturbation::new(config, &prior)
                .expect_err("rejected")
                .to_string();
            assert!(e.contains("controller `sp`") && e.contains(expected), "{e}");
        }
        let printed = SingularPerturbationConfig {
            velocity_lead_s: Some(0.0),
            ..d
        };
        assert!(
            SingularPerturbation::new(printed, &prior).is_ok(),
            "a zero lead is the law as printed"
        );
    }
}
