//! The metrics of one benchmark run (DESIGN §6), defined once, each in SI with its unit in the
//! name. Computed from the recorded [`Trace`], the plant's [`EnergyAccount`] and its
//! [`EventCounts`].
//!
//! With e_k = x_d(t_k) − x(t_k) the tracking error at the end of period k (true position), N
//! periods of length T and i_k the commanded pump current:
//!
//! | metric | formula | unit |
//! |---|---|---|
//! | `rms_error_m` | √(Σ e_k² / N) | m |
//! | `max_error_m` | max |e_k| | m |
//! | `steady_state_error_m` | mean |e_k| over the last [`STEADY_STATE_WINDOW_S`] | m |
//! | `overshoot_m` | max(0, max_k s·(x_k − x_d,end)), s = sign of the last set-point change; only when the reference ends at rest | m |
//! | `settling_time_s` | time from the last set-point change until |e| stays within max(2% of the change, 2 mm) | s |
//! | `pressure_oscillation_index_pa` | mean over periods of the in-period peak-to-peak of p_a or p_b (the larger) | Pa |
//! | `oscillation`, `efficient` | the criteria of Tables 5.2/5.3 ([`crate::criteria`]) | – |
//! | `shuttle_switching_per_s` | sign changes of p_a − p_b per second | 1/s |
//! | `pump_energy_j`, `regenerated_energy_j` | pump energy delivered (pumping) and regenerated (motoring) | J |
//! | `valve_loss_energy_j` | throttling losses of check, shuttle, flow-control and relief valves | J |
//! | `charge_energy_j` | net energy drawn from the charge line | J |
//! | `effort_rms_ma` | √(Σ i_k² / N) | mA |
//! | `effort_total_variation_ma` | Σ |i_k − i_(k−1)| | mA |
//! | `saturation_fraction` | share of periods with |i_k| ≥ i_max | – |
//! | `relief_events`, `cavitation_events`, `end_stop_events` | periods with each safety event | – |
//! | `safety_events` | their sum | – |
//! | `compute_ns_per_update` | median controller update time (measured; not reproducible, kept out of the score) | ns |
//!
//! The metrics of a settled step (`overshoot_m`, `settling_time_s`) are `None` where the
//! reference does not end at rest.

use crate::criteria::judge;
use crate::trace::Trace;
use serde::{Deserialize, Serialize};
use valveless_env::plant::{EnergyAccount, EventCounts};

/// Length of the window at the end of an episode for the steady-state error [s].
pub const STEADY_STATE_WINDOW_S: f64 = 1.0;
/// Smallest settling band [m].
pub const MIN_SETTLING_BAND_M: f64 = 0.002;

/// The metrics of one (controller, scenario, seed) run; see the module docs for formulas.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// RMS tracking error [m].
    pub rms_error_m: f64,
    /// Largest tracking error [m].
    pub max_error_m: f64,
    /// Mean |error| over the last second [m].
    pub steady_state_error_m: f64,
    /// Overshoot past the final set-point [m], for references that end at rest.
    pub overshoot_m: Option<f64>,
    /// Settling time after the last set-point change [s], if it settles.
    pub settling_time_s: Option<f64>,
    /// Mean in-period peak-to-peak pressure [Pa].
    pub pressure_oscillation_index_pa: f64,
    /// Pressure oscillation (Table 5.2 sense).
    pub oscillation: bool,
    /// Energetically efficient (Table 5.2 sense).
    pub efficient: bool,
    /// Shuttle valve switching rate [1/s].
    pub shuttle_switching_per_s: f64,
    /// Pump energy delivered in pumping mode [J].
    pub pump_energy_j: f64,
    /// Pump energy regenerated in motoring mode [J].
    pub regenerated_energy_j: f64,
    /// Throttling losses in the valves [J].
    pub valve_loss_energy_j: f64,
    /// Net energy from the charge line [J].
    pub charge_energy_j: f64,
    /// RMS pump current [mA].
    pub effort_rms_ma: f64,
    /// Total variation of the pump current [mA].
    pub effort_total_variation_ma: f64,
    /// Share of periods at current saturation.
    pub saturation_fraction: f64,
    /// Periods with a relief valve open.
    pub relief_events: u32,
    /// Periods at the cavitation floor.
    pub cavitation_events: u32,
    /// Periods in end-stop contact.
    pub end_stop_events: u32,
    /// Sum of the three event counts.
    pub safety_events: u32,
    /// Median controller update time [ns] (measured, not reproducible).
    pub compute_ns_per_update: f64,
}

/// Computes the metrics of a run from its trace, energy account and event counts;
/// `max_current_ma` is the current driver's saturation ±i_max.
pub fn compute(trace: &Trace, energy: &EnergyAccount, events: &EventCounts, max_current_ma: f64) -> Metrics {
    let rows = &trace.rows;
    let n = rows.len().max(1) as f64;
    let errors: Vec<f64> = rows.iter().map(|r| r.reference_end_m - r.position_m).collect();
    let rms = |values: &mut dyn Iterator<Item = f64>| (values.map(|v| v * v).sum::<f64>() / n).sqrt();
    let window = ((STEADY_STATE_WINDOW_S / trace.period_s).round() as usize).clamp(1, rows.len().max(1));
    let tail = &errors[errors.len().saturating_sub(window)..];
    let verdict = judge(trace);
    let duration_s = rows.len() as f64 * trace.period_s;
    let (overshoot_m, settling_time_s) = step_response(trace, &errors);
    let currents: Vec<f64> = rows.iter().map(|r| r.pump_current_ma).collect();
    let mut compute: Vec<u32> = trace.compute_ns.clone();
    compute.sort_unstable();
    Metrics {
        rms_error_m: rms(&mut errors.iter().copied()),
        max_error_m: errors.iter().fold(0.0, |m, e| m.max(e.abs())),
        steady_state_error_m: tail.iter().map(|e| e.abs()).sum::<f64>() / tail.len().max(1) as f64,
        overshoot_m,
        settling_time_s,
        pressure_oscillation_index_pa: rows
            .iter()
            .map(|r| {
                (r.pressure_a_range_pa[1] - r.pressure_a_range_pa[0])
                    .max(r.pressure_b_range_pa[1] - r.pressure_b_range_pa[0])
            })
            .sum::<f64>()
            / n,
        oscillation: verdict.oscillation,
        efficient: verdict.efficient,
        shuttle_switching_per_s: if duration_s > 0.0 {
            rows.iter().map(|r| f64::from(r.pressure_crossings)).sum::<f64>() / duration_s
        } else {
            0.0
        },
        pump_energy_j: energy.pump_delivered_j,
        regenerated_energy_j: energy.pump_regenerated_j,
        valve_loss_energy_j: energy.check_valve_loss_j
            + energy.shuttle_valve_loss_j
            + energy.flow_control_loss_j
            + energy.relief_loss_j,
        charge_energy_j: energy.charge_supplied_j - energy.charge_returned_j,
        effort_rms_ma: rms(&mut currents.iter().copied()),
        effort_total_variation_ma: currents.windows(2).map(|w| (w[1] - w[0]).abs()).sum(),
        saturation_fraction: currents.iter().filter(|i| i.abs() >= max_current_ma).count() as f64 / n,
        relief_events: events.relief,
        cavitation_events: events.cavitation,
        end_stop_events: events.end_stop,
        safety_events: events.relief + events.cavitation + events.end_stop,
        compute_ns_per_update: compute.get(compute.len() / 2).map_or(0.0, |&c| f64::from(c)),
    }
}

/// Overshoot and settling time for a reference that ends at rest after a set-point change.
///
/// The reference is at rest from index `rest` on (within 0.1 mm of its final value); the last
/// change began after the last pair of exactly equal samples before `rest` (a shaped step starts
/// moving at once, a raw step jumps in one sample).
fn step_response(trace: &Trace, errors: &[f64]) -> (Option<f64>, Option<f64>) {
    let r: Vec<f64> = trace.rows.iter().map(|row| row.reference_end_m).collect();
    let Some(&end) = r.last() else {
        return (None, None);
    };
    let rest = r.iter().rposition(|x| (x - end).abs() > 1e-4).map_or(0, |k| k + 1);
    if rest == 0 || rest + r.len() / 5 > r.len() {
        return (None, None);
    }
    let from = r[..rest].windows(2).rposition(|w| w[1] == w[0]).map_or(0, |k| k + 1);
    let change = end - r[from];
    if change.abs() < 1e-4 {
        return (None, None);
    }
    let overshoot = trace.rows[from..]
        .iter()
        .fold(0.0f64, |m, row| m.max(change.signum() * (row.position_m - end)));
    let band = (0.02 * change.abs()).max(MIN_SETTLING_BAND_M);
    let settled = errors.iter().rposition(|e| e.abs() > band).map_or(0, |k| k + 1);
    let settling = (settled < errors.len()).then(|| settled.saturating_sub(from) as f64 * trace.period_s);
    (Some(overshoot), settling)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::TraceRow;

    fn trace(rows: Vec<TraceRow>) -> Trace {
        Trace {
            period_s: 0.01,
            charge_pressure_pa: 1e6,
            rows,
            compute_ns: vec![100, 300, 200],
        }
    }

    #[test]
    fn pure_sine_error_has_the_known_rms_and_max() {
        // e = A·sin(2π·2.5 Hz·t), sampled at 100 Hz over 25 whole periods (the peaks fall on samples):
        // RMS = A/√2, max = A.
        let a = 0.003;
        let rows = (0..1000)
            .map(|k| {
                let t = k as f64 * 0.01;
                TraceRow {
                    reference_end_m: 0.2 + a * (std::f64::consts::TAU * 2.5 * t).sin(),
                    position_m: 0.2,
                    pump_current_ma: 1000.0 * (std::f64::consts::TAU * 2.5 * t).sin(),
                    ..TraceRow::default()
                }
            })
            .collect();
        let m = compute(&trace(rows), &EnergyAccount::default(), &EventCounts::default(), 1800.0);
        assert!((m.rms_error_m - a / 2f64.sqrt()).abs() < 1e-9, "{}", m.rms_error_m);
        assert!((m.max_error_m - a).abs() < 1e-9);
        assert!((m.effort_rms_ma - 1000.0 / 2f64.sqrt()).abs() < 1e-6);
        assert_eq!(m.saturation_fraction, 0.0);
        assert_eq!(m.compute_ns_per_update, 200.0, "median of 100, 200, 300");
        assert_eq!(m.overshoot_m, None, "a sine does not end at rest");
    }

    #[test]
    fn first_order_step_settles_at_its_known_time_without_overshoot() {
        // x = 0.3·(1 − e^(−t/τ)) after a step to 0.3 m at t = 0: |e| = 0.3·e^(−t/τ) enters the
        // 2% band (6 mm) at t = τ·ln(50) = 0.2·3.912 = 0.782 s.
        let tau = 0.2;
        let rows = (0..500)
            .map(|k| {
                let t = (k + 1) as f64 * 0.01;
                TraceRow {
                    reference_end_m: 0.3,
                    reference_m: if k == 0 { 0.0 } else { 0.3 },
                    position_m: 0.3 * (1.0 - (-t / tau).exp()),
                    ..TraceRow::default()
                }
            })
            .collect();
        let mut t = trace(rows);
        t.rows.insert(0, TraceRow::default());
        let m = compute(&t, &EnergyAccount::default(), &EventCounts::default(), 1800.0);
        assert_eq!(m.overshoot_m, Some(0.0));
        let settling = m.settling_time_s.unwrap();
        assert!((settling - 0.782).abs() < 0.02, "{settling}");
        assert!(m.steady_state_error_m < 1e-6);
    }

    #[test]
    fn limit_cycle_is_flagged_and_a_calm_step_is_not() {
        let rows = |swing: f64| {
            (0..400)
                .map(|k| TraceRow {
                    reference_end_m: 0.001 * k.min(200) as f64,
                    reference_m: 0.001 * k.min(200) as f64,
                    position_m: 0.001 * k.min(200) as f64,
                    pressure_a_range_pa: [1.0e6, 1.0e6 + swing],
                    pressure_b_range_pa: [1.0e6, 1.0e6 + swing],
                    pressure_crossings: if swing > 0.0 { 2 } else { 0 },
                    ..TraceRow::default()
                })
                .collect::<Vec<_>>()
        };
        let calm = compute(
            &trace(rows(0.0)),
            &EnergyAccount::default(),
            &EventCounts::default(),
            1800.0,
        );
        let cycle = compute(
            &trace(rows(2e6)),
            &EnergyAccount::default(),
            &EventCounts::default(),
            1800.0,
        );
        assert!(!calm.oscillation && cycle.oscillation);
        assert_eq!(cycle.shuttle_switching_per_s, 200.0, "2 crossings per 10 ms period");
        assert!((cycle.pressure_oscillation_index_pa - 2e6).abs() < 1.0);
    }
}
