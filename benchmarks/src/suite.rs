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

use crate::error::{BenchError, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use valveless_env::EnvError;
use valveless_env::config::FieldKind;
use valveless_env::scenario::Scenario;

/// Schema identifier a suite file declares.
pub const SUITE_SCHEMA: &str = "valveless.suite/1";

/// Built-in suites (embedded files).
const BUILTIN: &[(&str, &str)] = &[
    ("thesis-v1", include_str!("../suites/thesis-v1.toml")),
    ("robustness-v1", include_str!("../suites/robustness-v1.toml")),
    ("circuits-v1", include_str!("../suites/circuits-v1.toml")),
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
    /// The preset file that replaced every scenario's preset ([`Suite::on_preset_file`]).
    pub preset_file: Option<PresetFile>,
}

/// A preset file a whole suite ran on, as the results record it.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct PresetFile {
    /// The path as given.
    pub path: String,
    /// FNV-1a (64 bit) of the file's bytes, in hex: which version of the file ran.
    pub fnv1a_64: String,
}

/// FNV-1a, 64 bit: a stable checksum of a file's bytes (not a cryptographic hash).
pub fn fnv1a_64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

impl Suite {
    /// Every scenario on the preset file at `path` (an identified rig) instead of its own
    /// preset, each scenario's `[overrides]` still applied on top; the file and its checksum go
    /// into the results.
    pub fn on_preset_file(&mut self, path: &Path) -> Result<()> {
        let bytes = std::fs::read(path).map_err(|e| BenchError::io(path, "read", e))?;
        let text = String::from_utf8_lossy(&bytes);
        let origin = path.display().to_string();
        let preset = valveless_env::config::parse_preset(&text, &origin)?;
        for s in &mut self.scenarios {
            let mut nominal = preset;
            valveless_env::config::apply_overrides(&mut nominal, &s.scenario.overrides, &s.scenario.origin)?;
            s.scenario.nominal = nominal;
            s.scenario.plant = valveless_env::scenario::PlantSource::File(path.to_path_buf());
        }
        self.preset_file = Some(PresetFile {
            path: origin,
            fnv1a_64: format!("{:016x}", fnv1a_64(&bytes)),
        });
        Ok(())
    }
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

impl Suite {
    /// Names of the built-in suites.
    pub fn builtin_names() -> Vec<&'static str> {
        BUILTIN.iter().map(|(n, _)| *n).collect()
    }

    /// A built-in suite by name, or a suite file by path.
    pub fn load(name_or_path: &str) -> Result<Self> {
        if let Some((name, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            return Self::parse(text, name, None);
        }
        let path = Path::new(name_or_path);
        let text = std::fs::read_to_string(path).map_err(|source| {
            if source.kind() == std::io::ErrorKind::NotFound {
                BenchError::UnknownSuite {
                    spec: name_or_path.into(),
                    builtin: Self::builtin_names().join(", "),
                    source,
                }
            } else {
                BenchError::io(path, "read", source)
            }
        })?;
        Self::parse(&text, name_or_path, path.parent())
    }

    /// Parses suite text; relative scenario paths resolve against `dir` (none: the working
    /// directory). Every error names `origin`, the scenario or sweep, and the field.
    pub fn parse(text: &str, origin: &str, dir: Option<&Path>) -> Result<Self> {
        let r = Reader { origin };
        let dir = dir.unwrap_or(Path::new(""));
        let doc = valveless_env::config::parse_toml_document(text, origin)?;
        r.check_keys(&doc, TOP_KEYS, "", "")?;
        let schema = r.string(&doc, "schema", "")?;
        if schema != SUITE_SCHEMA {
            return Err(r.invalid("", "schema", &doc["schema"], format!("expected \"{SUITE_SCHEMA}\"")));
        }
        let mut suite = Suite {
            name: r.string(&doc, "name", "")?,
            version: r.string(&doc, "version", "")?,
            description: r.string(&doc, "description", "")?,
            origin: origin.into(),
            scenarios: Vec::new(),
            preset_file: None,
        };
        // Plain scenarios keep their tables so that sweeps can derive from them.
        let mut plain: Vec<Entry> = Vec::new();
        for (i, entry) in r.array_of_tables(&doc, "scenarios")?.into_iter().enumerate() {
            let name = r.entry_name(entry, &format!("scenarios[{i}]: "))?;
            let at = format!("scenario `{name}`: ");
            r.check_keys(entry, SCENARIO_KEYS, &at, "")?;
            if plain.iter().any(|e| e.name == name) {
                return Err(r.invalid(
                    &at,
                    "name",
                    &entry["name"],
                    "another scenario of this suite has this name",
                ));
            }
            let thesis = r.optional_string(entry, "thesis", &at)?.unwrap_or_else(|| "—".into());
            let mut base = r.base_table(entry, dir, &plain, &at)?;
            if let Some(overrides) = entry.get("overrides") {
                let overrides = overrides.as_table().ok_or_else(|| {
                    r.invalid(
                        &at,
                        "overrides",
                        overrides,
                        "expected a table of preset sections ([scenarios.overrides.<section>])",
                    )
                })?;
                let base_at = base.at(&at);
                r.merge_overrides(&mut base.table, overrides, &base_at)?;
            }
            base.table.insert("name".into(), toml::Value::String(name.clone()));
            plain.push(Entry { name, thesis, ..base });
        }
        let mut expanded: Vec<Entry> = Vec::new();
        for (i, entry) in r.array_of_tables(&doc, "sweeps")?.into_iter().enumerate() {
            let name = r.entry_name(entry, &format!("sweeps[{i}]: "))?;
            let at = format!("sweep `{name}`: ");
            r.check_keys(entry, SWEEP_KEYS, &at, "")?;
            let base = r.base_table(entry, dir, &plain, &at)?;
            let values = r.sweep_values(entry.get("values"), &at)?;
            let thesis = r.optional_string(entry, "thesis", &at)?.unwrap_or_else(|| "—".into());
            let target = match (entry.get("field"), entry.get("randomize")) {
                (Some(f), None) => {
                    let text = r.string(entry, "field", &at)?;
                    match text.split_once('.') {
                        Some((section, field)) => SweepTarget::Preset {
                            section: section.to_owned(),
                            field: field.to_owned(),
                            unit: r.optional_string(entry, "unit", &at)?.unwrap_or_else(|| "1".into()),
                        },
                        None => {
                            return Err(r.invalid(&at, "field", f, "expected \"section.field\" of the preset format"));
                        }
                    }
                }
                (None, Some(_)) => {
                    if let Some(unit) = entry.get("unit") {
                        return Err(r.invalid(
                            &at,
                            "unit",
                            unit,
                            "a `randomize` sweep is in the slot's own unit: leave `unit` out",
                        ));
                    }
                    SweepTarget::Randomize(r.string(entry, "randomize", &at)?)
                }
                (Some(_), Some(slot)) => {
                    return Err(r.invalid(
                        &at,
                        "randomize",
                        slot,
                        "give `field` (a preset field) or `randomize` (a slot), not both",
                    ));
                }
                (None, None) => {
                    return Err(r.missing(&at, "field", " (a preset field), or `randomize` (a randomization slot)"));
                }
            };
            let width = values.len().saturating_sub(1).to_string().len().max(2);
            for (k, value) in values.iter().enumerate() {
                let point = format!("{name}-{k:0width$}");
                let mut table = base.table.clone();
                let label = match &target {
                    SweepTarget::Randomize(slot) => {
                        let randomize = table
                            .entry("randomize")
                            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                        if !randomize.is_table() {
                            let reason = format!(
                                "the base scenario's `randomize` is {}, not a table to sweep its slot `{slot}` in",
                                a(randomize)
                            );
                            return Err(r.invalid(&base.at(&at), "randomize", randomize, reason));
                        }
                        // A slot reads whole floats as counts (delay_periods), and a fraction
                        // there is the reader's error, not rounded here.
                        if let Some(t) = randomize.as_table_mut() {
                            t.insert(slot.clone(), toml::Value::Float(*value));
                        }
                        format!("{thesis} ({slot} = {value})")
                    }
                    SweepTarget::Preset { section, field, unit } => {
                        let mut quantity = toml::Table::new();
                        quantity.insert("value".into(), preset_value(section, field, *value));
                        quantity.insert("unit".into(), toml::Value::String(unit.clone()));
                        quantity.insert(
                            "source".into(),
                            toml::Value::String(format!("suite sweep `{name}` point {k}")),
                        );
                        let mut fields = toml::Table::new();
                        fields.insert(field.clone(), toml::Value::Table(quantity));
                        let mut overrides = toml::Table::new();
                        overrides.insert(section.clone(), toml::Value::Table(fields));
                        r.merge_overrides(&mut table, &overrides, &base.at(&at))?;
                        format!("{thesis} ({section}.{field} = {value} {unit})")
                    }
                };
                if plain.iter().chain(&expanded).any(|e| e.name == point) {
                    let reason = format!("its point `{point}` has the name of another scenario of this suite");
                    return Err(r.invalid(&at, "name", &entry["name"], reason));
                }
                table.insert("name".into(), toml::Value::String(point.clone()));
                expanded.push(Entry {
                    name: point,
                    thesis: label,
                    table,
                    dir: base.dir.clone(),
                    file: base.file.clone(),
                });
            }
        }
        for e in plain.into_iter().chain(expanded) {
            let at = match &e.file {
                Some(file) => format!("{origin}: scenario `{}` ({file})", e.name),
                None => format!("{origin}: scenario `{}`", e.name),
            };
            let scenario = Scenario::from_table_at(&e.table, &at, &e.dir)?;
            suite.scenarios.push(SuiteScenario {
                name: e.name,
                thesis: e.thesis,
                scenario,
            });
        }
        if suite.scenarios.is_empty() {
            return Err(r.missing(
                "",
                "scenarios",
                " (a suite needs at least one [[scenarios]] or [[sweeps]] entry)",
            ));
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

    /// The scenario `name` of this suite, run as the suite defines it: a `preset` or
    /// `control_rate_hz` given to replace its own is refused (the suite's scores hold only for
    /// its own definition), and a name the suite does not have is an error listing its
    /// scenarios.
    pub fn scenario_as_defined(
        &self,
        name: &str,
        preset: Option<&str>,
        control_rate_hz: Option<f64>,
    ) -> Result<&SuiteScenario> {
        let s = self.scenario(name).ok_or_else(|| BenchError::NoSuchScenario {
            suite: self.name.clone(),
            name: name.into(),
            known: self.scenario_names(),
        })?;
        let what: Vec<&str> = [
            ("preset", preset.is_some()),
            ("control_rate_hz", control_rate_hz.is_some()),
        ]
        .into_iter()
        .filter_map(|(what, given)| given.then_some(what))
        .collect();
        if !what.is_empty() {
            return Err(BenchError::SuiteScenarioReplaced {
                suite: self.name.clone(),
                name: name.into(),
                what: what.join(" and "),
            });
        }
        Ok(s)
    }

    /// The scenario `spec` names: a scenario of this suite ([`Suite::scenario_as_defined`]),
    /// else a built-in scenario or a scenario file with `preset` and `control_rate_hz` replacing
    /// its own ([`Scenario::resolve`]); the result is named `spec` then. A spec that is none of
    /// these is an error listing the suite's scenarios and the built-in ones; a file that
    /// exists but does not check keeps its own error (file, field and value).
    pub fn resolve_scenario(
        &self,
        spec: &str,
        preset: Option<&str>,
        control_rate_hz: Option<f64>,
    ) -> Result<SuiteScenario> {
        if self.scenario(spec).is_some() {
            return self.scenario_as_defined(spec, preset, control_rate_hz).cloned();
        }
        let spec_path = Path::new(spec).display().to_string();
        match Scenario::resolve(spec, preset, control_rate_hz) {
            Ok(scenario) => Ok(SuiteScenario {
                name: spec.into(),
                thesis: scenario.thesis.clone(),
                scenario,
            }),
            Err(source @ EnvError::UnknownName { kind: "scenario", .. }) => Err(self.unknown_scenario(spec, source)),
            Err(source @ EnvError::Io { .. }) if matches!(&source, EnvError::Io { path, .. } if *path == spec_path) => {
                Err(self.unknown_scenario(spec, source))
            }
            Err(other) => Err(other.into()),
        }
    }

    fn unknown_scenario(&self, spec: &str, source: EnvError) -> BenchError {
        BenchError::UnknownScenario {
            spec: spec.into(),
            suite: self.name.clone(),
            known: self.scenario_names(),
            builtin: Scenario::builtin_names().join(", "),
            source: Box::new(source),
        }
    }

    fn scenario_names(&self) -> String {
        self.scenarios
            .iter()
            .map(|s| s.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

const TOP_KEYS: &[&str] = &["schema", "name", "version", "description", "scenarios", "sweeps"];
const SCENARIO_KEYS: &[&str] = &["name", "thesis", "scenario", "definition", "overrides"];
const SWEEP_KEYS: &[&str] = &["name", "thesis", "scenario", "field", "randomize", "unit", "values"];
/// Most points of a `values = { from, to, count }` sweep.
const MAX_SWEEP_POINTS: i64 = 1000;

/// A scenario table of the suite before it is checked, with where it came from.
struct Entry {
    name: String,
    thesis: String,
    table: toml::Table,
    /// Where a relative `preset_file` of the table is looked up.
    dir: PathBuf,
    /// The scenario file it was read from (for messages), if any.
    file: Option<String>,
}

impl Entry {
    /// `at` (an entry of the suite: "scenario `a`: ") naming the scenario file this table came
    /// from, for errors in the file's own fields.
    fn at(&self, at: &str) -> String {
        match (&self.file, at.strip_suffix(": ")) {
            (Some(file), Some(entry)) => format!("{entry} ({file}): "),
            _ => at.to_owned(),
        }
    }
}

/// What a sweep varies.
enum SweepTarget {
    /// A preset field: plant and prior.
    Preset {
        section: String,
        field: String,
        unit: String,
    },
    /// A randomization slot: the true plant only.
    Randomize(String),
}

/// A sweep value for the preset field `section.field`: a count (delay_periods) must be a TOML
/// integer, so a whole value within ±2⁵³ is written as one; anything else stays a float, for the
/// preset reader to accept or refuse naming the field.
fn preset_value(section: &str, field: &str, value: f64) -> toml::Value {
    let count = valveless_env::config::schema().iter().any(|f| {
        f.section == section && f.name == field && f.kind == FieldKind::Quantity(valveless_env::units::Dimension::Count)
    });
    if count && value.fract() == 0.0 && value.abs() < 2f64.powi(53) {
        toml::Value::Integer(value as i64)
    } else {
        toml::Value::Float(value)
    }
}

/// Walks a suite document, each error naming the file.
struct Reader<'a> {
    origin: &'a str,
}

impl Reader<'_> {
    fn missing(&self, at: &str, field: &str, hint: &'static str) -> BenchError {
        BenchError::SuiteMissingField {
            origin: self.origin.into(),
            at: at.into(),
            field: field.into(),
            hint,
        }
    }

    fn invalid(&self, at: &str, field: &str, value: &toml::Value, reason: impl Into<String>) -> BenchError {
        BenchError::SuiteInvalid {
            origin: self.origin.into(),
            at: at.into(),
            field: field.into(),
            value: show(value),
            reason: reason.into(),
        }
    }

    fn check_keys(&self, table: &toml::Table, known: &[&str], at: &str, prefix: &str) -> Result<()> {
        match table.keys().find(|k| !known.contains(&k.as_str())) {
            Some(k) => Err(BenchError::SuiteUnknownField {
                origin: self.origin.into(),
                at: at.into(),
                field: format!("{prefix}{k}"),
                known: known.join(", "),
            }),
            None => Ok(()),
        }
    }

    fn string(&self, table: &toml::Table, key: &str, at: &str) -> Result<String> {
        self.optional_string(table, key, at)?
            .ok_or_else(|| self.missing(at, key, ""))
    }

    fn optional_string(&self, table: &toml::Table, key: &str, at: &str) -> Result<Option<String>> {
        match table.get(key) {
            None => Ok(None),
            Some(toml::Value::String(s)) => Ok(Some(s.clone())),
            Some(other) => Err(self.invalid(at, key, other, format!("expected a string, found {}", a(other)))),
        }
    }

    /// The `name` of a `[[scenarios]]` or `[[sweeps]]` entry (`at` says which entry).
    fn entry_name(&self, entry: &toml::Table, at: &str) -> Result<String> {
        let name = self.string(entry, "name", at)?;
        if name.trim().is_empty() {
            return Err(self.invalid(at, "name", &entry["name"], "must not be empty"));
        }
        Ok(name)
    }

    fn array_of_tables<'t>(&self, doc: &'t toml::Table, key: &str) -> Result<Vec<&'t toml::Table>> {
        match doc.get(key) {
            None => Ok(Vec::new()),
            Some(toml::Value::Array(items)) => items
                .iter()
                .enumerate()
                .map(|(i, v)| {
                    v.as_table().ok_or_else(|| {
                        self.invalid(
                            "",
                            &format!("{key}[{i}]"),
                            v,
                            format!("expected a table ([[{key}]]), found {}", a(v)),
                        )
                    })
                })
                .collect(),
            Some(other) => Err(self.invalid(
                "",
                key,
                other,
                format!("expected an array of tables ([[{key}]]), found {}", a(other)),
            )),
        }
    }

    /// The scenario table an entry starts from: its inline `definition`, or the scenario it
    /// names (one of `earlier` in this suite, a built-in, or a file relative to `dir`).
    fn base_table(&self, entry: &toml::Table, dir: &Path, earlier: &[Entry], at: &str) -> Result<Entry> {
        let of = |table: toml::Table, dir: PathBuf, file: Option<String>| Entry {
            name: String::new(),
            thesis: String::new(),
            table,
            dir,
            file,
        };
        match (entry.get("definition"), entry.get("scenario")) {
            (Some(_), Some(spec)) => Err(self.invalid(
                at,
                "scenario",
                spec,
                "give `scenario` (a name or path) or an inline `definition`, not both",
            )),
            (Some(toml::Value::Table(t)), None) => Ok(of(t.clone(), dir.to_path_buf(), None)),
            (Some(other), None) => Err(self.invalid(
                at,
                "definition",
                other,
                format!("expected a table in the scenario-file format, found {}", a(other)),
            )),
            (None, Some(value @ toml::Value::String(spec))) => {
                if let Some(e) = earlier.iter().find(|e| e.name == *spec) {
                    return Ok(of(e.table.clone(), e.dir.clone(), e.file.clone()));
                }
                if let Ok(text) = Scenario::builtin_text(spec) {
                    let table = valveless_env::config::parse_toml_document(text, spec)?;
                    return Ok(of(table, dir.to_path_buf(), Some(format!("built-in `{spec}`"))));
                }
                let path = dir.join(spec);
                let file = path.display().to_string();
                let text = std::fs::read_to_string(&path).map_err(|e| {
                    let names: Vec<&str> = earlier.iter().map(|e| e.name.as_str()).collect();
                    self.invalid(
                        at,
                        "scenario",
                        value,
                        format!(
                            "neither a scenario of this suite ({}), a built-in ({}) nor a readable file ({file}: {e})",
                            names.join(", "),
                            Scenario::builtin_names().join(", ")
                        ),
                    )
                })?;
                let table = valveless_env::config::parse_toml_document(&text, &file).map_err(|source| {
                    BenchError::SuiteScenarioFile {
                        origin: self.origin.into(),
                        at: at.into(),
                        source: Box::new(source),
                    }
                })?;
                let parent = path.parent().unwrap_or(Path::new("")).to_path_buf();
                Ok(of(table, parent, Some(file)))
            }
            (None, Some(other)) => Err(self.invalid(
                at,
                "scenario",
                other,
                format!(
                    "expected a string (a scenario of this suite, a built-in name or a path), found {}",
                    a(other)
                ),
            )),
            (None, None) => Err(self.missing(at, "scenario", " (a name or path), or an inline `definition`")),
        }
    }

    /// Adds preset-format `overrides` (section → field → quantity) onto a scenario table; an
    /// error if the scenario's own `overrides`, or one of its sections that they add to, is not
    /// a table.
    fn merge_overrides(&self, table: &mut toml::Table, overrides: &toml::Table, at: &str) -> Result<()> {
        let target = table
            .entry("overrides")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let Some(target) = target.as_table_mut() else {
            let reason = format!(
                "the scenario's own `overrides` is {}, not a table of preset sections to add to",
                a(target)
            );
            return Err(self.invalid(at, "overrides", target, reason));
        };
        for (section, fields) in overrides {
            match (target.get_mut(section), fields) {
                (Some(toml::Value::Table(existing)), toml::Value::Table(new)) => {
                    for (k, v) in new {
                        existing.insert(k.clone(), v.clone());
                    }
                }
                (Some(existing), toml::Value::Table(_)) => {
                    let reason = format!(
                        "the scenario's own `overrides.{section}` is {}, not a table of fields to add to",
                        a(existing)
                    );
                    return Err(self.invalid(at, &format!("overrides.{section}"), existing, reason));
                }
                _ => {
                    target.insert(section.clone(), fields.clone());
                }
            }
        }
        Ok(())
    }

    /// The points of a sweep: a non-empty list of numbers, or `{ from, to, count }`.
    fn sweep_values(&self, value: Option<&toml::Value>, at: &str) -> Result<Vec<f64>> {
        let number = |v: &toml::Value, field: &str| match v {
            toml::Value::Float(f) if f.is_finite() => Ok(*f),
            toml::Value::Integer(i) => Ok(*i as f64),
            other => Err(self.invalid(
                at,
                field,
                other,
                format!("expected a finite number, found {}", a(other)),
            )),
        };
        match value {
            Some(toml::Value::Array(items)) if !items.is_empty() => items
                .iter()
                .enumerate()
                .map(|(k, v)| number(v, &format!("values[{k}]")))
                .collect(),
            Some(toml::Value::Table(t)) => {
                self.check_keys(t, &["from", "to", "count"], at, "values.")?;
                let get = |k: &str| {
                    let field = format!("values.{k}");
                    t.get(k).ok_or_else(|| self.missing(at, &field, "")).map(|v| (v, field))
                };
                let (from, to) = (get("from")?, get("to")?);
                let (from, to) = (number(from.0, &from.1)?, number(to.0, &to.1)?);
                let (count, field) = get("count")?;
                let n = match count {
                    toml::Value::Integer(n) if (2..=MAX_SWEEP_POINTS).contains(n) => *n as usize,
                    other => {
                        let reason = format!("expected a whole number 2…{MAX_SWEEP_POINTS} (a TOML integer)");
                        return Err(self.invalid(at, &field, other, reason));
                    }
                };
                Ok((0..n).map(|k| from + (to - from) * k as f64 / (n - 1) as f64).collect())
            }
            Some(other) => Err(self.invalid(
                at,
                "values",
                other,
                "expected a non-empty list of numbers or { from, to, count }",
            )),
            None => Err(self.missing(at, "values", "")),
        }
    }
}

/// A TOML value as written, cut to 60 characters (a whole inline table says little more);
/// floats outside [1e-3, 1e7) in exponent form.
fn show(value: &toml::Value) -> String {
    let text = match value {
        toml::Value::Float(x) if x.is_finite() && *x != 0.0 && !(1e-3..1e7).contains(&x.abs()) => format!("{x:e}"),
        other => other.to_string(),
    };
    match text.char_indices().nth(60) {
        Some((cut, _)) => format!("{}…", &text[..cut]),
        None => text,
    }
}

/// "a string", "an integer", "an array" (the value's TOML type, for messages).
fn a(value: &toml::Value) -> String {
    let noun = value.type_str();
    let an = noun.starts_with(['a', 'e', 'i', 'o', 'u']);
    format!("{} {noun}", if an { "an" } else { "a" })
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

    const HEADER: &str = "schema = \"valveless.suite/1\"\nname = \"t\"\nversion = \"0\"\ndescription = \"d\"\n";

    #[test]
    fn specs_resolve_to_the_suite_scenario_first_then_a_builtin_then_a_file() {
        let suite = Suite::load("thesis-v1").unwrap();
        let step = suite.resolve_scenario("step", None, None).unwrap();
        assert_eq!(
            step.scenario,
            suite.scenario("step").unwrap().scenario,
            "the suite's own"
        );
        let builtin = suite
            .resolve_scenario("extend-retract", Some("ch3"), Some(100.0))
            .unwrap();
        assert_eq!(
            (builtin.name.as_str(), builtin.scenario.control_rate_hz),
            ("extend-retract", 100.0)
        );
        let e = suite
            .resolve_scenario("step", Some("ch3"), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("runs as the suite defines it: leave preset unset"), "{e}");
        let e = suite.resolve_scenario("no-such", None, None).unwrap_err().to_string();
        for needle in [
            "`no-such` is not a scenario of suite `thesis-v1`",
            "two-sine-82kg",
            "extend-retract",
        ] {
            assert!(e.contains(needle), "{needle}: {e}");
        }
        let e = suite.scenario_as_defined("nope", None, None).unwrap_err().to_string();
        assert!(
            e.starts_with("suite `thesis-v1` has no scenario `nope` (known: step"),
            "{e}"
        );
        // A file that exists but does not check keeps its own error: file, field and value.
        let dir = std::env::temp_dir().join(format!("valveless-suite-resolve-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("short.toml");
        let text = Scenario::builtin_text("extend-retract").unwrap();
        std::fs::write(&path, text.replace("duration_s = ", "duration_s = -")).unwrap();
        let e = suite
            .resolve_scenario(path.to_str().unwrap(), None, None)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(path.to_str().unwrap()) && e.contains("field `duration_s` = -"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_scenario_file_in_a_suite_finds_its_preset_file_beside_itself() {
        let dir = std::env::temp_dir().join(format!("valveless-suite-preset-file-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("scenarios")).unwrap();
        std::fs::write(
            dir.join("scenarios/rig.toml"),
            valveless_env::config::preset_text("ch3").unwrap(),
        )
        .unwrap();
        let text = Scenario::builtin_text("extend-retract")
            .unwrap()
            .replace("preset = \"testbed\"", "preset_file = \"rig.toml\"");
        std::fs::write(dir.join("scenarios/mine.toml"), text).unwrap();
        let body = "[[scenarios]]\nname = \"a\"\nscenario = \"scenarios/mine.toml\"\n";
        let suite = Suite::parse(&format!("{HEADER}{body}"), "s.toml", Some(&dir)).unwrap();
        assert_eq!(
            suite.scenarios[0].scenario.nominal,
            valveless_env::config::preset("ch3").unwrap()
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn sweep_values_are_written_as_given_never_rounded_and_point_names_stay_unique() {
        let sweep = |values: &str| {
            let body = format!(
                "[[sweeps]]\nname = \"d\"\nscenario = \"extend-retract\"\nrandomize = \"delay_periods\"\nvalues = {values}\n"
            );
            Suite::parse(&format!("{HEADER}{body}"), "s.toml", None)
        };
        let delays: Vec<Option<valveless_env::scenario::Distribution>> = sweep("[0, 2]")
            .unwrap()
            .scenarios
            .iter()
            .map(|s| s.scenario.randomize.delay_periods.clone())
            .collect();
        use valveless_env::scenario::Distribution::Fixed;
        assert_eq!(delays, [Some(Fixed(0.0)), Some(Fixed(2.0))]);
        let e = sweep("[0, 1.5]").unwrap_err().to_string();
        assert!(
            e.contains("`randomize.delay_periods` = 1.5") && e.contains("whole number"),
            "{e}"
        );
        let e = sweep("[0, 1000]").unwrap_err().to_string();
        assert!(
            e.contains("randomize.delay_periods") && e.contains("1000") && e.contains("16"),
            "{e}"
        );
        let body = "[[scenarios]]\nname = \"m-01\"\nscenario = \"extend-retract\"\n\
                    [[sweeps]]\nname = \"m\"\nscenario = \"extend-retract\"\nrandomize = \"added_mass_kg\"\nvalues = [0, 1]\n";
        let e = Suite::parse(&format!("{HEADER}{body}"), "s.toml", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("sweep `m`") && e.contains("`m-01`"), "{e}");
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
