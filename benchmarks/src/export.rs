//! One episode as a table, one row per control period, for analysis outside this crate
//! (`valveless show --csv FILE --json FILE`, DESIGN §6 outputs). Every value is read from the
//! period's record ([`Step`]) or from the controller right after the update that made the
//! period's command; the run is the benchmark's own loop ([`run_env_observed`]), so the table
//! holds the benchmark's run bitwise. The quantities are those of the circuit of Fig. 4.1 and its
//! state (DESIGN §2.1), the reference is the shaped trajectory of Eq. 3.13, the sensors those
//! of DESIGN §2.4.
//!
//! **Rows.** Row k is the period from k·dt to (k + 1)·dt. The states (reference, true,
//! measured) are those at its end, `time_s` = (k + 1)·dt; the command is the one held over the
//! period and the diagnostics are those of the update that computed it, at k·dt, from the
//! measurement of the previous row (the first update saw the initial measurement, which has no
//! row). With this convention the tracking error of the benchmark's metrics is
//! `reference_position_m − position_m` of the same row.
//!
//! **Columns**, in order (names carry their unit, as do the `info` keys of the Python
//! environment, whose names they share):
//!
//! | column | unit | value |
//! |---|---|---|
//! | `time_s` | s | end of the period, (k + 1)·dt |
//! | `position_m` | m | true rod position x |
//! | `velocity_m_per_s` | m/s | true rod velocity |
//! | `pressure_a_pa` | Pa | true line A (cap side) pressure p_a |
//! | `pressure_b_pa` | Pa | true line B (rod side) pressure p_b |
//! | `displacement_fraction` | 1 | pump displacement fraction δ ∈ [−1, 1] |
//! | `shuttle_spool` | 1 | shuttle spool position s ∈ [−1, 1] |
//! | `valve_opening_a` | 1 | flow-control valve 4a opening w_a ∈ [0, 1] |
//! | `valve_opening_b` | 1 | flow-control valve 4b opening w_b ∈ [0, 1] |
//! | `shaft_speed_rpm` | rpm | true pump shaft speed during the period |
//! | `reference_position_m` | m | reference x_d |
//! | `reference_velocity_m_per_s` | m/s | reference ẋ_d |
//! | `reference_acceleration_m_per_s2` | m/s² | reference ẍ_d |
//! | `measured_time_s` | s | sampling time of the measurement (before the transport delay) |
//! | `measured_position_m` | m | measured position, as the next update sees it |
//! | `measured_pressure_a_pa` | Pa | measured p_a |
//! | `measured_pressure_b_pa` | Pa | measured p_b |
//! | `measured_shaft_speed_rpm` | rpm | measured shaft speed |
//! | `pump_current_ma` | mA | commanded pump solenoid current |
//! | `valve_a` | 1 | commanded opening of valve 4a |
//! | `valve_b` | 1 | commanded opening of valve 4b |
//! | `diag_<name>` | — | each of the controller's [`Controller::diagnostics`], e.g. `diag_a_hat` |
//!
//! The diagnostics carry the controller's names (a unit only where the name ends in one,
//! `diag_error_m`); a name that a composite controller reports twice gets `.1`, `.2`, … on its
//! later occurrences (pandas' rule for duplicate headers), and a period that does not report a
//! diagnostic has NaN there.
//!
//! **CSV** ([`EpisodeTable::to_csv`]): a header row of the names, then one line per row, every
//! number written with Rust's `{}` (the shortest decimal that reads back to the same `f64`;
//! non-finite values as `NaN`, `inf`, `-inf`). `pandas.read_csv(path, dtype=float)` reads it
//! bitwise (without `dtype`, a column of whole numbers throughout, such as a closed valve's
//! opening, comes back as integers).
//!
//! **JSON** ([`EpisodeTable::to_json`]): pandas' Table Schema layout, so that
//! `pandas.read_json(path, orient="table", precise_float=True)` reads it in one call
//! (`precise_float` keeps the last bit; both files then give equal frames):
//!
//! ```text
//! {"schema": {"fields": [{"name": "time_s", "type": "number"}, …]},
//!  "data": [{"time_s": 0.02, "position_m": 0.2500013, …}, …],
//!  "metadata": {"format": "valveless.trace/1", "scenario": "step", "suite": "thesis-v1",
//!               "controller": "adaptive+vl", "seed": 1, "period_s": 0.02, "periods": 750,
//!               "failure": null, "columns": [{"name": "time_s", "unit": "s"}, …]}}
//! ```
//!
//! A diagnostic's unit is `null`; non-finite numbers are `null` too (JSON has none).

use crate::runner::run_env_observed;
use serde::Serialize;
use serde::ser::{SerializeMap, SerializeSeq};
use valveless_controllers::{Controller, Diagnostic};
use valveless_env::env::{Env, Step};
use valveless_env::info::{Number, STATE};
use valveless_env::scenario::Episode;

/// Format name and version of the JSON `metadata`.
pub const FORMAT: &str = "valveless.trace/1";

/// Prefix of the diagnostics' column names.
pub const DIAGNOSTIC_PREFIX: &str = "diag_";

/// The columns after [`STATE`]'s (whose `time_s`, the plant's running clock, gives way to the
/// trace's (k + 1)·dt): name, unit and the reader of the period's record.
const RECORD_COLUMNS: [Number<Step>; 9] = [
    ("reference_acceleration_m_per_s2", "m/s²", |s| {
        s.observation.reference.acceleration_m_per_s2
    }),
    ("measured_time_s", "s", |s| s.observation.measurement.time_s),
    ("measured_position_m", "m", |s| s.observation.measurement.position_m),
    ("measured_pressure_a_pa", "Pa", |s| {
        s.observation.measurement.pressure_a_pa
    }),
    ("measured_pressure_b_pa", "Pa", |s| {
        s.observation.measurement.pressure_b_pa
    }),
    ("measured_shaft_speed_rpm", "rpm", |s| {
        s.observation.measurement.shaft_speed_rpm
    }),
    ("pump_current_ma", "mA", |s| s.command.pump_current_ma),
    ("valve_a", "1", |s| s.command.valve_a),
    ("valve_b", "1", |s| s.command.valve_b),
];

/// The columns read from the period's record, in table order after `time_s`.
fn record_columns() -> impl Iterator<Item = &'static Number<Step>> {
    STATE
        .iter()
        .filter(|(name, _, _)| *name != "time_s")
        .chain(&RECORD_COLUMNS)
}

/// One column of an [`EpisodeTable`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Column {
    /// The name, with its unit (`pressure_a_pa`).
    pub name: String,
    /// The unit (`Pa`, `1` for a ratio); `None` for a controller's diagnostic.
    pub unit: Option<&'static str>,
}

/// What a table is of: the JSON `metadata`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Metadata {
    /// [`FORMAT`].
    pub format: &'static str,
    /// The scenario as named on the command line.
    pub scenario: String,
    /// The suite the scenario was looked up in.
    pub suite: String,
    /// The controller spec, e.g. `adaptive+vl`.
    pub controller: String,
    /// The episode seed.
    pub seed: u64,
    /// Control period dt [s].
    pub period_s: f64,
    /// Number of rows.
    pub periods: usize,
    /// Why the episode stopped early (a command the environment rejected), if it did.
    pub failure: Option<String>,
    /// The columns, in order, with their units.
    pub columns: Vec<Column>,
}

/// One episode, one row per control period (see the module docs for the columns).
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeTable {
    /// What the table is of, and its columns.
    pub metadata: Metadata,
    /// The rows, one value per column.
    pub rows: Vec<Vec<f64>>,
}

impl EpisodeTable {
    /// Runs `controller` (built from the spec `controller_spec`) on `episode` as the benchmark
    /// does and tables every period; `scenario` and `suite` only label the table.
    pub fn record(
        scenario: &str,
        suite: &str,
        controller_spec: &str,
        episode: Episode,
        controller: &mut dyn Controller,
    ) -> Self {
        let seed = episode.seed;
        let mut periods: Vec<(Step, Vec<Diagnostic>)> = Vec::new();
        let run = run_env_observed(Env::new(episode), controller, |step, c| {
            let mut diagnostics = Vec::new();
            c.diagnostics(&mut diagnostics);
            periods.push((*step, diagnostics));
        });
        let diagnostics = DiagnosticColumns::of(periods.iter().map(|(_, d)| d.as_slice()));
        let mut columns = vec![Column {
            name: "time_s".into(),
            unit: Some("s"),
        }];
        columns.extend(record_columns().map(|&(name, unit, _)| Column {
            name: name.into(),
            unit: Some(unit),
        }));
        columns.extend(diagnostics.names.iter().map(|name| Column {
            name: name.clone(),
            unit: None,
        }));
        // The trace's row carries the time, so that table and trace agree by construction.
        let rows = run
            .trace
            .rows
            .iter()
            .zip(&periods)
            .map(|(row, (step, reported))| {
                let mut values = Vec::with_capacity(columns.len());
                values.push(row.time_s);
                values.extend(record_columns().map(|(_, _, get)| get(step)));
                values.extend(diagnostics.values(reported));
                values
            })
            .collect::<Vec<_>>();
        Self {
            metadata: Metadata {
                format: FORMAT,
                scenario: scenario.into(),
                suite: suite.into(),
                controller: controller_spec.into(),
                seed,
                period_s: run.trace.period_s,
                periods: rows.len(),
                failure: run.failure,
                columns,
            },
            rows,
        }
    }

    /// The values of the column `name`, if the table has it.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let j = self.metadata.columns.iter().position(|c| c.name == name)?;
        Some(self.rows.iter().map(|row| row[j]).collect())
    }

    /// The table as CSV (see the module docs).
    pub fn to_csv(&self) -> String {
        use std::fmt::Write;
        let names: Vec<String> = self.metadata.columns.iter().map(|c| csv_field(&c.name)).collect();
        let mut out = names.join(",");
        out.push('\n');
        for row in &self.rows {
            for (j, value) in row.iter().enumerate() {
                if j > 0 {
                    out.push(',');
                }
                // Writing into a String cannot fail.
                let _ = write!(out, "{value}");
            }
            out.push('\n');
        }
        out
    }

    /// The table as JSON in pandas' Table Schema layout (see the module docs).
    pub fn to_json(&self) -> String {
        #[derive(Serialize)]
        struct Field<'a> {
            name: &'a str,
            #[serde(rename = "type")]
            kind: &'static str,
        }
        #[derive(Serialize)]
        struct Schema<'a> {
            fields: Vec<Field<'a>>,
        }
        #[derive(Serialize)]
        struct Document<'a> {
            schema: Schema<'a>,
            data: Records<'a>,
            metadata: &'a Metadata,
        }
        let document = Document {
            schema: Schema {
                fields: (self.metadata.columns.iter())
                    .map(|c| Field {
                        name: &c.name,
                        kind: "number",
                    })
                    .collect(),
            },
            data: Records(self),
            metadata: &self.metadata,
        };
        // Plain strings and numbers (non-finite ones become null): serializing cannot fail.
        serde_json::to_string(&document).unwrap_or_default()
    }
}

/// The rows as JSON records, one object per row, written without building them.
struct Records<'a>(&'a EpisodeTable);

impl Serialize for Records<'_> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        struct Record<'a>(&'a [Column], &'a [f64]);
        impl Serialize for Record<'_> {
            fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
                let mut map = serializer.serialize_map(Some(self.1.len()))?;
                for (column, value) in self.0.iter().zip(self.1) {
                    map.serialize_entry(&column.name, value)?;
                }
                map.end()
            }
        }
        let table = self.0;
        let mut seq = serializer.serialize_seq(Some(table.rows.len()))?;
        for row in &table.rows {
            seq.serialize_element(&Record(&table.metadata.columns, row))?;
        }
        seq.end()
    }
}

/// The diagnostic columns of a run: every (name, occurrence) any period reported, in the order
/// first seen.
struct DiagnosticColumns {
    keys: Vec<(&'static str, usize)>,
    names: Vec<String>,
}

impl DiagnosticColumns {
    fn of<'a>(periods: impl Iterator<Item = &'a [Diagnostic]>) -> Self {
        let mut keys: Vec<(&'static str, usize)> = Vec::new();
        for reported in periods {
            for key in occurrences(reported) {
                if !keys.contains(&key) {
                    keys.push(key);
                }
            }
        }
        let names = (keys.iter())
            .map(|&(name, n)| match n {
                0 => format!("{DIAGNOSTIC_PREFIX}{name}"),
                n => format!("{DIAGNOSTIC_PREFIX}{name}.{n}"),
            })
            .collect();
        Self { keys, names }
    }

    /// One value per column from what one period reported (NaN where it reported nothing).
    fn values(&self, reported: &[Diagnostic]) -> impl Iterator<Item = f64> {
        let mut values = vec![f64::NAN; self.keys.len()];
        for (key, &(_, value)) in occurrences(reported).zip(reported) {
            if let Some(j) = self.keys.iter().position(|k| *k == key) {
                values[j] = value;
            }
        }
        values.into_iter()
    }
}

/// Each reported name with how many times it came before in the same report.
fn occurrences(reported: &[Diagnostic]) -> impl Iterator<Item = (&'static str, usize)> + '_ {
    reported
        .iter()
        .enumerate()
        .map(|(i, &(name, _))| (name, reported[..i].iter().filter(|(n, _)| *n == name).count()))
}

/// A CSV header field, quoted if it holds a comma, a quote or a line break.
fn csv_field(name: &str) -> String {
    if name.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", name.replace('"', "\"\""))
    } else {
        name.to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use valveless_env::scenario::Scenario;

    fn table(controller: &str) -> EpisodeTable {
        let episode = Scenario::builtin("extend-retract").unwrap().sample(2).unwrap();
        let mut c = valveless_controllers::make(controller, &episode.nominal, &serde_json::Value::Null).unwrap();
        EpisodeTable::record("extend-retract", "none", controller, episode, c.as_mut())
    }

    #[test]
    fn the_module_docs_list_every_fixed_column_with_its_unit_in_order() {
        let source = include_str!("export.rs");
        let documented: Vec<(String, String)> = source
            .lines()
            .filter_map(|line| line.strip_prefix("//! | `"))
            .filter(|rest| !rest.starts_with(DIAGNOSTIC_PREFIX))
            .map(|rest| {
                let cells: Vec<&str> = rest.split(" | ").collect();
                (cells[0].trim_end_matches('`').to_owned(), cells[1].to_owned())
            })
            .collect();
        let t = table("p");
        let fixed: Vec<(String, String)> = (t.metadata.columns.iter())
            .filter(|c| c.unit.is_some())
            .map(|c| (c.name.clone(), c.unit.unwrap_or_default().to_owned()))
            .collect();
        assert_eq!(documented, fixed);
    }

    #[test]
    fn diagnostics_become_columns_and_repeated_names_stay_apart() {
        let t = table("adaptive+vl");
        let names: Vec<&str> = t.metadata.columns.iter().map(|c| c.name.as_str()).collect();
        assert!(names.contains(&"diag_b") && names.contains(&"diag_u_p"), "{names:?}");
        let estimate = t.column("diag_b").unwrap();
        assert!(estimate.iter().all(|b| b.is_finite()));
        assert!(estimate.first() != estimate.last(), "the estimate of b moves");
        let mut sorted = names.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), names.len(), "column names are unique");

        let reported: [&[Diagnostic]; 2] = [&[("x", 1.0), ("y", 2.0), ("x", 3.0)], &[("y", 4.0)]];
        let columns = DiagnosticColumns::of(reported.into_iter());
        assert_eq!(columns.names, ["diag_x", "diag_y", "diag_x.1"]);
        let second: Vec<f64> = columns.values(reported[1]).collect();
        assert_eq!(second[1], 4.0);
        assert!(second[0].is_nan() && second[2].is_nan());
    }

    #[test]
    fn csv_and_json_hold_every_value_bitwise() {
        let mut t = table("p+vl");
        t.rows[3][1] = f64::NAN;
        t.rows[4][1] = 1e-300;
        let csv = t.to_csv();
        let mut lines = csv.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(header.len(), t.metadata.columns.len());
        let parsed: Vec<Vec<f64>> = lines
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect();
        assert_eq!(parsed.len(), t.rows.len());
        for (a, b) in parsed.iter().zip(&t.rows) {
            assert!(
                a.iter()
                    .zip(b)
                    .all(|(x, y)| x.to_bits() == y.to_bits() || x.is_nan() && y.is_nan())
            );
        }
        let json: serde_json::Value = serde_json::from_str(&t.to_json()).unwrap();
        assert_eq!(json["metadata"]["periods"], t.rows.len());
        assert_eq!(json["data"][3]["position_m"], serde_json::Value::Null, "NaN is null");
        assert_eq!(json["data"][4]["position_m"].as_f64(), Some(1e-300));
        assert_eq!(json["data"].as_array().map(Vec::len), Some(t.rows.len()));
        let fields: Vec<&str> = (json["schema"]["fields"].as_array().unwrap().iter())
            .map(|f| f["name"].as_str().unwrap())
            .collect();
        assert_eq!(fields, header);
    }
}
