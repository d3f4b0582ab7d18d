//! Benchmark suites as versioned data files (DESIGN §6): `benchmarks/suites/*.toml`.
//!
//! A suite names its scenarios, each either a scenario file or built-in scenario (`scenario =
//! "name-or-path"`) or an inline definition in the scenario-file format (`[scenarios.definition]`,
//! see `env/src/scenario.rs`), optionally with preset overrides on top
//! (`[scenarios.overrides.<section>]`). Sweeps expand one base scenario over the values of one
//! preset field:
//!
//! ```toml
//! schema = "valveless.suite/1"
//! name = "robustness-v1"
//! version = "1.0.0"
//! description = "…"
//!
//! [[sweeps]]
//! name = "mass"                       # scenarios mass-00 … mass-19
//! scenario = "two-sine-82kg"          # a scenario of this suite, a built-in or a path
//! randomize = "added_mass_kg"         # or field = "load.added_mass" with unit = "kg"
//! values = { from = 0.0, to = 142.8, count = 20 }   # or values = [0.0, 20.4, …]
//! ```
//!
//! Loading checks everything and names the file, the scenario and the field of any error.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use valveless_env::scenario::Scenario;

/// Schema identifier a suite file declares.
pub const SUITE_SCHEMA: &str = "valveless.suite/1";

/// Built-in suites (embedded files).
const BUILTIN: &[(&str, &str)] = &[
    ("thesis-v1", include_str!("../suites/thesis-v1.toml")),
    ("robustness-v1", include_str!("../suites/robustness-v1.toml")),
];

/// One scenario of a suite, ready to sample.
#[derive(Clone, Debug)]
pub struct SuiteScenario {
    /// Name within the suite.
    pub name: String,
    /// The thesis figure it reproduces (or "—").
    pub thesis: String,
    /// The scenario.
    pub scenario: Scenario,
}

/// A loaded suite.
#[derive(Clone, Debug)]
pub struct Suite {
    /// Suite name.
    pub name: String,
    /// Suite version.
    pub version: String,
    /// Description.
    pub description: String,
    /// Where it came from (built-in name or path).
    pub origin: String,
    /// The scenarios in file order, sweeps expanded after the plain scenarios.
    pub scenarios: Vec<SuiteScenario>,
}

/// Summary of a suite for result files.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SuiteInfo {
    /// Name.
    pub name: String,
    /// Version.
    pub version: String,
    /// Origin (built-in name or path).
    pub origin: String,
}

/// An error in a suite file, naming where.
#[derive(Debug, thiserror::Error)]
#[error("{origin}: {location}{message}")]
pub struct SuiteError {
    /// File or built-in name.
    pub origin: String,
    /// "scenario `x`: " or "field `y`: " or empty.
    pub location: String,
    /// What is wrong.
    pub message: String,
}

impl Suite {
    /// Names of the built-in suites.
    pub fn builtin_names() -> Vec<&'static str> {
        BUILTIN.iter().map(|(n, _)| *n).collect()
    }

    /// A built-in suite by name, or a suite file by path.
    pub fn load(name_or_path: &str) -> Result<Self, SuiteError> {
        if let Some((name, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            return Self::parse(text, name, None);
        }
        let path = Path::new(name_or_path);
        let text = std::fs::read_to_string(path).map_err(|e| SuiteError {
            origin: name_or_path.into(),
            location: String::new(),
            message: format!(
                "cannot read ({e}); built-in suites are: {}",
                Self::builtin_names().join(", ")
            ),
        })?;
        Self::parse(&text, name_or_path, path.parent())
    }

    /// Parses suite text; relative scenario paths resolve against `dir`.
    pub fn parse(text: &str, origin: &str, dir: Option<&Path>) -> Result<Self, SuiteError> {
        let err = |location: String, message: String| SuiteError {
            origin: origin.into(),
            location,
            message,
        };
        let doc: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| err(String::new(), e.message().to_owned()))?;
        check_keys(
            &doc,
            &["schema", "name", "version", "description", "scenarios", "sweeps"],
            "",
        )
        .map_err(|m| err(String::new(), m))?;
        let string = |key: &str| -> Result<String, SuiteError> {
            match doc.get(key) {
                Some(toml::Value::String(s)) => Ok(s.clone()),
                Some(other) => Err(err(
                    format!("field `{key}`: "),
                    format!("expected a string, found {other}"),
                )),
                None => Err(err(format!("field `{key}`: "), "missing".into())),
            }
        };
        let schema = string("schema")?;
        if schema != SUITE_SCHEMA {
            return Err(err(
                "field `schema`: ".into(),
                format!("`{schema}` is not `{SUITE_SCHEMA}`"),
            ));
        }
        let mut suite = Suite {
            name: string("name")?,
            version: string("version")?,
            description: string("description")?,
            origin: origin.into(),
            scenarios: Vec::new(),
        };
        // Plain scenarios keep their raw tables so that sweeps can derive from them.
        let mut raw: Vec<(String, String, toml::Table)> = Vec::new();
        for (i, entry) in array_of_tables(&doc, "scenarios")
            .map_err(|m| err(String::new(), m))?
            .into_iter()
            .enumerate()
        {
            let name = match entry.get("name") {
                Some(toml::Value::String(s)) => s.clone(),
                _ => return Err(err(format!("scenarios[{i}]: "), "missing string field `name`".into())),
            };
            let at = format!("scenario `{name}`: ");
            check_keys(&entry, &["name", "thesis", "scenario", "definition", "overrides"], "")
                .map_err(|m| err(at.clone(), m))?;
            if raw.iter().any(|(n, _, _)| *n == name) {
                return Err(err(at, "the name is used twice".into()));
            }
            let thesis = match entry.get("thesis") {
                Some(toml::Value::String(s)) => s.clone(),
                None => "—".into(),
                Some(other) => return Err(err(at, format!("field `thesis`: expected a string, found {other}"))),
            };
            let mut table = base_table(&entry, dir, &raw).map_err(|m| err(at.clone(), m))?;
            if let Some(overrides) = entry.get("overrides") {
                let overrides = overrides.as_table().ok_or_else(|| {
                    err(
                        at.clone(),
                        "field `overrides`: expected a table of preset sections".into(),
                    )
                })?;
                merge_overrides(&mut table, overrides).map_err(|m| err(at.clone(), m))?;
            }
            table.insert("name".into(), toml::Value::String(name.clone()));
            raw.push((name, thesis, table));
        }
        let mut expanded = Vec::new();
        for (i, entry) in array_of_tables(&doc, "sweeps")
            .map_err(|m| err(String::new(), m))?
            .into_iter()
            .enumerate()
        {
            let name = match entry.get("name") {
                Some(toml::Value::String(s)) => s.clone(),
                _ => return Err(err(format!("sweeps[{i}]: "), "missing string field `name`".into())),
            };
            let at = format!("sweep `{name}`: ");
            check_keys(
                &entry,
                &["name", "thesis", "scenario", "field", "randomize", "unit", "values"],
                "",
            )
            .map_err(|m| err(at.clone(), m))?;
            let base = base_table(&entry, dir, &raw).map_err(|m| err(at.clone(), m))?;
            let values = sweep_values(entry.get("values")).map_err(|m| err(format!("{at}field `values`: "), m))?;
            let thesis = entry.get("thesis").and_then(|v| v.as_str()).unwrap_or("—").to_owned();
            let width = values.len().saturating_sub(1).to_string().len().max(2);
            let target = match (entry.get("field"), entry.get("randomize")) {
                (Some(toml::Value::String(f)), None) => match f.split_once('.') {
                    Some((s, f)) => SweepTarget::Preset(s.to_owned(), f.to_owned()),
                    None => {
                        return Err(err(
                            at,
                            "field `field`: expected \"section.field\" of the preset format".into(),
                        ));
                    }
                },
                (None, Some(toml::Value::String(slot))) => SweepTarget::Randomize(slot.clone()),
                _ => {
                    return Err(err(
                        at,
                        "give `field` (a preset field) or `randomize` (a slot), as a string".into(),
                    ));
                }
            };
            for (k, value) in values.iter().enumerate() {
                let point = format!("{name}-{k:0width$}");
                let mut table = base.clone();
                let (section, field) = match &target {
                    SweepTarget::Preset(section, field) => (section.clone(), field.clone()),
                    SweepTarget::Randomize(slot) => {
                        let randomize = table
                            .entry("randomize")
                            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                            .as_table_mut()
                            .ok_or_else(|| err(at.clone(), "the base scenario's `randomize` is not a table".into()))?;
                        let written = if slot == "delay_periods" {
                            toml::Value::Integer(value.round() as i64)
                        } else {
                            toml::Value::Float(*value)
                        };
                        randomize.insert(slot.clone(), written);
                        table.insert("name".into(), toml::Value::String(point.clone()));
                        expanded.push((point, format!("{thesis} ({slot} = {value})"), table));
                        continue;
                    }
                };
                let unit = entry.get("unit").and_then(|v| v.as_str()).unwrap_or("1").to_owned();
                let mut override_entry = toml::Table::new();
                let mut quantity = toml::Table::new();
                // A count (e.g. delay_periods) must stay a TOML integer.
                let written =
                    if unit == "1" && value.fract() == 0.0 && section == "sensors" && field.ends_with("periods") {
                        toml::Value::Integer(*value as i64)
                    } else {
                        toml::Value::Float(*value)
                    };
                quantity.insert("value".into(), written);
                quantity.insert("unit".into(), toml::Value::String(unit.clone()));
                quantity.insert(
                    "source".into(),
                    toml::Value::String(format!("suite sweep `{name}` point {k}")),
                );
                let mut fields = toml::Table::new();
                fields.insert(field.clone(), toml::Value::Table(quantity));
                override_entry.insert(section.clone(), toml::Value::Table(fields));
                merge_overrides(&mut table, &override_entry).map_err(|m| err(format!("sweep `{name}`: "), m))?;
                table.insert("name".into(), toml::Value::String(point.clone()));
                expanded.push((point, format!("{thesis} ({section}.{field} = {value} {unit})"), table));
            }
        }
        for (name, thesis, table) in raw.into_iter().chain(expanded) {
            let text = toml::to_string(&table).map_err(|e| err(format!("scenario `{name}`: "), e.to_string()))?;
            let scenario = Scenario::from_toml_str(&text, &format!("{origin}: scenario `{name}`"))
                .map_err(|e| err(String::new(), e.to_string()))?;
            suite.scenarios.push(SuiteScenario { name, thesis, scenario });
        }
        if suite.scenarios.is_empty() {
            return Err(err(String::new(), "a suite needs at least one scenario".into()));
        }
        Ok(suite)
    }

    /// The summary stored in result files.
    pub fn info(&self) -> SuiteInfo {
        SuiteInfo {
            name: self.name.clone(),
            version: self.version.clone(),
            origin: self.origin.clone(),
        }
    }

    /// A scenario by name.
    pub fn scenario(&self, name: &str) -> Option<&SuiteScenario> {
        self.scenarios.iter().find(|s| s.name == name)
    }
}

/// What a sweep varies.
enum SweepTarget {
    /// A preset field (section, field): plant and prior.
    Preset(String, String),
    /// A randomization slot: the true plant only.
    Randomize(String),
}

/// The scenario table an entry starts from: its inline `definition`, or the scenario it names
/// (one of `earlier` in this suite, a built-in, or a file relative to the suite).
fn base_table(
    entry: &toml::Table,
    dir: Option<&Path>,
    earlier: &[(String, String, toml::Table)],
) -> Result<toml::Table, String> {
    match (entry.get("definition"), entry.get("scenario")) {
        (Some(_), Some(_)) => Err("give `scenario` or `definition`, not both".into()),
        (Some(toml::Value::Table(t)), None) => Ok(t.clone()),
        (Some(_), None) => Err("field `definition`: expected a table in the scenario-file format".into()),
        (None, Some(toml::Value::String(name))) => {
            if let Some((_, _, t)) = earlier.iter().find(|(n, _, _)| n == name) {
                return Ok(t.clone());
            }
            let text = match Scenario::builtin_text(name) {
                Ok(text) => text.to_owned(),
                Err(_) => {
                    let path: PathBuf = dir.map_or_else(|| PathBuf::from(name), |d| d.join(name));
                    std::fs::read_to_string(&path).map_err(|e| {
                        format!(
                            "field `scenario`: `{name}` is neither a scenario of this suite, a built-in ({}) nor a readable file ({e})",
                            Scenario::builtin_names().join(", ")
                        )
                    })?
                }
            };
            text.parse::<toml::Table>()
                .map_err(|e| format!("scenario `{name}`: {}", e.message()))
        }
        (None, Some(other)) => Err(format!("field `scenario`: expected a string, found {other}")),
        (None, None) => Err("give `scenario` (a name or path) or an inline `definition`".into()),
    }
}

/// Adds preset-format `overrides` (section → field → quantity) onto a scenario table; an error
/// if the scenario's own `overrides`, or one of its sections the suite adds to, is not a table.
fn merge_overrides(table: &mut toml::Table, overrides: &toml::Table) -> Result<(), String> {
    let target = table
        .entry("overrides")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let found = target.type_str();
    let target = target.as_table_mut().ok_or_else(|| {
        format!("the scenario's field `overrides`: expected a table of preset sections, found {found}")
    })?;
    for (section, fields) in overrides {
        match (target.get_mut(section), fields) {
            (Some(toml::Value::Table(existing)), toml::Value::Table(new)) => {
                for (k, v) in new {
                    existing.insert(k.clone(), v.clone());
                }
            }
            (Some(existing), toml::Value::Table(_)) => {
                return Err(format!(
                    "the scenario's field `overrides.{section}`: expected a table of fields, found {}",
                    existing.type_str()
                ));
            }
            _ => {
                target.insert(section.clone(), fields.clone());
            }
        }
    }
    Ok(())
}

fn array_of_tables(doc: &toml::Table, key: &str) -> Result<Vec<toml::Table>, String> {
    match doc.get(key) {
        None => Ok(Vec::new()),
        Some(toml::Value::Array(items)) => items
            .iter()
            .enumerate()
            .map(|(i, v)| {
                v.as_table()
                    .cloned()
                    .ok_or_else(|| format!("{key}[{i}]: expected a table"))
            })
            .collect(),
        Some(other) => Err(format!("field `{key}`: expected an array of tables, found {other}")),
    }
}

fn check_keys(table: &toml::Table, known: &[&str], prefix: &str) -> Result<(), String> {
    match table.keys().find(|k| !known.contains(&k.as_str())) {
        Some(k) => Err(format!("unknown field `{prefix}{k}` (known: {})", known.join(", "))),
        None => Ok(()),
    }
}

fn sweep_values(value: Option<&toml::Value>) -> Result<Vec<f64>, String> {
    let number = |v: &toml::Value| match v {
        toml::Value::Float(f) if f.is_finite() => Ok(*f),
        toml::Value::Integer(i) => Ok(*i as f64),
        other => Err(format!("expected a finite number, found {other}")),
    };
    match value {
        Some(toml::Value::Array(items)) if !items.is_empty() => items.iter().map(number).collect(),
        Some(toml::Value::Table(t)) => {
            check_keys(t, &["from", "to", "count"], "values.")?;
            let get = |k: &str| t.get(k).ok_or_else(|| format!("missing `{k}`")).and_then(number);
            let (from, to) = (get("from")?, get("to")?);
            let count = get("count")?;
            if count < 2.0 || count.fract() != 0.0 || count > 1000.0 {
                return Err(format!("`count` = {count}: expected an integer 2…1000"));
            }
            let n = count as usize;
            Ok((0..n).map(|k| from + (to - from) * k as f64 / (n - 1) as f64).collect())
        }
        Some(other) => Err(format!(
            "expected a non-empty list or {{ from, to, count }}, found {other}"
        )),
        None => Err("missing".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use valveless_env::scenario::Episode;

    #[test]
    fn builtin_suites_load_with_their_scenarios() {
        let thesis = Suite::load("thesis-v1").unwrap();
        let names: Vec<&str> = thesis.scenarios.iter().map(|s| s.name.as_str()).collect();
        for expected in [
            "step",
            "two-sine-20kg",
            "two-sine-82kg",
            "two-sine-143kg",
            "motor-speed-step",
            "bulk-modulus-half",
            "critical-mass",
            "sweep",
            "randomized",
        ] {
            assert!(names.iter().any(|n| n.starts_with(expected)), "{expected} in {names:?}");
        }
        let sweep = thesis.scenario("sweep").unwrap();
        assert!(sweep.thesis.contains("Figs. 7.5–7.6"), "{}", sweep.thesis);
        assert_eq!(
            sweep.scenario.reference,
            valveless_env::reference::ReferenceSpec::Sweep {
                center_m: 0.25,
                amplitude_m: 0.01,
                start_hz: 0.1,
                end_hz: 2.5,
                sweep_s: 250.0,
            },
            "§7.2: 0.1 Hz to 2.5 Hz in 250 seconds"
        );
        assert_eq!(sweep.scenario.duration_s, 250.0);
        assert!(
            thesis
                .scenarios
                .iter()
                .all(|s| s.thesis != "—" || s.name == "randomized"),
            "each names its figure"
        );
        let robustness = Suite::load("robustness-v1").unwrap();
        for axis in ["mass", "bulk-modulus", "shaft-speed", "pressure-noise", "delay"] {
            let n = robustness
                .scenarios
                .iter()
                .filter(|s| s.name.starts_with(&format!("{axis}-")))
                .count();
            assert!(n >= 5, "{axis}: {n} points");
        }
    }

    #[test]
    fn no_two_thesis_scenarios_run_the_same_protocol() {
        // Equal episodes for one seed would weigh one protocol twice in the score (Fig. 7.19's
        // 0.5/(2π) Hz at 142.8 kg, for one, is `two-sine-143kg`'s 1/(4π) Hz).
        let suite = Suite::load("thesis-v1").unwrap();
        let episodes: Vec<(&str, Episode)> = suite
            .scenarios
            .iter()
            .map(|s| (s.name.as_str(), s.scenario.sample(1).unwrap()))
            .collect();
        for (i, (a, ea)) in episodes.iter().enumerate() {
            for (b, eb) in &episodes[i + 1..] {
                assert_ne!(ea, eb, "`{a}` and `{b}` draw the same episode");
            }
        }
    }

    #[test]
    fn sweep_points_carry_their_value() {
        let text = r#"
            schema = "valveless.suite/1"
            name = "t"
            version = "0"
            description = "d"
            [[sweeps]]
            name = "mass"
            scenario = "extend-retract"
            field = "load.added_mass"
            unit = "kg"
            values = { from = 0.0, to = 100.0, count = 3 }
        "#;
        let suite = Suite::parse(text, "t.toml", None).unwrap();
        let masses: Vec<f64> = suite
            .scenarios
            .iter()
            .map(|s| s.scenario.nominal.load.added_mass_kg)
            .collect();
        assert_eq!(masses, [0.0, 50.0, 100.0]);
        assert_eq!(suite.scenarios[1].name, "mass-01");
    }

    #[test]
    fn invalid_suites_name_file_scenario_and_field() {
        let base = "schema = \"valveless.suite/1\"\nname = \"t\"\nversion = \"0\"\ndescription = \"d\"\n";
        let cases = [
            ("[[scenarios]]\nname = \"a\"\nscenario = \"nope\"\n", "scenario `a`"),
            (
                "[[scenarios]]\nname = \"a\"\nscenario = \"extend-retract\"\ncolour = 1\n",
                "unknown field `colour`",
            ),
            (
                "[[scenarios]]\nname = \"a\"\nscenario = \"extend-retract\"\n[scenarios.overrides.load]\nadded_mass = { value = -5.0, unit = \"kg\", source = \"x\" }\n",
                "added_mass",
            ),
            (
                "[[sweeps]]\nname = \"s\"\nscenario = \"extend-retract\"\nfield = \"load\"\nvalues = [1.0]\n",
                "sweep `s`",
            ),
        ];
        for (body, needle) in cases {
            let e = Suite::parse(&format!("{base}{body}"), "bad.toml", None)
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("bad.toml") && e.contains(needle), "{e}");
        }
        let e = Suite::parse("schema = \"x\"", "bad.toml", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("schema"), "{e}");
    }
}
