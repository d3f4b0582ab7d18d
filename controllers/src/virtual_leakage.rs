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
use crate::{Command, Controller, Diagnostic, Measurement, PlantParams, Reference};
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
    /// A `vl` loop for the nominal plant `prior` (it uses the charge pressure P0).
    pub fn new(config: VirtualLeakageConfig, prior: &PlantParams) -> Self {
        Self {
            charge_pressure_pa: prior.valves.charge_pressure_pa,
            mean: [LowPass::new(config.mean_time_constant_s); 2],
            envelope: [LowPass::new(config.envelope_time_constant_s); 2],
            config,
            terms: Terms::default(),
        }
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
