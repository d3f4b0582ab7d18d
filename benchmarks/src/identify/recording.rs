//! A recorded run as identification reads it: one [`Sample`] per control period, the
//! measurement the controller saw at the start of the period and the command it held over it.
//!
//! Two sources give the same thing:
//! - a `valveless show --csv` trace ([`Recording::from_trace_csv`]): row k holds the command of
//!   period k and the measurement at its end, so sample k takes the command of row k and the
//!   measurement of row k − 1 (the first row's command, computed from the initial measurement
//!   that has no row, is dropped);
//! - a candump log of the deployed loop ([`super::bus_log`]): each tick's sensor frames and the
//!   commands sent after them.
//!
//! [`Recording::check`] refuses what cannot be identified from (too short, gaps, non-finite or
//! saturated sensors) with an error naming the sample and the signal.

use crate::error::{BenchError, Result};
use valveless_env::plant::Command;

/// Least recorded time that identification accepts [s]: the force balance needs motion both
/// ways and the replay needs several segments.
pub const MIN_DURATION_S: f64 = 8.0;

/// What the controller saw at one sampling instant (after the transport delay).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sensed {
    /// Rod position [m].
    pub position_m: f64,
    /// Line A (cap side) pressure [Pa].
    pub pressure_a_pa: f64,
    /// Line B (rod side) pressure [Pa].
    pub pressure_b_pa: f64,
    /// Pump shaft speed [rpm].
    pub shaft_speed_rpm: f64,
}

/// One control period of a recording.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    /// The measurement at the start of the period, the one the command was computed from.
    pub sensed: Sensed,
    /// The command held over the period.
    pub command: Command,
}

/// A recorded run.
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    /// Where it came from (a file name), for messages and the preset's sources.
    pub origin: String,
    /// Control period [s].
    pub period_s: f64,
    /// The periods, in time order.
    pub samples: Vec<Sample>,
}

/// The columns of a `show --csv` trace that identification reads.
const TRACE_COLUMNS: [&str; 8] = [
    "time_s",
    "measured_position_m",
    "measured_pressure_a_pa",
    "measured_pressure_b_pa",
    "measured_shaft_speed_rpm",
    "pump_current_ma",
    "valve_a",
    "valve_b",
];

impl Recording {
    /// Reads a `valveless show --csv` trace (module doc for the alignment); `origin` names it.
    pub fn from_trace_csv(text: &str, origin: &str) -> Result<Self> {
        let fail = |reason: String| BenchError::Identify {
            origin: origin.to_owned(),
            reason,
        };
        let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
        let (_, header) = lines
            .next()
            .ok_or_else(|| fail("empty file: expected a `valveless show --csv` trace".to_owned()))?;
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        let missing: Vec<&str> = TRACE_COLUMNS.iter().copied().filter(|c| !names.contains(c)).collect();
        if !missing.is_empty() {
            return Err(fail(format!(
                "missing column(s) {} (a `valveless show --csv` trace has them)",
                missing.join(", ")
            )));
        }
        let index: Vec<usize> = TRACE_COLUMNS
            .iter()
            .map(|c| names.iter().position(|n| n == c).unwrap_or_default())
            .collect();
        let mut rows: Vec<[f64; 8]> = Vec::new();
        for (line_index, line) in lines {
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() != names.len() {
                return Err(fail(format!(
                    "line {}: {} fields, the header has {}",
                    line_index + 1,
                    fields.len(),
                    names.len()
                )));
            }
            let mut row = [0.0; 8];
            for (k, &i) in index.iter().enumerate() {
                row[k] = fields[i].parse::<f64>().map_err(|_| {
                    fail(format!(
                        "line {}: column {} = `{}` is not a number",
                        line_index + 1,
                        TRACE_COLUMNS[k],
                        fields[i]
                    ))
                })?;
            }
            rows.push(row);
        }
        if rows.len() < 3 {
            return Err(fail(format!("{} rows: too short to identify from", rows.len())));
        }
        let period_s = rows[1][0] - rows[0][0];
        if !(period_s.is_finite() && period_s > 0.0) {
            return Err(fail(format!(
                "time_s does not increase from the first row to the second ({} → {})",
                rows[0][0], rows[1][0]
            )));
        }
        for pair in rows.windows(2) {
            let step = pair[1][0] - pair[0][0];
            if (step - period_s).abs() > 0.25 * period_s {
                return Err(fail(format!(
                    "a gap at time_s = {}: the rows are {} s apart, the period is {} s (identification needs \
                     every period)",
                    pair[0][0], step, period_s
                )));
            }
        }
        let samples = rows
            .windows(2)
            .map(|pair| Sample {
                sensed: Sensed {
                    position_m: pair[0][1],
                    pressure_a_pa: pair[0][2],
                    pressure_b_pa: pair[0][3],
                    shaft_speed_rpm: pair[0][4],
                },
                command: Command {
                    pump_current_ma: pair[1][5],
                    valve_a: pair[1][6],
                    valve_b: pair[1][7],
                },
            })
            .collect();
        let recording = Self {
            origin: origin.to_owned(),
            period_s,
            samples,
        };
        recording.check()?;
        Ok(recording)
    }

    /// Recorded time [s].
    pub fn duration_s(&self) -> f64 {
        self.samples.len() as f64 * self.period_s
    }

    /// Refuses a recording identification cannot use: shorter than [`MIN_DURATION_S`], a
    /// non-finite value, or a sensor that sat at one value (a saturated or dead sensor) for more
    /// than a fifth of the run. Each error names the signal and the time.
    pub fn check(&self) -> Result<()> {
        let fail = |reason: String| BenchError::Identify {
            origin: self.origin.clone(),
            reason,
        };
        if self.duration_s() < MIN_DURATION_S {
            return Err(fail(format!(
                "{:.2} s recorded ({} periods of {} s): too short, identification needs at least {} s \
                 (record the `identify-excitation` scenario)",
                self.duration_s(),
                self.samples.len(),
                self.period_s,
                MIN_DURATION_S
            )));
        }
        for (k, s) in self.samples.iter().enumerate() {
            let values = [
                ("position", s.sensed.position_m),
                ("pressure A", s.sensed.pressure_a_pa),
                ("pressure B", s.sensed.pressure_b_pa),
                ("shaft speed", s.sensed.shaft_speed_rpm),
                ("pump current", s.command.pump_current_ma),
                ("valve A", s.command.valve_a),
                ("valve B", s.command.valve_b),
            ];
            if let Some((name, value)) = values.iter().find(|(_, v)| !v.is_finite()) {
                return Err(fail(format!(
                    "{name} = {value} at t = {:.3} s (sample {k}): every value must be finite",
                    k as f64 * self.period_s
                )));
            }
        }
        type Read = fn(&Sensed) -> f64;
        let signals: [(&str, Read); 3] = [
            ("pressure A", |s| s.pressure_a_pa),
            ("pressure B", |s| s.pressure_b_pa),
            ("position", |s| s.position_m),
        ];
        for (name, read) in signals {
            let values: Vec<f64> = self.samples.iter().map(|s| read(&s.sensed)).collect();
            let (low, high) = values
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(*v), h.max(*v)));
            for (edge, bound) in [("lowest", low), ("highest", high)] {
                let at_edge = values.iter().filter(|v| **v == bound).count();
                if name != "position" && at_edge * 5 > values.len() && high > low {
                    return Err(fail(format!(
                        "{name} sits at its {edge} value {bound} in {at_edge} of {} samples: a saturated \
                         sensor (identification needs the pressures inside the sensor's range)",
                        values.len()
                    )));
                }
            }
            if high == low {
                return Err(fail(format!(
                    "{name} is {low} throughout: a dead or disconnected sensor"
                )));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace(rows: usize, period_s: f64) -> String {
        let mut text = TRACE_COLUMNS.join(",") + ",extra\n";
        for k in 0..rows {
            let t = (k + 1) as f64 * period_s;
            text.push_str(&format!(
                "{t},{},{},{},1000,{},0,0,7\n",
                0.1 + 1e-3 * (t).sin(),
                1e6 + 1e3 * (3.0 * t).sin(),
                2e6 + 1e3 * (2.0 * t).cos(),
                100.0 * k as f64
            ));
        }
        text
    }

    #[test]
    fn a_trace_pairs_each_command_with_the_measurement_before_it() {
        let r = Recording::from_trace_csv(&trace(500, 0.02), "t.csv").unwrap();
        assert_eq!(r.samples.len(), 499);
        assert!((r.period_s - 0.02).abs() < 1e-12);
        // Sample 0: the measurement of row 0, the command of row 1.
        assert_eq!(r.samples[0].command.pump_current_ma, 100.0);
        assert_eq!(r.samples[0].sensed.position_m, 0.1 + 1e-3 * (0.02f64).sin());
    }

    #[test]
    fn bad_traces_name_what_is_wrong() {
        let short = Recording::from_trace_csv(&trace(100, 0.02), "s.csv")
            .unwrap_err()
            .to_string();
        assert!(short.contains("s.csv") && short.contains("too short"), "{short}");
        let missing = Recording::from_trace_csv("time_s,position_m\n0.02,0.1\n", "m.csv")
            .unwrap_err()
            .to_string();
        assert!(
            missing.contains("measured_position_m") && missing.contains("pump_current_ma"),
            "{missing}"
        );
        let mut gap: Vec<String> = trace(600, 0.02).lines().map(str::to_owned).collect();
        gap.remove(300);
        let gap = Recording::from_trace_csv(&gap.join("\n"), "g.csv")
            .unwrap_err()
            .to_string();
        assert!(gap.contains("a gap at time_s = 5.98"), "{gap}");
        let nan = trace(600, 0.02).replacen(",1000,", ",NaN,", 1);
        let nan = Recording::from_trace_csv(&nan, "n.csv").unwrap_err().to_string();
        assert!(nan.contains("shaft speed = NaN"), "{nan}");
        let text = trace(600, 0.02);
        let saturated: String = text
            .lines()
            .enumerate()
            .map(|(k, l)| {
                if k > 100 && k < 400 {
                    let mut f: Vec<&str> = l.split(',').collect();
                    f[2] = "60000000";
                    f.join(",")
                } else {
                    l.to_owned()
                }
            })
            .collect::<Vec<_>>()
            .join("\n");
        let saturated = Recording::from_trace_csv(&saturated, "p.csv").unwrap_err().to_string();
        assert!(
            saturated.contains("pressure A sits at its highest value"),
            "{saturated}"
        );
    }
}
