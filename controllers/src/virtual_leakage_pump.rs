//! `vl-pump`: software virtual leakage through the pump command, for fast pumps (§4.5,
//! Eq. 4.21; the backhoe preset).
//!
//! Where the limit cycle is slower than the pump ("the frequency of limit cycles is relative
//! low, the bandwidth of the control efforts can be higher than the frequency of the limit
//! cycle"), the leakage that the flow-control valves of §4.4 realize physically can be made by
//! the pump: "the control input is Flow' − C_virtual·P" in
//!
//! ```text
//! ε·Ṗ = (Flow' − C_virtual·P) − A·ẋ − C·P                                   (4.21)
//! ```
//!
//! with P = p_a − p_b, the measured pressure difference. The virtual leakage adds to C the
//! damping of Eq. 4.15 (ξ = C·√m / (2A·√ε)) without throttling any oil ("the static pressure
//! would consume lots of energy", §4.5).
//!
//! # As an inner loop
//!
//! `vl-pump` supplies only the `− C_virtual·P` part; Flow' is the outer loop's (`p+vl-pump`).
//! The virtual flow Q_v = −C_virtual·P becomes a displacement fraction with the nominal pump,
//! `Δδ = Q_v / (D_max·n/60)` (n the measured shaft speed, the nominal one while the reading is
//! not positive), and a **current increment** through the slope of the dead zone (Fig. 7.2),
//! `Δi = Δδ·(i_b − i_a)`, with no dead-zone offset. [`crate::composite::Composite`] adds the
//! currents: i = i_outer + Δi. The pump's map from current to displacement is linear with
//! slope 1/(i_b − i_a) only outside the dead zone, so the sum realizes δ_outer + Δδ only while
//! i_outer and i_outer + Δi lie on the same side beyond ±i_a (below ±i_b): an outer command at
//! rest (0 mA, or inside ±i_a) swallows the increment, and an increment that carries the sum
//! across the dead zone loses up to 2·i_a of it. Alone (no outer loop, like the open-loop
//! simulation of Fig. 4.17) it therefore acts only on a pump without dead zone (the `ch3`
//! preset) or where |Δi| > i_a.
//!
//! # Activation
//!
//! `activation = "always"` (default): Eq. 4.21 as written, the virtual leakage acts at every
//! pressure, as a physical leakage would ("the control can be implemented by pump control
//! efforts"). Like any leakage it draws a steady flow C_virtual·P that the outer loop makes up:
//! an outer loop without integral action holds a standing error C_virtual·P/(Q_full·K_p) for
//! it where the pump has no dead zone (`p+vl-pump` on `ch3-step`: 80 mm at 0.86 MPa); behind
//! the testbed's and backhoe's dead zone the draw vanishes whenever the outer loop commands
//! zero current at rest. `activation = "band"`: only near the critical region, with the u_p
//! ramp of `vl` (Fig. 4.15) on the mean pressures of Eq. 4.19: full while |P̄a − P̄b| ≤ P_os,
//! falling linearly to 0 at 2·P_os. On the slow boom of the closed-loop tests
//! (`benchmarks/tests/thesis_controllers_ch3.rs`) the band with its defaults does not remove
//! the limit cycle (the mean pressures of a 2.6 Hz cycle swing through the band), `always`
//! does.

use crate::filters::LowPass;
use crate::{Command, Controller, ControllerError, Diagnostic, Measurement, PlantParams, Range, Reference};
use serde::{Deserialize, Serialize};

/// When the virtual leakage acts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// At every pressure (Eq. 4.21 as written).
    Always,
    /// Only while the mean pressures are close, with the ramp of Fig. 4.15.
    Band,
}

/// Configuration of [`VirtualLeakagePump`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VirtualLeakagePumpConfig {
    /// C_virtual [m³/(s·Pa)]. Default 2e-10: on the backhoe preset (A1 = 8.1e-3 m², V_a ≈
    /// 5.5e-3 m³ at mid-stroke, 1500 kg) Eq. 4.15 gives ξ ≈ 8.4e8·C ≈ 0.17 from the virtual
    /// leakage alone, 12 times the preset's own leakage; its steady draw at the boom's 1.8 MPa
    /// is 0.36 L/s, 13% of full displacement at 2200 rpm. A scan on the slow boom of the
    /// closed-loop tests (`p+vl-pump`, in-period pressure peak-to-peak; `p` alone 306 kPa):
    /// 5e-11: 78 kPa, 1e-10: 26, 2e-10: 13, 5e-10: 24, 1e-9: 87, 2e-9: 342 (oscillating) —
    /// beyond ~5e-10 the 16 ms pump and the 100 Hz sampling turn the feedback into excitation.
    pub c_virtual_m3_per_s_pa: f64,
    /// When it acts. Default always.
    pub activation: Activation,
    /// P_os of the band activation [Pa]. Default 0.2 MPa (as `vl`).
    pub band_pa: f64,
    /// τ1 of the mean-pressure filter of the band activation (Eq. 4.19) [s]. Default 0.05.
    pub mean_time_constant_s: f64,
}

impl Default for VirtualLeakagePumpConfig {
    fn default() -> Self {
        Self {
            c_virtual_m3_per_s_pa: 2e-10,
            activation: Activation::Always,
            band_pa: 0.2e6,
            mean_time_constant_s: 0.05,
        }
    }
}

impl VirtualLeakagePumpConfig {
    /// Checks the ranges: C_virtual and τ1 ≥ 0 (a negative C_virtual is a virtual source that
    /// pumps energy into the mode), the band P_os > 0 (the activation ramps over
    /// [P_os, 2·P_os]).
    pub fn validate(&self) -> Result<(), ControllerError> {
        ControllerError::check(
            "vl-pump",
            &[
                ("c_virtual_m3_per_s_pa", self.c_virtual_m3_per_s_pa, Range::NonNegative),
                ("band_pa", self.band_pa, Range::Positive),
                ("mean_time_constant_s", self.mean_time_constant_s, Range::NonNegative),
            ],
        )
    }
}

/// The virtual leakage of Eq. 4.21 realized by the pump.
#[derive(Clone, Debug)]
pub struct VirtualLeakagePump {
    config: VirtualLeakagePumpConfig,
    max_displacement_m3_per_rev: f64,
    nominal_shaft_speed_rpm: f64,
    /// i_b − i_a of the nominal dead zone [mA].
    dead_zone_slope_ma: f64,
    mean: [LowPass; 2],
    terms: Terms,
}

/// The terms of the last update.
#[derive(Clone, Copy, Debug, Default)]
struct Terms {
    pressure_pa: f64,
    activation: f64,
    flow_m3_per_s: f64,
    fraction: f64,
    current_ma: f64,
}

impl VirtualLeakagePump {
    /// A `vl-pump` loop for the nominal plant `prior`; rejects a configuration out of range
    /// ([`VirtualLeakagePumpConfig::validate`]).
    pub fn new(config: VirtualLeakagePumpConfig, prior: &PlantParams) -> Result<Self, ControllerError> {
        config.validate()?;
        Ok(Self {
            max_displacement_m3_per_rev: prior.pump.max_displacement_m3_per_rev,
            nominal_shaft_speed_rpm: prior.pump.shaft_speed_rpm,
            dead_zone_slope_ma: prior.pump.full_displacement_current_ma - prior.pump.dead_zone_start_ma,
            mean: [LowPass::new(config.mean_time_constant_s); 2],
            config,
            terms: Terms::default(),
        })
    }

    /// The band factor of Fig. 4.15 (1 inside P_os, 0 beyond 2·P_os) for |ΔP̄|.
    fn band(&self, difference_pa: f64) -> f64 {
        let band = self.config.band_pa;
        let d = difference_pa.abs();
        if d <= band {
            1.0
        } else if d < 2.0 * band {
            2.0 - d / band
        } else {
            0.0
        }
    }
}

impl Controller for VirtualLeakagePump {
    fn name(&self) -> String {
        "vl-pump".into()
    }

    fn reset(&mut self) {
        self.mean.iter_mut().for_each(LowPass::reset);
        self.terms = Terms::default();
    }

    fn update(&mut self, measurement: &Measurement, _reference: &Reference, dt_s: f64) -> Command {
        let (pa, pb) = (measurement.pressure_a_pa, measurement.pressure_b_pa);
        let mean_a = self.mean[0].update(pa, dt_s);
        let mean_b = self.mean[1].update(pb, dt_s);
        let activation = match self.config.activation {
            Activation::Always => 1.0,
            Activation::Band => self.band(mean_a - mean_b),
        };
        let pressure = pa - pb;
        let flow = -activation * self.config.c_virtual_m3_per_s_pa * pressure;
        let rpm = if measurement.shaft_speed_rpm > 0.0 && measurement.shaft_speed_rpm.is_finite() {
            measurement.shaft_speed_rpm
        } else {
            self.nominal_shaft_speed_rpm
        };
        let full_flow = self.max_displacement_m3_per_rev * rpm / 60.0;
        let fraction = if full_flow > 0.0 { flow / full_flow } else { 0.0 };
        let current = fraction * self.dead_zone_slope_ma;
        self.terms = Terms {
            pressure_pa: pressure,
            activation,
            flow_m3_per_s: flow,
            fraction,
            current_ma: current,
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
        out.push(("pressure_difference_pa", t.pressure_pa));
        out.push(("activation", t.activation));
        out.push(("virtual_flow_m3_per_s", t.flow_m3_per_s));
        out.push(("displacement_increment", t.fraction));
        out.push(("current_increment_ma", t.current_ma));
    }
}

#[cfg(test)]
mod tests {
    //! Eq. 4.21's virtual flow −C_virtual·P through the nominal pump, on hand-computed numbers.

    use super::*;

    fn backhoe() -> PlantParams {
        valveless_env::config::preset("backhoe").unwrap()
    }

    fn measurement(pa: f64, pb: f64, rpm: f64) -> Measurement {
        Measurement {
            pressure_a_pa: pa,
            pressure_b_pa: pb,
            shaft_speed_rpm: rpm,
            ..Measurement::default()
        }
    }

    #[test]
    fn virtual_flow_becomes_a_current_increment_through_the_dead_zone_slope() {
        // C_v = 2e-10, P = 3 MPa − 1.38 MPa: Q_v = −2e-10·P; at 2200 rpm the full flow is
        // 78 cm³/rev·2200/60 = 2.86 L/s; Δi = Q_v/Q_full·(1650 − 630) mA.
        let prior = backhoe();
        let mut c = VirtualLeakagePump::new(VirtualLeakagePumpConfig::default(), &prior).unwrap();
        let (pa, pb) = (3.0e6, 1.38e6);
        let u = c.update(&measurement(pa, pb, 2200.0), &Reference::default(), 0.01);
        let q = -2e-10 * (pa - pb);
        let full = prior.pump.max_displacement_m3_per_rev * 2200.0 / 60.0;
        let di = q / full * 1020.0;
        assert!((u.pump_current_ma - di).abs() < 1e-9, "{} vs {di}", u.pump_current_ma);
        assert!(
            di < 0.0 && di > -200.0,
            "a small correction towards retraction: {di} mA"
        );
        assert_eq!((u.valve_a, u.valve_b), (0.0, 0.0));
        // The measured speed matters: at half the speed the same flow takes twice the stroke.
        let u_half = c.update(&measurement(pa, pb, 1100.0), &Reference::default(), 0.01);
        assert!((u_half.pump_current_ma - 2.0 * di).abs() < 1e-9);
    }

    #[test]
    fn composed_with_an_outer_loop_the_increment_adds_to_its_current() {
        let prior = backhoe();
        let mut alone = VirtualLeakagePump::new(VirtualLeakagePumpConfig::default(), &prior).unwrap();
        let mut both = crate::make("p+vl-pump", &prior, &serde_json::Value::Null).unwrap();
        let mut p = crate::make("p", &prior, &serde_json::Value::Null).unwrap();
        let m = Measurement {
            position_m: 0.2,
            ..measurement(2.5e6, 1.4e6, 2200.0)
        };
        let r = Reference {
            position_m: 0.3,
            ..Reference::default()
        };
        let sum = both.update(&m, &r, 0.01).pump_current_ma;
        let parts = p.update(&m, &r, 0.01).pump_current_ma + alone.update(&m, &r, 0.01).pump_current_ma;
        assert_eq!(sum, parts);
        // Outside the dead zone the displacements add: δ(i_p + Δi) = δ_p + Δδ.
        let mut out = Vec::new();
        alone.diagnostics(&mut out);
        let dd = out.iter().find(|(n, _)| *n == "displacement_increment").unwrap().1;
        let delta_p = prior.pump_dead_zone(p.update(&m, &r, 0.01).pump_current_ma);
        assert!((prior.pump_dead_zone(sum) - (delta_p + dd)).abs() < 1e-12);
    }

    #[test]
    fn band_activation_follows_fig_4_15_on_the_mean_pressures() {
        let prior = backhoe();
        let config = VirtualLeakagePumpConfig {
            activation: Activation::Band,
            ..VirtualLeakagePumpConfig::default()
        };
        let mut c = VirtualLeakagePump::new(config, &prior).unwrap();
        for (difference, expected) in [(0.1e6, 1.0), (0.3e6, 0.5), (0.5e6, 0.0), (-0.3e6, 0.5)] {
            c.reset();
            let p0 = 1.38e6;
            let m = measurement(p0 + difference, p0, 2200.0);
            let u = c.update(&m, &Reference::default(), 0.01);
            let full = prior.pump.max_displacement_m3_per_rev * 2200.0 / 60.0;
            let di = -expected * 2e-10 * difference / full * 1020.0;
            assert!(
                (u.pump_current_ma - di).abs() < 1e-9,
                "ΔP {difference}: {}",
                u.pump_current_ma
            );
        }
        let err = VirtualLeakagePump::new(
            VirtualLeakagePumpConfig {
                c_virtual_m3_per_s_pa: -1.0,
                ..Default::default()
            },
            &prior,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(err.contains("c_virtual_m3_per_s_pa = -1"), "{err}");
    }

    #[test]
    fn each_field_out_of_range_is_rejected_naming_the_field_and_the_value() {
        let prior = backhoe();
        let d = VirtualLeakagePumpConfig::default();
        let cases = [
            (
                VirtualLeakagePumpConfig {
                    c_virtual_m3_per_s_pa: f64::NAN,
                    ..d
                },
                "c_virtual_m3_per_s_pa = NaN: must be finite and ≥ 0",
            ),
            (
                VirtualLeakagePumpConfig { band_pa: 0.0, ..d },
                "band_pa = 0: must be finite and > 0",
            ),
            (
                VirtualLeakagePumpConfig {
                    band_pa: f64::INFINITY,
                    ..d
                },
                "band_pa = inf: must be finite and > 0",
            ),
            (
                VirtualLeakagePumpConfig {
                    mean_time_constant_s: -0.05,
                    ..d
                },
                "mean_time_constant_s = -0.05: must be finite and ≥ 0",
            ),
        ];
        for (config, expected) in cases {
            let e = VirtualLeakagePump::new(config, &prior)
                .expect_err("rejected")
                .to_string();
            assert!(e.contains("controller `vl-pump`") && e.contains(expected), "{e}");
        }
    }
}
