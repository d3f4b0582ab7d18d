//! Reproductions of the circuit experiments of Ch. 5: Table 5.2 (without compensation) and
//! Table 5.3 (with the compensation of §4.4).
//!
//! Protocol (Ch. 5.3–5.4): the testbed preset at 50 Hz runs the built-in scenario
//! `extend-retract` — the rod extends and retracts under the simple proportional outer loop
//! `p` (Table 5.2) or under `p+vl` (Table 5.3) — once per added mass 0, 20.4, …, 142.8 kg (Table
//! 5.3 also 68.2 kg, Fig. 5.17). The oscillation and efficiency flags follow
//! [`crate::criteria`].

use crate::criteria::{CircuitVerdict, judge};
use crate::error::BenchError;
use crate::runner::run_episode;
use crate::trace::Trace;
use serde::Serialize;
use valveless_controllers::make;
use valveless_env::params::PlantParams;
use valveless_env::scenario::Scenario;

/// One row of a thesis table: the added mass and the two flags.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ThesisRow {
    /// Pressure oscillation observed.
    pub oscillation: bool,
    /// Energetically efficient.
    pub efficient: bool,
}

/// Table 5.2 of the thesis: (added mass [kg], oscillation, efficient), without compensation.
pub const TABLE_5_2: [(f64, bool, bool); 8] = [
    (0.0, false, true),
    (20.4, false, true),
    (40.8, true, false),
    (61.2, true, false),
    (81.6, true, false),
    (102.0, true, false),
    (122.4, false, true),
    (142.8, false, true),
];

/// Table 5.3 of the thesis: (added mass [kg], oscillation, efficient), with compensation.
pub const TABLE_5_3: [(f64, bool, bool); 9] = [
    (0.0, false, true),
    (20.4, false, true),
    (40.8, false, true),
    (61.2, false, true),
    (68.2, false, true),
    (81.6, false, true),
    (102.0, false, true),
    (122.4, false, true),
    (142.8, false, true),
];

/// A reproduced table row.
#[derive(Clone, Debug, Serialize)]
pub struct ReproducedRow {
    /// Added mass on the platform [kg] (the total moving mass is 15 kg more).
    pub added_mass_kg: f64,
    /// Our oscillation flag.
    pub oscillation: bool,
    /// Our efficiency flag.
    pub efficient: bool,
    /// The thesis' flags.
    pub thesis: ThesisRow,
    /// The numbers behind our flags.
    pub details: CircuitVerdict,
    /// The recorded episode (for plots; not serialized).
    #[serde(skip)]
    pub trace: Trace,
}

impl ReproducedRow {
    /// Both flags equal the thesis'.
    pub fn matches(&self) -> bool {
        self.oscillation == self.thesis.oscillation && self.efficient == self.thesis.efficient
    }
}

/// A reproduced table.
#[derive(Clone, Debug, Serialize)]
pub struct Reproduction {
    /// "5.2" or "5.3".
    pub table: &'static str,
    /// The controller that ran.
    pub controller: &'static str,
    /// The scenario that ran.
    pub scenario: &'static str,
    /// Seed of the episodes (sensor noise).
    pub seed: u64,
    /// The rows.
    pub rows: Vec<ReproducedRow>,
}

impl Reproduction {
    /// Rows whose flags both match the thesis.
    pub fn matched(&self) -> usize {
        self.rows.iter().filter(|r| r.matches()).count()
    }
}

/// The reproductions that [`reproduce`] knows.
pub const REPRODUCTIONS: [&str; 2] = ["table-5.2", "table-5.3"];

/// The built-in scenario of the Ch. 5 protocol.
pub const PROTOCOL_SCENARIO: &str = "extend-retract";

/// Runs the reproduction `name` (one of [`REPRODUCTIONS`]) with sensor-noise seed `seed`.
pub fn reproduce(name: &str, seed: u64) -> Result<Reproduction, BenchError> {
    reproduce_with(name, seed, &|_| {})
}

/// [`reproduce`] on a plant whose parameters `adjust` changes (after the added mass is set),
/// in the true plant and in the controllers' nominal prior alike: the calibration sweep
/// (`benchmarks/examples/calibration_sweep.rs`).
pub fn reproduce_with(name: &str, seed: u64, adjust: &dyn Fn(&mut PlantParams)) -> Result<Reproduction, BenchError> {
    let (table, controller, rows): (&'static str, &'static str, &[(f64, bool, bool)]) = match name {
        "table-5.2" => ("5.2", "p", &TABLE_5_2),
        "table-5.3" => ("5.3", "p+vl", &TABLE_5_3),
        _ => {
            return Err(BenchError::UnknownReproduction {
                name: name.into(),
                known: REPRODUCTIONS.join(", "),
            });
        }
    };
    let scenario = Scenario::builtin(PROTOCOL_SCENARIO)?;
    let rows = rows
        .iter()
        .map(|&(added_mass_kg, oscillation, efficient)| {
            let mut episode = scenario.sample(seed)?;
            episode.params.load.added_mass_kg = added_mass_kg;
            episode.nominal.load.added_mass_kg = added_mass_kg;
            adjust(&mut episode.params);
            adjust(&mut episode.nominal);
            let mut c = make(controller, &episode.nominal, &serde_json::Value::Null)?;
            let run = run_episode(episode, c.as_mut());
            if let Some(failure) = run.failure {
                return Err(BenchError::ReproductionRun {
                    table,
                    added_mass_kg,
                    failure,
                });
            }
            let details = judge(&run.trace);
            Ok(ReproducedRow {
                added_mass_kg,
                oscillation: details.oscillation,
                efficient: details.efficient,
                thesis: ThesisRow { oscillation, efficient },
                details,
                trace: run.trace,
            })
        })
        .collect::<Result<Vec<_>, BenchError>>()?;
    Ok(Reproduction {
        table,
        controller,
        scenario: PROTOCOL_SCENARIO,
        seed,
        rows,
    })
}

/// The table as readable text, ours beside the thesis'.
pub fn format_table(r: &Reproduction) -> String {
    let yes_no = |b: bool| if b { "Yes" } else { "No" };
    let mut out = format!(
        "Table {} ({} on scenario `{}`, seed {})\n",
        r.table, r.controller, r.scenario, r.seed
    );
    out += "added mass [kg] | oscillation: ours / thesis | efficient: ours / thesis | osc. periods | charge held | crossings/s | match\n";
    out += "----------------|----------------------------|--------------------------|--------------|-------------|-------------|------\n";
    for row in &r.rows {
        out += &format!(
            "{:>15.1} | {:>12} / {:<11} | {:>11} / {:<10} | {:>11.0}% | {:>10.0}% | {:>11.1} | {}\n",
            row.added_mass_kg,
            yes_no(row.oscillation),
            yes_no(row.thesis.oscillation),
            yes_no(row.efficient),
            yes_no(row.thesis.efficient),
            100.0 * row.details.oscillating_fraction,
            100.0 * row.details.charge_held_fraction,
            row.details.crossings_per_s,
            if row.matches() { "yes" } else { "NO" }
        );
    }
    out += &format!("matched {} of {} rows\n", r.matched(), r.rows.len());
    out
}

/// The JSON object of `valveless reproduce <table> --json`.
pub fn to_json(r: &Reproduction) -> serde_json::Value {
    let mut v = serde_json::to_value(r).unwrap_or_default();
    v["matched"] = r.matched().into();
    v
}
