//! The recorded time series of one closed-loop episode, one row per control period, each row
//! derived from the period's record ([`Step`], DESIGN §1).

use serde::Serialize;
use valveless_env::env::Step;

/// One control period of an episode, as the metrics, criteria and plots read it.
///
/// A flat row of its own rather than the [`Step`] itself: the metrics (DESIGN §6), the
/// oscillation and efficiency criteria (Tables 5.2/5.3), the plots and Python's `bench_run`
/// columns read these fields by name, and their tests build rows without an environment. It is
/// made only by [`TraceRow::of`], from the record.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct TraceRow {
    /// Time at the end of the period, (k + 1)·dt [s].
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

impl TraceRow {
    /// The row of the period recorded in `step`, of an episode with control period `period_s`.
    ///
    /// The time is (k + 1)·dt rather than the plant's running clock ([`Step::time_s`]), so that
    /// rows of different runs at the same rate carry the same times exactly.
    pub fn of(step: &Step, period_s: f64) -> Self {
        let (start, state, summary) = (&step.start, &step.state, &step.summary);
        Self {
            time_s: step.observation.period as f64 * period_s,
            reference_m: start.reference.position_m,
            measured_position_m: start.measurement.position_m,
            position_m: state.position_m,
            reference_end_m: step.observation.reference.position_m,
            velocity_m_per_s: state.velocity_m_per_s,
            pressure_a_pa: state.pressure_a_pa,
            pressure_b_pa: state.pressure_b_pa,
            pressure_a_range_pa: summary.pressure_a_range_pa,
            pressure_b_range_pa: summary.pressure_b_range_pa,
            pressure_crossings: summary.pressure_crossings,
            displacement_fraction: state.displacement_fraction,
            pump_current_ma: step.command.pump_current_ma,
            valve_a: step.command.valve_a,
            valve_b: step.command.valve_b,
        }
    }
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
    /// Appends the period recorded in `step`.
    pub fn record(&mut self, step: &Step) {
        self.rows.push(TraceRow::of(step, self.period_s));
    }
}
