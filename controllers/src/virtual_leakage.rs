//! `vl`: the inner loop on the flow-control valves 4a/4b that stabilizes the circuit (§4.4).
//!
//! A controlled leakage from a line to the charge line adds damping to the hydraulic mode
//! (Eq. 4.15: ξ = C·√m / (2A·√ε)), so the pressures settle on one side of the p_a = p_b line of
//! the pressure plane and the shuttle valve stops switching (Theorem 4.4). Per valve,
//! `u = u_p + u_s + u_t` (Eq. 4.17), clamped to [0, 1]:
//!
//! - mean pressures `P̄ = f_τ1(P)` (Eqs. 4.18–4.19) and oscillation envelope
//!   `ΔP = f_τ2(|P − P̄|)` (Eq. 4.20);
//! - `u_p` (oscillation compensation, Fig. 4.15): `gain` while |P̄_b − P̄_a| ≤ P_os, ramping to 0
//!   at 2·P_os, 0 beyond; the same for both valves;
//! - `u_s` (sliding to the desired region): the thesis opens valve 4a fully when "P̄_b > P_error",
//!   with P_error "a bound of maximal pressure drop on the shuttle valve when the valve is
//!   operated". We read it as: valve 4a opens fully when line B is the high line (P̄_b > P̄_a)
//!   while line A stands more than P_error above charge pressure, i.e. the shuttle valve has
//!   failed to connect line A to the charge line; 4b mirrored. The opened line is the one that
//!   should be at charge pressure, so this costs no energy in the desired region;
//! - `u_t = κ·ΔP̄` (tracking transients, optional: κ = 0 by default).

use crate::filters::LowPass;
use crate::{Command, Controller, ControllerError, Diagnostic, Measurement, PlantParams, Range, Reference};
use serde::{Deserialize, Serialize};

/// Configuration of [`VirtualLeakage`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VirtualLeakageConfig {
    /// τ1 of the mean-pressure filter [s]. §4.4 suggests 1/(20π) s ≈ 16 ms for its DSP; at the
    /// 50 Hz of the outer loop that is barely one period, so the default is 50 ms.
    pub mean_time_constant_s: f64,
    /// τ2 of the oscillation-envelope filter [s].
    pub envelope_time_constant_s: f64,
    /// P_os: the pressure difference below which oscillations are compensated [Pa]. §4.3 gives
    /// "for example, 20 psi"; the default 0.2 MPa (29 psi) is calibrated so that Table 5.3 holds
    /// on the testbed preset sampled at 50 Hz, where the mean pressures of Eq. 4.19 are
    /// noisier than on the thesis' DSP (see the README's calibration notes).
    pub oscillation_band_pa: f64,
    /// `gain` of u_p: the valve opening while compensating [-]. Default 0.5: fully open, the
    /// testbed's flow-control valve leaks so much that the on/off switching of u_p itself
    /// excites the lines at 142.8 kg.
    pub oscillation_gain: f64,
    /// P_error: the largest pressure drop on the open shuttle valve [Pa].
    pub shuttle_drop_bound_pa: f64,
    /// Opening commanded by u_s [-] ("Full_Open").
    pub sliding_opening: f64,
    /// κ of u_t [1/Pa]; 0 disables the tracking compensation.
    pub tracking_gain_per_pa: f64,
}

impl Default for VirtualLeakageConfig {
    fn default() -> Self {
        Self {
            mean_time_constant_s: 0.05,
            envelope_time_constant_s: 0.1,
            oscillation_band_pa: 0.2e6,
            oscillation_gain: 0.5,
            shuttle_drop_bound_pa: 50.0 * valveless_env::units::PA_PER_PSI,
            sliding_opening: 1.0,
            tracking_gain_per_pa: 0.0,
        }
    }
}

impl VirtualLeakageConfig {
    /// Checks the ranges: time constants, P_error and κ ≥ 0, the band P_os > 0 (u_p ramps over
    /// [P_os, 2·P_os]), and the openings `oscillation_gain` and `sliding_opening` in [0, 1].
    pub fn validate(&self) -> Result<(), ControllerError> {
        ControllerError::check(
            "vl",
            &[
                ("mean_time_constant_s", self.mean_time_constant_s, Range::NonNegative),
                (
                    "envelope_time_constant_s",
                    self.envelope_time_constant_s,
                    Range::NonNegative,
                ),
                ("oscillation_band_pa", self.oscillation_band_pa, Range::Positive),
                ("oscillation_gain", self.oscillation_gain, Range::Fraction),
                ("shuttle_drop_bound_pa", self.shuttle_drop_bound_pa, Range::NonNegative),
                ("sliding_opening", self.sliding_opening, Range::Fraction),
                ("tracking_gain_per_pa", self.tracking_gain_per_pa, Range::NonNegative),
            ],
        )
    }
}

/// The inner stabilizing loop of §4.4.
#[derive(Clone, Debug)]
pub struct VirtualLeakage {
    config: VirtualLeakageConfig,
    charge_pressure_pa: f64,
    mean: [LowPass; 2],
    envelope: [LowPass; 2],
    terms: Terms,
}

/// The terms of the last update, per valve (index 0 = 4a on line A, 1 = 4b on line B).
#[derive(Clone, Copy, Debug, Default)]
struct Terms {
    oscillation: f64,
    sliding: [f64; 2],
    tracking: [f64; 2],
}

impl VirtualLeakage {
    /// A `vl` loop for the nominal plant `prior` (it uses the charge pressure P0); rejects a
    /// configuration out of range ([`VirtualLeakageConfig::validate`]) and a circuit without
    /// the flow-control valves it drives.
    pub fn new(config: VirtualLeakageConfig, prior: &PlantParams) -> Result<Self, ControllerError> {
        config.validate()?;
        let circuit = prior.valves.circuit;
        if !circuit.has_flow_control_valves() {
            return Err(ControllerError::UnsupportedCircuit {
                controller: "vl".into(),
                circuit: valveless_env::params::Choice::name(circuit).into(),
                needs: "the flow-control valves 4a/4b of Fig. 4.1".into(),
            });
        }
        Ok(Self {
            charge_pressure_pa: prior.valves.charge_pressure_pa,
            mean: [LowPass::new(config.mean_time_constant_s); 2],
            envelope: [LowPass::new(config.envelope_time_constant_s); 2],
            config,
            terms: Terms::default(),
        })
    }

    /// u_p of Fig. 4.15 for the mean pressure difference `difference_pa`.
    fn oscillation_term(&self, difference_pa: f64) -> f64 {
        let c = &self.config;
        let d = difference_pa.abs();
        if d > 2.0 * c.oscillation_band_pa {
            0.0
        } else if d > c.oscillation_band_pa {
            c.oscillation_gain * (2.0 - d / c.oscillation_band_pa)
        } else {
            c.oscillation_gain
        }
    }
}

impl Controller for VirtualLeakage {
    fn name(&self) -> String {
        "vl".into()
    }

    fn reset(&mut self) {
        self.mean
            .iter_mut()
            .chain(self.envelope.iter_mut())
            .for_each(LowPass::reset);
        self.terms = Terms::default();
    }

    fn update(&mut self, measurement: &Measurement, _reference: &Reference, dt_s: f64) -> Command {
        let c = self.config;
        let p = [measurement.pressure_a_pa, measurement.pressure_b_pa];
        let mean = [self.mean[0].update(p[0], dt_s), self.mean[1].update(p[1], dt_s)];
        let envelope = [
            self.envelope[0].update((p[0] - mean[0]).abs(), dt_s),
            self.envelope[1].update((p[1] - mean[1]).abs(), dt_s),
        ];
        self.terms.oscillation = self.oscillation_term(mean[1] - mean[0]);
        let mut opening = [0.0; 2];
        for k in 0..2 {
            let other = 1 - k;
            let stuck_above_charge = mean[k] - self.charge_pressure_pa > c.shuttle_drop_bound_pa;
            self.terms.sliding[k] = if mean[other] > mean[k] && stuck_above_charge {
                c.sliding_opening
            } else {
                0.0
            };
            self.terms.tracking[k] = c.tracking_gain_per_pa * envelope[k];
            opening[k] = (self.terms.oscillation + self.terms.sliding[k] + self.terms.tracking[k]).clamp(0.0, 1.0);
        }
        Command {
            pump_current_ma: 0.0,
            valve_a: opening[0],
            valve_b: opening[1],
        }
    }

    fn config(&self) -> serde_json::Value {
        serde_json::to_value(self.config).unwrap_or_default()
    }

    fn diagnostics(&self, out: &mut Vec<Diagnostic>) {
        out.push(("u_p", self.terms.oscillation));
        out.push(("u_s_a", self.terms.sliding[0]));
        out.push(("u_s_b", self.terms.sliding[1]));
        out.push(("u_t_a", self.terms.tracking[0]));
        out.push(("u_t_b", self.terms.tracking[1]));
    }
}

#[cfg(test)]
mod tests {
    //! The §4.4 inner loop fed constant pressures: the mean filters (Eqs. 4.18–4.19) settle and
    //! the valve commands show u_p of Fig. 4.15 and the sliding term u_s.

    use super::*;

    const DT_S: f64 = 0.02;

    fn testbed_vl() -> (VirtualLeakage, f64) {
        let prior = valveless_env::config::preset("testbed").unwrap();
        let vl = VirtualLeakage::new(VirtualLeakageConfig::default(), &prior).unwrap();
        (vl, prior.valves.charge_pressure_pa)
    }

    fn measurement(pressure_a_pa: f64, pressure_b_pa: f64) -> Measurement {
        Measurement {
            pressure_a_pa,
            pressure_b_pa,
            ..Measurement::default()
        }
    }

    /// 100 updates (2 s, forty times τ1) at constant pressures; the last command.
    fn settle(vl: &mut VirtualLeakage, pressure_a_pa: f64, pressure_b_pa: f64) -> Command {
        let m = measurement(pressure_a_pa, pressure_b_pa);
        let mut command = Command::default();
        for _ in 0..100 {
            command = vl.update(&m, &Reference::default(), DT_S);
        }
        command
    }

    fn diagnostic(vl: &VirtualLeakage, name: &str) -> f64 {
        let mut out = Vec::new();
        vl.diagnostics(&mut out);
        out.iter()
            .find(|(n, _)| *n == name)
            .unwrap_or_else(|| panic!("no `{name}` in {out:?}"))
            .1
    }

    #[test]
    fn oscillation_term_follows_fig_4_15() {
        // Fig. 4.15 with the defaults gain = 0.5, P_os = 0.2 MPa: u_p = gain for
        // |P̄b − P̄a| ≤ P_os, gain·(2 − |ΔP̄|/P_os) up to 2·P_os = 0.4 MPa, 0 beyond. One line at
        // charge (the desired region, so u_s = 0): both valves open by u_p, whichever line is
        // higher.
        let (mut vl, p0) = testbed_vl();
        let points = [
            (0.0, 0.5),
            (0.1e6, 0.5),
            (0.19e6, 0.5),
            (0.25e6, 0.375),
            (0.3e6, 0.25),
            (0.35e6, 0.125),
            (0.39e6, 0.025),
            (0.41e6, 0.0),
            (1e6, 0.0),
            (5e6, 0.0),
        ];
        for (difference_pa, expected) in points {
            for (pa, pb) in [(p0, p0 + difference_pa), (p0 + difference_pa, p0)] {
                vl.reset();
                let u = settle(&mut vl, pa, pb);
                for (valve, opening) in [("4a", u.valve_a), ("4b", u.valve_b)] {
                    assert!(
                        (opening - expected).abs() < 1e-9,
                        "P̄b − P̄a = {:.0} Pa: valve {valve} opens {opening}, Fig. 4.15 gives {expected}",
                        pb - pa
                    );
                }
                assert!((diagnostic(&vl, "u_p") - expected).abs() < 1e-9);
                assert_eq!(
                    u.pump_current_ma, 0.0,
                    "the inner loop leaves the pump to the outer loop"
                );
            }
        }
    }

    #[test]
    fn sliding_term_opens_only_the_valve_of_the_lower_line_stuck_above_charge() {
        // §4.4: when neither line is at charge pressure the shuttle valve has failed to connect
        // the lower line, and that line's valve opens fully (Full_Open = 1) so the working point
        // slides back to the desired region. P_error = 50 psi = 344.7 kPa is the drop the
        // operated shuttle may show; 1 MPa between the lines keeps u_p at 0.
        let (mut vl, p0) = testbed_vl();
        let p_error = VirtualLeakageConfig::default().shuttle_drop_bound_pa;
        let stuck = p0 + 0.5e6;
        // (p_a, p_b, valve 4a, valve 4b)
        let cases = [
            (stuck, stuck + 1e6, 1.0, 0.0),
            (stuck + 1e6, stuck, 0.0, 1.0),
            // Within the shuttle's operating drop: not stuck, nothing opens.
            (p0 + 0.9 * p_error, p0 + 0.9 * p_error + 1e6, 0.0, 0.0),
            (p0 + 0.9 * p_error + 1e6, p0 + 0.9 * p_error, 0.0, 0.0),
            // Just beyond it: stuck.
            (p0 + 1.1 * p_error, p0 + 1.1 * p_error + 1e6, 1.0, 0.0),
            // Close lines: u_p = gain on both, u_s on the lower one, clamped to fully open.
            (stuck, stuck + 0.1e6, 1.0, 0.5),
            (stuck + 0.1e6, stuck, 0.5, 1.0),
        ];
        for (pa, pb, expected_a, expected_b) in cases {
            vl.reset();
            let u = settle(&mut vl, pa, pb);
            assert!(
                (u.valve_a - expected_a).abs() < 1e-9 && (u.valve_b - expected_b).abs() < 1e-9,
                "p_a − P0 = {:.0} Pa, p_b − P0 = {:.0} Pa: valves ({}, {}), expected ({expected_a}, {expected_b})",
                pa - p0,
                pb - p0,
                u.valve_a,
                u.valve_b
            );
            let lower_is_a = pa < pb;
            let (u_s_lower, u_s_higher) = if lower_is_a {
                (diagnostic(&vl, "u_s_a"), diagnostic(&vl, "u_s_b"))
            } else {
                (diagnostic(&vl, "u_s_b"), diagnostic(&vl, "u_s_a"))
            };
            assert_eq!(u_s_higher, 0.0, "the high line's valve never slides");
            let lower_above_charge = pa.min(pb) - p0;
            assert_eq!(u_s_lower, if lower_above_charge > p_error { 1.0 } else { 0.0 });
        }
    }

    #[test]
    fn sliding_term_never_opens_in_the_desired_region() {
        // "At least one of either P_a or P_b should be close to the charge pressure when the
        // circuit is in the desirable working condition" (§4.4): with one line at P0 (or drawn
        // a little below it through the check valve), u_s stays 0 for any load pressure, so
        // the valves cost no energy beyond u_p, which is 0 once the lines are 0.4 MPa apart.
        let (mut vl, p0) = testbed_vl();
        for low in [p0, p0 - 0.05e6] {
            for high in [0.5e6, 1e6, 2e6, 5e6, 10e6].map(|d| p0 + d) {
                for (pa, pb) in [(low, high), (high, low)] {
                    vl.reset();
                    let u = settle(&mut vl, pa, pb);
                    assert_eq!(diagnostic(&vl, "u_s_a"), 0.0, "p_a {pa}, p_b {pb}");
                    assert_eq!(diagnostic(&vl, "u_s_b"), 0.0, "p_a {pa}, p_b {pb}");
                    let u_p = diagnostic(&vl, "u_p");
                    assert!(u.valve_a == u_p && u.valve_b == u_p, "only u_p: {u:?}, u_p {u_p}");
                    if high - low > 0.4e6 {
                        assert_eq!((u.valve_a, u.valve_b), (0.0, 0.0), "closed, p_a {pa}, p_b {pb}");
                    }
                }
            }
        }
    }

    #[test]
    fn diagnostics_report_each_term_and_they_add_up_to_the_openings() {
        // Eq. 4.17: u = u_p + u_s + u_t per valve, clamped to [0, 1]; κ = 0 by default so u_t = 0.
        let (mut vl, p0) = testbed_vl();
        for (pa, pb) in [(p0, p0 + 0.3e6), (p0 + 0.5e6, p0 + 0.6e6), (p0 + 2e6, p0 + 0.5e6)] {
            vl.reset();
            let u = settle(&mut vl, pa, pb);
            let mut out = Vec::new();
            vl.diagnostics(&mut out);
            let names: Vec<&str> = out.iter().map(|(n, _)| *n).collect();
            assert_eq!(names, ["u_p", "u_s_a", "u_s_b", "u_t_a", "u_t_b"]);
            let d = |name| diagnostic(&vl, name);
            assert_eq!((d("u_t_a"), d("u_t_b")), (0.0, 0.0));
            assert_eq!(u.valve_a, (d("u_p") + d("u_s_a") + d("u_t_a")).clamp(0.0, 1.0));
            assert_eq!(u.valve_b, (d("u_p") + d("u_s_b") + d("u_t_b")).clamp(0.0, 1.0));
        }
    }

    #[test]
    fn reset_forgets_the_filters() {
        // Hold both lines at charge (ΔP̄ = 0, u_p = gain = 0.5), then step line B to P0 + 1 MPa.
        // Without reset the mean filter (Eq. 4.19, τ1 = 50 ms) moves 1 − e^(−0.02/0.05) = 33%
        // of the step in one 20 ms update: ΔP̄ = 0.33 MPa, inside the ramp of Fig. 4.15, so
        // u_p = 0.5·(2 − 0.33/0.2) = 0.176. After a reset the first sample initializes the
        // filters: ΔP̄ = 1 MPa and u_p = 0.
        let (mut vl, p0) = testbed_vl();
        let step = measurement(p0, p0 + 1e6);
        settle(&mut vl, p0, p0);
        let u = vl.update(&step, &Reference::default(), DT_S);
        let moved = -(-DT_S / 0.05f64).exp_m1() * 1e6;
        let expected = 0.5 * (2.0 - moved / 0.2e6);
        assert!(
            (u.valve_a - expected).abs() < 1e-9,
            "filtered: {} vs {expected}",
            u.valve_a
        );
        assert!((0.17..0.18).contains(&expected));

        settle(&mut vl, p0, p0);
        vl.reset();
        assert_eq!(diagnostic(&vl, "u_p"), 0.0, "terms cleared");
        let u = vl.update(&step, &Reference::default(), DT_S);
        assert_eq!((u.valve_a, u.valve_b), (0.0, 0.0), "no memory of the held pressures");
    }

    #[test]
    fn each_field_out_of_range_is_rejected_naming_the_field_and_the_value() {
        let prior = valveless_env::config::preset("testbed").unwrap();
        let d = VirtualLeakageConfig::default();
        let cases = [
            (
                VirtualLeakageConfig {
                    mean_time_constant_s: -0.05,
                    ..d
                },
                "mean_time_constant_s = -0.05: must be finite and ≥ 0",
            ),
            (
                VirtualLeakageConfig {
                    envelope_time_constant_s: f64::NAN,
                    ..d
                },
                "envelope_time_constant_s = NaN: must be finite and ≥ 0",
            ),
            (
                VirtualLeakageConfig {
                    oscillation_band_pa: 0.0,
                    ..d
                },
                "oscillation_band_pa = 0: must be finite and > 0",
            ),
            (
                VirtualLeakageConfig {
                    oscillation_gain: 1.5,
                    ..d
                },
                "oscillation_gain = 1.5: must be in [0, 1]",
            ),
            (
                VirtualLeakageConfig {
                    oscillation_gain: -0.1,
                    ..d
                },
                "oscillation_gain = -0.1: must be in [0, 1]",
            ),
            (
                VirtualLeakageConfig {
                    shuttle_drop_bound_pa: -1.0,
                    ..d
                },
                "shuttle_drop_bound_pa = -1: must be finite and ≥ 0",
            ),
            (
                VirtualLeakageConfig {
                    sliding_opening: f64::INFINITY,
                    ..d
                },
                "sliding_opening = inf: must be in [0, 1]",
            ),
            (
                VirtualLeakageConfig {
                    tracking_gain_per_pa: -1e-7,
                    ..d
                },
                "tracking_gain_per_pa = -0.0000001: must be finite and ≥ 0",
            ),
        ];
        for (config, expected) in cases {
            let e = VirtualLeakage::new(config, &prior).expect_err("rejected").to_string();
            assert!(e.contains("controller `vl`") && e.contains(expected), "{e}");
        }
    }
}
