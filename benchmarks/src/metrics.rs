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
//! | `command_chatter_per_s` | (TV(ī) − TV(y)) / (i_max·N·T): the command's travel that the pump's first-order lag does not follow (below) | 1/s |
//! | `reference_chatter_per_s` | the same of i*, the command that tracks the reference exactly through the true pump (below) | 1/s |
//! | `command_chatter_allowance_per_s` | c₀ + `reference_chatter_per_s`, c₀ = 4·f_c·(1 − 1/√2), f_c = 1/(2π·τ_p) | 1/s |
//! | `relief_events`, `cavitation_events`, `end_stop_events` | periods with each safety event | – |
//! | `safety_events` | their sum | – |
//! | `compute_ns_per_update` | median controller update time (measured; not reproducible, kept out of the score) | ns |
//!
//! The metrics of a settled step (`overshoot_m`, `settling_time_s`) are `None` where the
//! reference does not end at rest.
//!
//! # Command chatter
//!
//! The swash plate follows the current command through a first-order lag of time constant τ_p
//! (`pump.time_constant_s`, 0.25 s on the testbed: a corner at f_c = 1/(2π·τ_p) = 0.64 Hz, §7.1,
//! Fig. 7.4), so in simulation a command that reverses every period costs nothing; on the rig
//! the solenoids, the control spool and the servo piston travel with every reversal. With ī_k
//! the command clamped to the driver's ±i_max, TV(ī) = Σ |ī_k − ī_(k−1)| is the travel of the
//! solenoid current; the lag's output y (y_0 = ī_0, y_(k+1) = y_k + α·(ī_k − y_k),
//! α = 1 − e^(−T/τ_p): the exact response to a command held over each period, left to settle on
//! the last command at the end) is the part the swash plate follows, and TV(y) ≤ TV(ī). The
//! difference is the travel spent above the pump's bandwidth, in full scales i_max per second:
//! `command_chatter_per_s`. It is 0 for any monotone command (a ramp, a step, a jump across the
//! dead zone: the lag passes all of it) and about 4·a·f for reversals of amplitude a·i_max at a
//! frequency f ≫ f_c.
//!
//! **Allowance.** A sine of amplitude a·i_max at frequency f gives
//! 4·a·f·(1 − 1/√(1 + (f/f_c)²)); the commands the pump follows to within −3 dB at up to full
//! scale (f ≤ f_c, a ≤ 1) stay at or below its value at a = 1, f = f_c:
//! c₀ = 4·f_c·(1 − 1/√2) = 0.1865/τ_p (0.75/s on the testbed; 11.7/s for the 16 ms pumps of the
//! `ch3` and `backhoe` presets). A reference faster than the pump asks for more: tracking it
//! exactly takes the command i* that inverts the lag and the dead zone,
//!
//! ```text
//! v_k  = (x_d,end,k − x_d,k) / T                       mean reference speed over period k
//! δ_k  = clamp(A·v_k / Q_max, ±1)                      A = A1 if v_k ≥ 0, else A2; Q_max = D_max·n/60
//! u_k  = clamp(δ_k + τ_p·(δ_(k+1) − δ_k) / T, ±1)      the lag's inverse (u_(N−1) = δ_(N−1))
//! i*_k = sgn(u_k)·(i_a + |u_k|·(i_b − i_a))             the dead zone's inverse (Fig. 7.2),
//!        0 if |u_k| < A1·v_rest / Q_max                 v_rest = MOTION_SPEED_M_PER_S: at rest
//! ```
//!
//! on the true plant at its initial shaft speed (the rest band, the motion threshold of
//! [`crate::criteria`], keeps the rounding noise of a reference at rest from toggling i* across
//! the dead zone). `reference_chatter_per_s` is the chatter of i*: what the task itself asks
//! above the pump's bandwidth, the same for every controller on a scenario and seed (on the
//! testbed 0.006/s for the shaped step of Fig. 7.8, 0.12/s for the two-sine references of
//! Figs. 7.9–7.11, mostly their jumps across the dead zone, 1.8/s for the 10 mm identification
//! sweep to 2.5 Hz). The allowance is their sum; the score's smoothness factor
//! ([`crate::bench`]) is 1 up to it.

use crate::criteria::{MOTION_SPEED_M_PER_S, judge};
use crate::trace::Trace;
use serde::{Deserialize, Serialize};
use valveless_env::params::{PlantParams, PumpParams};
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
    /// Command travel the pump's lag does not follow, in full scales per second [1/s].
    #[serde(default)]
    pub command_chatter_per_s: f64,
    /// The chatter of the command that tracks the reference exactly [1/s] (module docs).
    #[serde(default)]
    pub reference_chatter_per_s: f64,
    /// Chatter the score allows: a full-scale sine at the pump's corner frequency plus the
    /// reference's [1/s] (module docs).
    #[serde(default)]
    pub command_chatter_allowance_per_s: f64,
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

/// Computes the metrics of a run from its trace, energy account and event counts; `params` are
/// the true parameters of the plant the commands drove (the pump's saturation ±i_max, time
/// constant, dead zone and flow, the cylinder's areas).
pub fn compute(trace: &Trace, energy: &EnergyAccount, events: &EventCounts, params: &PlantParams) -> Metrics {
    let pump = &params.pump;
    let max_current_ma = pump.max_current_ma;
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
    let reference_chatter_per_s = command_chatter_per_s(&reference_command_ma(trace, params), trace.period_s, pump);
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
        command_chatter_per_s: command_chatter_per_s(&currents, trace.period_s, pump),
        reference_chatter_per_s,
        command_chatter_allowance_per_s: pump_chatter_allowance_per_s(pump.time_constant_s) + reference_chatter_per_s,
        relief_events: events.relief,
        cavitation_events: events.cavitation,
        end_stop_events: events.end_stop,
        safety_events: events.relief + events.cavitation + events.end_stop,
        compute_ns_per_update: compute.get(compute.len() / 2).map_or(0.0, |&c| f64::from(c)),
    }
}

/// Command travel above the pump's bandwidth [1/s]: `command_chatter_per_s` of the module docs
/// for currents held over periods of `period_s`.
pub fn command_chatter_per_s(currents_ma: &[f64], period_s: f64, pump: &PumpParams) -> f64 {
    let i_max = pump.max_current_ma;
    let duration_s = currents_ma.len() as f64 * period_s;
    let Some(&first) = currents_ma.first() else {
        return 0.0;
    };
    if !(i_max > 0.0 && duration_s > 0.0) {
        return 0.0;
    }
    let alpha = if pump.time_constant_s > 0.0 {
        1.0 - (-period_s / pump.time_constant_s).exp()
    } else {
        1.0
    };
    let clamp = |i: f64| i.clamp(-i_max, i_max);
    let (mut previous, mut lagged) = (clamp(first), clamp(first));
    let (mut command_travel, mut lagged_travel) = (0.0, 0.0);
    for &i in &currents_ma[1..] {
        let i = clamp(i);
        command_travel += (i - previous).abs();
        let next = lagged + alpha * (previous - lagged);
        lagged_travel += (next - lagged).abs();
        (previous, lagged) = (i, next);
    }
    // Left to settle on the last command, the lag travels monotonically the rest of the way.
    lagged_travel += (previous - lagged).abs();
    (command_travel - lagged_travel).max(0.0) / (i_max * duration_s)
}

/// The pump's part c₀ = 4·f_c·(1 − 1/√2) of the chatter allowance for a time constant
/// `time_constant_s` [1/s] (module docs); presets and scenarios keep τ_p positive.
pub fn pump_chatter_allowance_per_s(time_constant_s: f64) -> f64 {
    let corner_hz = 1.0 / (std::f64::consts::TAU * time_constant_s);
    4.0 * corner_hz * (1.0 - std::f64::consts::FRAC_1_SQRT_2)
}

/// The command i* [mA] that makes the pump of `params` track the trace's reference exactly,
/// one per period (module docs).
pub fn reference_command_ma(trace: &Trace, params: &PlantParams) -> Vec<f64> {
    let (pump, t) = (&params.pump, trace.period_s);
    let full_flow_m3_per_s = pump.max_displacement_m3_per_rev * pump.shaft_speed_rpm / 60.0;
    let (a1, a2) = (params.cylinder.piston_area_m2(), params.cylinder.annulus_area_m2());
    let displacement: Vec<f64> = trace
        .rows
        .iter()
        .map(|r| {
            let v = (r.reference_end_m - r.reference_m) / t;
            (if v >= 0.0 { a1 } else { a2 } * v / full_flow_m3_per_s).clamp(-1.0, 1.0)
        })
        .collect();
    let span_ma = pump.full_displacement_current_ma - pump.dead_zone_start_ma;
    let rest = a1 * MOTION_SPEED_M_PER_S / full_flow_m3_per_s;
    (0..displacement.len())
        .map(|k| {
            let next = displacement.get(k + 1).copied().unwrap_or(displacement[k]);
            let u = (displacement[k] + pump.time_constant_s * (next - displacement[k]) / t).clamp(-1.0, 1.0);
            if u.abs() < rest {
                0.0
            } else {
                (pump.dead_zone_start_ma + u.abs() * span_ma).copysign(u)
            }
        })
        .collect()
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

    /// The testbed: i_max = 1800 mA, τ_p = 0.25 s.
    fn testbed() -> PlantParams {
        valveless_env::config::preset("testbed").unwrap()
    }

    fn trace(rows: Vec<TraceRow>) -> Trace {
        Trace {
            period_s: 0.01,
            charge_pressure_pa: 1e6,
            rows,
            compute_ns: vec![100, 300, 200],
        }
    }

    /// A 50 Hz trace holding the reference at 0.25 m and commanding `currents_ma`.
    fn commanded(currents_ma: impl IntoIterator<Item = f64>) -> Trace {
        let rows = currents_ma
            .into_iter()
            .map(|i| TraceRow {
                reference_m: 0.25,
                reference_end_m: 0.25,
                position_m: 0.25,
                pump_current_ma: i,
                ..TraceRow::default()
            })
            .collect();
        Trace {
            period_s: 0.02,
            ..trace(rows)
        }
    }

    fn metrics_of(t: &Trace) -> Metrics {
        compute(t, &EnergyAccount::default(), &EventCounts::default(), &testbed())
    }

    /// The score's smoothness factor of a run.
    fn smoothness(m: &Metrics) -> f64 {
        crate::bench::smoothness_factor(m.command_chatter_per_s, m.command_chatter_allowance_per_s)
    }

    #[test]
    fn monotone_commands_and_a_slow_full_scale_sine_do_not_chatter() {
        let step = (0..500).map(|k| if k < 100 { 0.0 } else { 1200.0 });
        let ramp = (0..500).map(|k| -1800.0 + 7.2 * k as f64);
        let across_the_dead_zone = (0..500).map(|k| if k < 250 { -640.0 } else { 640.0 });
        let beyond_saturation = (0..500).map(|k| if k % 2 == 0 { 1800.0 } else { 5000.0 });
        for (name, currents) in [
            ("step", step.collect::<Vec<_>>()),
            ("ramp", ramp.collect()),
            ("dead-zone jump", across_the_dead_zone.collect()),
            ("beyond ±i_max", beyond_saturation.collect()),
        ] {
            let m = metrics_of(&commanded(currents));
            assert!(
                m.command_chatter_per_s.abs() < 1e-12,
                "{name}: {}",
                m.command_chatter_per_s
            );
        }
        // 4·f·(1 − 1/√(1 + (f/f_c)²)) = 0.0048/s for a full-scale 0.1 Hz sine: far below the
        // allowance, which a reference at rest leaves at the pump's c₀ = 0.1865/τ_p = 0.746/s.
        let slow = metrics_of(&commanded(
            (0..5000).map(|k| 1800.0 * (std::f64::consts::TAU * 0.1 * k as f64 * 0.02).sin()),
        ));
        assert!(
            (slow.command_chatter_per_s - 0.0048).abs() < 0.0005,
            "{}",
            slow.command_chatter_per_s
        );
        assert_eq!(slow.reference_chatter_per_s, 0.0);
        assert!((slow.command_chatter_allowance_per_s - 0.1865 / 0.25).abs() < 1e-3);
        assert_eq!(smoothness(&slow), 1.0);
    }

    #[test]
    fn a_full_scale_sine_at_the_pump_corner_spends_the_allowance() {
        let corner_hz = 1.0 / (std::f64::consts::TAU * 0.25);
        let m = metrics_of(&commanded(
            (0..10_000).map(|k| 1800.0 * (std::f64::consts::TAU * corner_hz * k as f64 * 0.02).sin()),
        ));
        let ratio = m.command_chatter_per_s / m.command_chatter_allowance_per_s;
        assert!((ratio - 1.0).abs() < 0.03, "{ratio}");
    }

    #[test]
    fn a_chattering_command_is_penalized_and_more_chatter_more_so() {
        // A slow sine with a dither that reverses every period (25 Hz), as a chattering policy:
        // the lag passes almost none of the dither, which adds 2·a per period of travel.
        let dithered = |a: f64| {
            commanded((0..3000).map(move |k| {
                let t = k as f64 * 0.02;
                900.0 * (std::f64::consts::TAU * 0.2 * t).sin() + if k % 2 == 0 { a } else { -a }
            }))
        };
        let runs: Vec<(f64, Metrics)> = [0.0, 5.0, 20.0, 50.0, 100.0, 200.0, 400.0, 800.0]
            .into_iter()
            .map(|a| (a, metrics_of(&dithered(a))))
            .collect();
        for w in runs.windows(2) {
            let ((a0, m0), (a1, m1)) = (&w[0], &w[1]);
            assert!(m1.command_chatter_per_s > m0.command_chatter_per_s, "{a0} → {a1} mA");
            assert!(smoothness(m1) <= smoothness(m0), "{a0} → {a1} mA");
        }
        assert_eq!(smoothness(&runs[1].1), 1.0, "a 5 mA dither is below the allowance");
        // ±150 mA reversing every period: 50·300 mA/s = 15 000 mA/s = 8.3 i_max/s, the PPO
        // probe's 0.9 million mA per 60 s, of which the lag follows the slow sine and a little of
        // the dither: about 7.9/s against the allowance of 0.75/s.
        let probe = metrics_of(&dithered(150.0));
        assert!(
            (7.6..8.2).contains(&probe.command_chatter_per_s),
            "{}",
            probe.command_chatter_per_s
        );
        assert!(smoothness(&probe) < 0.15, "{}", smoothness(&probe));
        assert!(smoothness(&runs[7].1) < 0.02, "±800 mA: {}", smoothness(&runs[7].1));
    }

    #[test]
    fn the_command_that_tracks_the_reference_exactly_is_never_penalized() {
        // 10 mm at 2.5 Hz, the end of the identification sweep: tracking it asks the pump for
        // more than its allowance, and the allowance grows by as much.
        let x_d = |k: usize| 0.25 + 0.01 * (std::f64::consts::TAU * 2.5 * k as f64 * 0.02).sin();
        let mut t = commanded(std::iter::repeat_n(0.0, 2500));
        for (k, row) in t.rows.iter_mut().enumerate() {
            (row.reference_m, row.reference_end_m) = (x_d(k), x_d(k + 1));
        }
        let ideal = reference_command_ma(&t, &testbed());
        for (row, i) in t.rows.iter_mut().zip(&ideal) {
            row.pump_current_ma = *i;
        }
        let m = metrics_of(&t);
        assert!(
            m.reference_chatter_per_s > 2.0 * pump_chatter_allowance_per_s(0.25),
            "{m:?}"
        );
        assert!((m.command_chatter_per_s - m.reference_chatter_per_s).abs() < 1e-12);
        assert_eq!(smoothness(&m), 1.0);
        // Rounding noise on a reference at rest does not toggle i* across the dead zone.
        let mut rest = commanded(std::iter::repeat_n(0.0, 500));
        for (k, row) in rest.rows.iter_mut().enumerate() {
            row.reference_end_m = 0.25 + if k % 2 == 0 { 1e-13 } else { -1e-13 };
        }
        assert_eq!(metrics_of(&rest).reference_chatter_per_s, 0.0);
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
        let m = compute(
            &trace(rows),
            &EnergyAccount::default(),
            &EventCounts::default(),
            &testbed(),
        );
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
        let m = compute(&t, &EnergyAccount::default(), &EventCounts::default(), &testbed());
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
            &testbed(),
        );
        let cycle = compute(
            &trace(rows(2e6)),
            &EnergyAccount::default(),
            &EventCounts::default(),
            &testbed(),
        );
        assert!(!calm.oscillation && cycle.oscillation);
        assert_eq!(cycle.shuttle_switching_per_s, 200.0, "2 crossings per 10 ms period");
        assert!((cycle.pressure_oscillation_index_pa - 2e6).abs() < 1.0);
    }
}
