//! The recorded time series of one closed-loop episode, one row per control period.

use serde::Serialize;
use valveless_env::env::{Observation, Step};
use valveless_env::plant::Command;

/// One control period of an episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct TraceRow {
    /// Time at the end of the period [s].
    pub time_s: f64,
    /// Reference position x_d the command was computed for [m].
    pub reference_m: f64,
    /// Measured position the command was computed from [m].
    pub measured_position_m: f64,
    /// True position at the end of the period [m].
    pub position_m: f64,
    /// Reference position at the end of the period [m] (compared with `position_m`).
    pub reference_end_m: f64,
    /// True velocity at the end of the period [m/s].
    pub velocity_m_per_s: f64,
    /// True p_a at the end of the period [Pa].
    pub pressure_a_pa: f64,
    /// True p_b at the end of the period [Pa].
    pub pressure_b_pa: f64,
    /// Lowest and highest true p_a within the period [Pa].
    pub pressure_a_range_pa: [f64; 2],
    /// Lowest and highest true p_b within the period [Pa].
    pub pressure_b_range_pa: [f64; 2],
    /// Sign changes of p_a − p_b within the period.
    pub pressure_crossings: u32,
    /// Pump displacement fraction at the end of the period.
    pub displacement_fraction: f64,
    /// Commanded pump current [mA].
    pub pump_current_ma: f64,
    /// Commanded opening of valve 4a.
    pub valve_a: f64,
    /// Commanded opening of valve 4b.
    pub valve_b: f64,
}

/// An episode's rows.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Trace {
    /// Control period [s].
    pub period_s: f64,
    /// Charge pressure of the plant [Pa], the reference line of the pressure plots.
    pub charge_pressure_pa: f64,
    /// Controller compute time per update [ns], one entry per period (measured, not
    /// reproducible; kept out of every other metric).
    pub compute_ns: Vec<u32>,
    /// The rows, in time order.
    pub rows: Vec<TraceRow>,
}

impl Trace {
    /// Appends the period that started at `before` with `command` and ended in `step`.
    pub fn record(&mut self, before: &Observation, command: &Command, step: &Step) {
        self.rows.push(TraceRow {
            time_s: step.observation.period as f64 * self.period_s,
            reference_m: before.reference.position_m,
            measured_position_m: before.measurement.position_m,
            position_m: step.state.position_m,
            reference_end_m: step.observation.reference.position_m,
            velocity_m_per_s: step.state.velocity_m_per_s,
            pressure_a_pa: step.state.pressure_a_pa,
            pressure_b_pa: step.state.pressure_b_pa,
            pressure_a_range_pa: step.summary.pressure_a_range_pa,
            pressure_b_range_pa: step.summary.pressure_b_range_pa,
            pressure_crossings: step.summary.pressure_crossings,
            displacement_fraction: step.state.displacement_fraction,
            pump_current_ma: command.pump_current_ma,
            valve_a: command.valve_a,
            valve_b: command.valve_b,
        });
    }
}
