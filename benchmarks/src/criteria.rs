//! The criteria that decide "pressure oscillation" and "energetically efficient" in the sense of
//! Tables 5.2 and 5.3, computed on the simulated (true) pressures.
//!
//! The limit cycle of §4.3 runs at the hydraulic natural frequency (12–42 Hz on the testbed),
//! faster than the 50 Hz control rate, so the criteria read the per-period pressure ranges that
//! the plant records at every substep ([`valveless_env::plant::PeriodSummary`]).
//!
//! Both are judged in the **motion phases**: the periods where the reference moves,
//! |ẋ_d| > [`MOTION_SPEED_M_PER_S`], split into extension (ẋ_d > 0) and retraction (ẋ_d < 0);
//! the thesis found the oscillation during retraction (§5.2) and judges the whole cycle.
//!
//! - **Oscillation**: in some phase, more than [`OSCILLATION_FRACTION`] of the periods have a
//!   peak-to-peak excursion of p_a or p_b above [`OSCILLATION_PEAK_TO_PEAK_PA`] within the
//!   period (0.5 MPa ≈ 73 psi in 20 ms: not a load change, which the 0.25 s pump cannot make).
//! - **Energetically efficient**: in every phase, at least [`EFFICIENT_FRACTION`] of the periods
//!   keep one port at charge pressure for the whole period — its pressure within
//!   [P0 − [`CHARGE_BAND_BELOW_PA`], P0 + [`CHARGE_BAND_ABOVE_PA`]] ("one of the ports is
//!   consistently connected to the charge pressure", §5.3–5.4). The band below is wider since
//!   the make-up flow through the check valve draws the line below P0 (cracking pressure plus
//!   flow drop).

use crate::trace::{Trace, TraceRow};
use serde::Serialize;

/// Reference speed above which a period belongs to a motion phase [m/s].
pub const MOTION_SPEED_M_PER_S: f64 = 0.005;
/// Peak-to-peak pressure within one period that counts as oscillating [Pa].
pub const OSCILLATION_PEAK_TO_PEAK_PA: f64 = 0.5e6;
/// Fraction of a phase's periods that must oscillate for the oscillation flag.
pub const OSCILLATION_FRACTION: f64 = 0.3;
/// Allowed rise of the charge-side port above P0 [Pa] (≈ 22 psi).
pub const CHARGE_BAND_ABOVE_PA: f64 = 0.15e6;
/// Allowed drop of the charge-side port below P0 [Pa] (≈ 44 psi).
pub const CHARGE_BAND_BELOW_PA: f64 = 0.3e6;
/// Fraction of a phase's periods that must hold one port at charge for the efficiency flag.
pub const EFFICIENT_FRACTION: f64 = 0.8;

/// The verdict on one episode with the numbers behind it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct CircuitVerdict {
    /// Pressure oscillation (Table 5.2 column 2).
    pub oscillation: bool,
    /// Energetically efficient (Table 5.2 column 3).
    pub efficient: bool,
    /// Largest fraction of oscillating periods over the phases.
    pub oscillating_fraction: f64,
    /// Smallest fraction of periods with a port held at charge over the phases.
    pub charge_held_fraction: f64,
    /// Sign changes of p_a − p_b per second of motion (shuttle switching rate) [1/s].
    pub crossings_per_s: f64,
    /// Largest peak-to-peak pressure within one period during motion [Pa].
    pub max_peak_to_peak_pa: f64,
    /// Mean peak-to-peak pressure within a period over the motion phases [Pa]: the
    /// oscillation amplitude.
    pub mean_peak_to_peak_pa: f64,
}

/// Judges `trace` by the criteria of the module docs.
pub fn judge(trace: &Trace) -> CircuitVerdict {
    let p0 = trace.charge_pressure_pa;
    let held = |r: [f64; 2]| r[0] >= p0 - CHARGE_BAND_BELOW_PA && r[1] <= p0 + CHARGE_BAND_ABOVE_PA;
    let peak_to_peak = |row: &TraceRow| {
        (row.pressure_a_range_pa[1] - row.pressure_a_range_pa[0])
            .max(row.pressure_b_range_pa[1] - row.pressure_b_range_pa[0])
    };
    let velocity = reference_velocity(trace);
    let mut verdict = CircuitVerdict {
        charge_held_fraction: 1.0,
        ..CircuitVerdict::default()
    };
    let (mut crossings, mut moving, mut peak_to_peak_sum) = (0u32, 0usize, 0.0);
    for direction in [1.0, -1.0] {
        let phase: Vec<&TraceRow> = trace
            .rows
            .iter()
            .zip(&velocity)
            .filter(|(_, v)| **v * direction > MOTION_SPEED_M_PER_S)
            .map(|(row, _)| row)
            .collect();
        if phase.is_empty() {
            continue;
        }
        let n = phase.len() as f64;
        let oscillating = phase
            .iter()
            .filter(|r| peak_to_peak(r) > OSCILLATION_PEAK_TO_PEAK_PA)
            .count() as f64
            / n;
        let holding = phase
            .iter()
            .filter(|r| held(r.pressure_a_range_pa) || held(r.pressure_b_range_pa))
            .count() as f64
            / n;
        verdict.oscillating_fraction = verdict.oscillating_fraction.max(oscillating);
        verdict.charge_held_fraction = verdict.charge_held_fraction.min(holding);
        verdict.max_peak_to_peak_pa = phase
            .iter()
            .map(|r| peak_to_peak(r))
            .fold(verdict.max_peak_to_peak_pa, f64::max);
        crossings += phase.iter().map(|r| r.pressure_crossings).sum::<u32>();
        peak_to_peak_sum += phase.iter().map(|r| peak_to_peak(r)).sum::<f64>();
        moving += phase.len();
    }
    verdict.oscillation = verdict.oscillating_fraction > OSCILLATION_FRACTION;
    verdict.efficient = verdict.charge_held_fraction >= EFFICIENT_FRACTION;
    if moving > 0 {
        verdict.crossings_per_s = f64::from(crossings) / (moving as f64 * trace.period_s);
        verdict.mean_peak_to_peak_pa = peak_to_peak_sum / moving as f64;
    }
    verdict
}

/// ẋ_d per row by central differences of the recorded reference.
fn reference_velocity(trace: &Trace) -> Vec<f64> {
    let r = &trace.rows;
    (0..r.len())
        .map(|k| {
            let (a, b) = (k.saturating_sub(1), (k + 1).min(r.len() - 1));
            if b > a {
                (r[b].reference_m - r[a].reference_m) / ((b - a) as f64 * trace.period_s)
            } else {
                0.0
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A ramp up and down of the reference with pressures given per row by `pressures(k)`.
    fn synthetic(pressures: impl Fn(usize) -> ([f64; 2], [f64; 2])) -> Trace {
        let rows = (0..200)
            .map(|k| {
                let (a, b) = pressures(k);
                TraceRow {
                    reference_m: if k < 100 {
                        0.001 * k as f64
                    } else {
                        0.001 * (200 - k) as f64
                    },
                    pressure_a_range_pa: a,
                    pressure_b_range_pa: b,
                    ..TraceRow::default()
                }
            })
            .collect();
        Trace {
            period_s: 0.02,
            charge_pressure_pa: 1.0e6,
            rows,
            ..Trace::default()
        }
    }

    #[test]
    fn steady_port_at_charge_is_efficient_and_calm() {
        let v = judge(&synthetic(|_| ([2.0e6, 2.05e6], [0.98e6, 1.0e6])));
        assert!(!v.oscillation && v.efficient, "{v:?}");
    }

    #[test]
    fn limit_cycle_in_retraction_is_flagged() {
        // Both ports swing by 2 MPa within every retraction period.
        let v = judge(&synthetic(|k| {
            if k < 100 {
                ([2.0e6, 2.05e6], [0.98e6, 1.0e6])
            } else {
                ([0.9e6, 2.9e6], [0.9e6, 2.9e6])
            }
        }));
        assert!(v.oscillation && !v.efficient, "{v:?}");
        assert!((v.oscillating_fraction - 1.0).abs() < 0.02);
    }
}

/// Rod speed above which a period counts as extending or retracting for [`pump_modes`] [m/s].
pub const PUMP_MODE_SPEED_M_PER_S: f64 = 0.05;

/// In which mode the pump worked while the rod moved (Figs. 5.15–5.16): **pumping** when the
/// line it delivers into carries the higher pressure (extending: p_a > p_b; retracting:
/// p_b > p_a), motoring otherwise.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PumpModes {
    /// Periods with the rod extending faster than [`PUMP_MODE_SPEED_M_PER_S`].
    pub extending: usize,
    /// Of those, periods in pumping mode.
    pub extending_pumping: usize,
    /// Periods with the rod retracting faster than [`PUMP_MODE_SPEED_M_PER_S`].
    pub retracting: usize,
    /// Of those, periods in pumping mode.
    pub retracting_pumping: usize,
    /// Median of p_b − p_a over the retracting periods [Pa] (Fig. 5.15: "around 10 psi").
    pub median_retracting_difference_pa: f64,
}

/// The pump's modes over an episode (see [`PumpModes`]).
pub fn pump_modes(trace: &Trace) -> PumpModes {
    let mut modes = PumpModes::default();
    let mut retract_dp = Vec::new();
    for r in &trace.rows {
        if r.velocity_m_per_s > PUMP_MODE_SPEED_M_PER_S {
            modes.extending += 1;
            modes.extending_pumping += usize::from(r.pressure_a_pa > r.pressure_b_pa);
        } else if r.velocity_m_per_s < -PUMP_MODE_SPEED_M_PER_S {
            modes.retracting += 1;
            modes.retracting_pumping += usize::from(r.pressure_b_pa > r.pressure_a_pa);
            retract_dp.push(r.pressure_b_pa - r.pressure_a_pa);
        }
    }
    retract_dp.sort_by(f64::total_cmp);
    modes.median_retracting_difference_pa = retract_dp.get(retract_dp.len() / 2).copied().unwrap_or(f64::NAN);
    modes
}
