//! Presets: the [`PlantParams`] of a rig as a TOML data file, every value with its unit and its
//! source (DESIGN §2.3).
//!
//! Built in (embedded, see [`preset_names`]):
//! - `testbed`: the hydraulic lifter of Ch. 5 and 7 (Ch. 5.1, Table 5.1, Fig. 7.2), with the
//!   line and leakage values of Table 3.1 (a simulation of a similar rig);
//! - `ch3`: the Table 3.1 simulation of the symmetric model, Eq. 3.3;
//! - `backhoe`: the boom function of §4.5 (pump bandwidth ~10 Hz, charge 200 psi); Fig. 4.16 is
//!   not in the text, so its geometry and load are assumptions, said so in each source.
//!
//! # File format
//!
//! One table per member of [`PlantParams`] (`[cylinder]`, `[load]`, `[friction]`, `[pump]`,
//! `[fluid]`, `[lines]`, `[valves]`, `[sensors]`); one key per struct field, named as the field
//! without its unit suffix (`piston_diameter_m` ↔ `piston_diameter`); each value an inline table
//! with the number as the source prints it, its unit (see [`crate::units`]) and its source:
//!
//! ```toml
//! description = "…"            # optional
//! [cylinder]
//! piston_diameter = { value = 1.5, unit = "in", source = "Ch. 5.1: piston diameter 1.5 in" }
//! [valves]
//! shuttle_model = { value = "spool", source = "DESIGN §2.2 default" }   # a choice: no unit
//! [sensors]
//! delay_periods = { value = 0, unit = "1", source = "…" }              # a count: an integer
//! ```
//!
//! A source names the thesis section, table or figure, or starts with `calibrated:` (a value the
//! thesis does not give, chosen so the reproductions of DESIGN §6 hold, with the reasoning) or
//! `assumption:` (a plausible value for the named component). It is required: a value without
//! its origin cannot be reviewed.
//!
//! # Checks
//!
//! The file is parsed into a [`toml::Table`] and walked along a static schema
//! ([`schema()`]: section, field, dimension, physical range), so each error is exact and names the
//! file and the dotted field ([`EnvError`]): a missing field or `source` → `MissingField`; an
//! unknown section, field or key inside the inline table → `UnknownField` with a "did you mean"
//! hint; a unit of another dimension → `WrongUnit`; a non-finite number (TOML allows `inf` and
//! `nan`), a value outside its physical range, or a broken relation between fields (rod smaller
//! than the piston, `i_a < i_b ≤ i_max` of Fig. 7.2, static ≥ Coulomb friction,
//! cracking < charge < relief pressure, positive total mass) → `InvalidValue` with the value as
//! written and the reason.
//!
//! [`apply_overrides`] reads the same format partially (scenario files use it to change a few
//! values of a preset).
//!
//! ```
//! use valveless_env::config;
//! let testbed = config::preset("testbed").unwrap();
//! assert!((testbed.cylinder.area_ratio() - 0.5556).abs() < 1e-4); // α of DESIGN §2.3
//! let sources = config::preset_sources("testbed").unwrap();
//! let charge = sources.iter().find(|s| s.field == "valves.charge_pressure").unwrap();
//! assert_eq!(charge.written, "150 psi");
//! assert!(charge.source.starts_with("Ch. 5.1"));
//! ```

mod read;
pub(crate) mod schema;

use std::path::Path;

pub use schema::{Bound, FieldInfo, FieldKind, Range};

use crate::error::{EnvError, Result};
use crate::params::PlantParams;
use crate::units::{self, Dimension};
pub(crate) use read::*;
use schema::{Access, SCHEMA, SECTIONS};

/// Built-in presets: (name, path in the repository, text).
const PRESETS: &[(&str, &str, &str)] = &[
    (
        "testbed",
        "env/presets/testbed.toml",
        include_str!("../presets/testbed.toml"),
    ),
    ("ch3", "env/presets/ch3.toml", include_str!("../presets/ch3.toml")),
    (
        "backhoe",
        "env/presets/backhoe.toml",
        include_str!("../presets/backhoe.toml"),
    ),
];

/// Names of the built-in presets: `testbed`, `ch3`, `backhoe`.
pub fn preset_names() -> &'static [&'static str] {
    &["testbed", "ch3", "backhoe"]
}

/// One value of a preset file with its provenance, for docs and tests.
#[derive(Clone, Debug, PartialEq)]
pub struct SourcedValue {
    /// Dotted name in the file: `cylinder.piston_diameter`.
    pub field: String,
    /// As written in the file: `"1.5 in"`, `"spool"`.
    pub written: String,
    /// The stored value (SI, rpm or mA); `None` for a choice.
    pub si_value: Option<f64>,
    /// The stored unit (`m`, `Pa`, `mA`); empty for a choice.
    pub si_unit: &'static str,
    /// The source or calibration reasoning.
    pub source: String,
}

/// Every field of a preset file: section, name, dimension and range (for docs and tools).
pub fn schema() -> &'static [FieldInfo] {
    SCHEMA
}

fn builtin(name: &str) -> Result<(&'static str, &'static str)> {
    PRESETS
        .iter()
        .find(|(n, _, _)| *n == name)
        .map(|(_, origin, text)| (*origin, *text))
        .ok_or_else(|| EnvError::UnknownName {
            kind: "preset",
            name: name.to_owned(),
            available: preset_names().join(", "),
        })
}

/// The text of a built-in preset file.
pub fn preset_text(name: &str) -> Result<&'static str> {
    builtin(name).map(|(_, text)| text)
}

/// The parameters of a built-in preset (`UnknownName` lists the built-in names).
pub fn preset(name: &str) -> Result<PlantParams> {
    let (origin, text) = builtin(name)?;
    parse_preset(text, origin)
}

/// Every value of a built-in preset with its source, in file order.
pub fn preset_sources(name: &str) -> Result<Vec<SourcedValue>> {
    let (origin, text) = builtin(name)?;
    parse_preset_with_sources(text, origin).map(|(_, sources)| sources)
}

/// Parses `text` as a TOML document for any reader of this project's data files (presets,
/// scenarios, benchmark suites): a syntax error is [`EnvError::Syntax`] naming `origin`, the
/// line and the column.
pub fn parse_toml_document(text: &str, origin: &str) -> Result<toml::Table> {
    parse_toml(text, origin)
}

/// Parses a complete preset file; `origin` (a path or name) prefixes every error.
pub fn parse_preset(text: &str, origin: &str) -> Result<PlantParams> {
    parse_preset_with_sources(text, origin).map(|(params, _)| params)
}

/// Reads and parses a preset file.
pub fn load_preset_file(path: &Path) -> Result<PlantParams> {
    let text = std::fs::read_to_string(path).map_err(|source| EnvError::Io {
        path: path.display().to_string(),
        source,
    })?;
    parse_preset(&text, &path.display().to_string())
}

/// Parses a complete preset file and returns every value with its source.
pub fn parse_preset_with_sources(text: &str, origin: &str) -> Result<(PlantParams, Vec<SourcedValue>)> {
    let doc = parse_toml(text, origin)?;
    let mut allowed: Vec<&str> = SECTIONS.to_vec();
    allowed.push("description");
    check_keys(&doc, &allowed, origin, "")?;
    if let Some(d) = doc.get("description") {
        string(d, origin, "description")?;
    }
    let mut params = schema::blank();
    let mut sources = Vec::with_capacity(SCHEMA.len());
    for section in SECTIONS {
        let table = table(require(&doc, section, origin, "")?, origin, section)?;
        check_section_keys(table, section, origin, "")?;
        for info in SCHEMA.iter().filter(|f| f.section == *section) {
            let value = require(table, info.name, origin, section)?;
            sources.push(read_field(&mut params, info, value, origin, "")?);
        }
    }
    check_relations(&params, origin, "", &sources, true)?;
    Ok((params, sources))
}

/// Applies a partial preset table (same sections, fields and inline tables as a preset file) on
/// top of `params`, then re-checks the relations between fields.
pub fn apply_overrides(params: &mut PlantParams, table: &toml::Table, origin: &str) -> Result<()> {
    apply_overrides_at(params, table, origin, "").map(|_| ())
}

/// [`apply_overrides`] for a table found at `prefix` in its file (`overrides` in a scenario), so
/// messages name the field as written there; returns what was applied.
pub(crate) fn apply_overrides_at(
    params: &mut PlantParams,
    table: &toml::Table,
    origin: &str,
    prefix: &str,
) -> Result<Vec<SourcedValue>> {
    check_keys(table, SECTIONS, origin, prefix)?;
    let mut applied = Vec::new();
    let mut updated = *params;
    for section in SECTIONS {
        let Some(value) = table.get(*section) else { continue };
        let section_table = self::table(value, origin, &join(prefix, section))?;
        check_section_keys(section_table, section, origin, prefix)?;
        for (key, value) in section_table {
            let info = schema::field(section, key).expect("keys checked against the schema");
            applied.push(read_field(&mut updated, info, value, origin, prefix)?);
        }
    }
    check_relations(&updated, origin, prefix, &applied, true)?;
    *params = updated;
    Ok(applied)
}

/// Checks every field of `params` against its range and the relations between fields, as a file
/// would be checked; for parameters built or changed in code.
pub fn validate(params: &PlantParams, origin: &str) -> Result<()> {
    validate_with(params, origin, true)
}

/// [`validate`]; `driver_reaches_full_displacement` = false skips `i_b ≤ i_max`, which a drawn
/// dead zone may break on purpose (that pump never reaches full displacement).
pub(crate) fn validate_with(params: &PlantParams, origin: &str, driver_reaches_full_displacement: bool) -> Result<()> {
    for info in SCHEMA {
        match info.get(params) {
            Some(x) if !info.range.contains(x) => {
                let value = format!("{} {}", fmt_num(x), info.base_unit());
                return Err(out_of_range(info, origin, &info.path(), value));
            }
            _ => {}
        }
    }
    check_relations(params, origin, "", &[], driver_reaches_full_displacement)
}

fn check_section_keys(table: &toml::Table, section: &str, origin: &str, prefix: &str) -> Result<()> {
    for key in table.keys() {
        if schema::field(section, key).is_none() {
            let mut hint = did_you_mean(key, SCHEMA.iter().filter(|f| f.section == section).map(|f| f.name));
            if hint.is_empty() {
                if let Some(elsewhere) = SCHEMA.iter().find(|f| f.name == key) {
                    hint = format!(
                        ", did you mean `{}` (in [{}])?",
                        join(prefix, &elsewhere.path()),
                        elsewhere.section
                    );
                }
            }
            return Err(EnvError::UnknownField {
                origin: origin.to_owned(),
                field: join(prefix, &join(section, key)),
                hint,
            });
        }
    }
    Ok(())
}

fn out_of_range(info: &FieldInfo, origin: &str, field: &str, value: String) -> EnvError {
    EnvError::InvalidValue {
        origin: origin.to_owned(),
        field: field.to_owned(),
        value,
        reason: format!("must be {}: {}", info.range.describe(info.base_unit()), info.why),
    }
}

/// Reads one `{ value, unit, source }` entry into `params`.
fn read_field(
    params: &mut PlantParams,
    info: &FieldInfo,
    value: &toml::Value,
    origin: &str,
    prefix: &str,
) -> Result<SourcedValue> {
    let path = join(prefix, &info.path());
    let invalid = |value: String, reason: String| EnvError::InvalidValue {
        origin: origin.to_owned(),
        field: path.clone(),
        value,
        reason,
    };
    let Some(entry) = value.as_table() else {
        let form = match info.kind {
            FieldKind::Choice(_) => "{ value = \"…\", source = \"…\" }",
            FieldKind::Quantity(_) => "{ value = …, unit = \"…\", source = \"…\" }",
        };
        return Err(invalid(show(value), format!("expected an inline table {form}")));
    };
    let keys: &[&str] = match info.kind {
        FieldKind::Choice(_) => &["value", "source"],
        FieldKind::Quantity(_) => &["value", "unit", "source"],
    };
    check_keys(entry, keys, origin, &path)?;
    let raw = require(entry, "value", origin, &path)?;
    let source_path = join(&path, "source");
    let source = string(require(entry, "source", origin, &path)?, origin, &source_path)?;
    if source.trim().is_empty() {
        return Err(EnvError::InvalidValue {
            origin: origin.to_owned(),
            field: source_path,
            value: "\"\"".to_owned(),
            reason: "say where the value comes from (thesis section, data sheet, or `calibrated: …` / \
                     `assumption: …` with the reasoning)"
                .to_owned(),
        });
    }
    let (written, si_value) = match info.kind {
        FieldKind::Choice(options) => {
            let text = string(raw, origin, &path)?;
            if !options.contains(&text) {
                let hint = did_you_mean(text, options.iter().copied());
                return Err(invalid(
                    format!("\"{text}\""),
                    format!("expected one of: {}{hint}", options.join(", ")),
                ));
            }
            if let Access::Choice { set, .. } = info.access {
                set(params, text);
            }
            (text.to_owned(), None)
        }
        FieldKind::Quantity(dimension) => {
            let x = if dimension == Dimension::Count {
                whole(raw, origin, &path)? as f64
            } else {
                number(raw, origin, &path)?
            };
            let unit_path = join(&path, "unit");
            let unit = string(require(entry, "unit", origin, &path)?, origin, &unit_path)?;
            let si = units::to_si(dimension, x, unit).ok_or_else(|| wrong_unit(dimension, unit, origin, &path))?;
            let written = if unit == "1" || unit == "-" {
                fmt_num(x)
            } else {
                format!("{} {unit}", fmt_num(x))
            };
            if !info.range.contains(si) {
                let shown = if unit == dimension.base_unit() {
                    written
                } else {
                    format!("{written} (= {} {})", fmt_num(si), dimension.base_unit())
                };
                return Err(out_of_range(info, origin, &path, shown));
            }
            match info.access {
                Access::Real(field) => *field(params) = si,
                Access::Whole(field) => *field(params) = si as u32,
                Access::Choice { .. } => unreachable!("a choice has no unit"),
            }
            (written, Some(si))
        }
    };
    Ok(SourcedValue {
        field: info.path(),
        written,
        si_value,
        si_unit: info.base_unit(),
        source: source.to_owned(),
    })
}

fn wrong_unit(dimension: Dimension, unit: &str, origin: &str, path: &str) -> EnvError {
    let mut expected = units::accepted_units(dimension).join(", ");
    let others: Vec<&str> = units::dimensions_of(unit).iter().map(|d| d.name()).collect();
    expected.push_str(&format!(" for a {}", dimension.name()));
    if !others.is_empty() {
        expected.push_str(&format!("; `{unit}` measures {}", others.join(" or ")));
    }
    EnvError::WrongUnit {
        origin: origin.to_owned(),
        field: path.to_owned(),
        unit: unit.to_owned(),
        expected,
    }
}

/// An order that must hold between two fields.
#[derive(Clone, Copy)]
enum Order {
    Less,
    LessOrEqual,
    Greater,
    GreaterOrEqual,
}

impl Order {
    fn holds(self, a: f64, b: f64) -> bool {
        match self {
            Order::Less => a < b,
            Order::LessOrEqual => a <= b,
            Order::Greater => a > b,
            Order::GreaterOrEqual => a >= b,
        }
    }
    fn symbol(self) -> &'static str {
        match self {
            Order::Less => "<",
            Order::LessOrEqual => "≤",
            Order::Greater => ">",
            Order::GreaterOrEqual => "≥",
        }
    }
    fn flipped(self) -> Order {
        match self {
            Order::Less => Order::Greater,
            Order::LessOrEqual => Order::GreaterOrEqual,
            Order::Greater => Order::Less,
            Order::GreaterOrEqual => Order::LessOrEqual,
        }
    }
}

/// `subject order other` must hold; `why` explains it.
const RELATIONS: &[(&str, Order, &str, &str)] = &[
    (
        "cylinder.rod_diameter",
        Order::Less,
        "cylinder.piston_diameter",
        "the rod must be thinner than the bore (A2 > 0)",
    ),
    (
        "friction.static_friction",
        Order::GreaterOrEqual,
        "friction.coulomb_friction",
        "breakaway friction is at least the sliding friction (Stribeck curve)",
    ),
    (
        "pump.dead_zone_start",
        Order::Less,
        "pump.full_displacement_current",
        "the dead zone ends before full displacement (Fig. 7.2: a = 630 mA < b = 1650 mA)",
    ),
    (
        "pump.full_displacement_current",
        Order::LessOrEqual,
        "pump.max_current",
        "the current driver must be able to command full displacement",
    ),
    (
        "valves.check_valve_cracking_pressure",
        Order::Less,
        "valves.charge_pressure",
        "the check valves must open from the charge line into a line at zero gauge pressure",
    ),
    (
        "valves.relief_pressure",
        Order::Greater,
        "valves.charge_pressure",
        "the relief valves must sit above the charge pressure",
    ),
];

/// Checks the relations between fields of `params`. `written` holds the values read from
/// `origin` (named `prefix.field` with their written text); other fields are named plainly.
fn check_relations(
    params: &PlantParams,
    origin: &str,
    prefix: &str,
    written: &[SourcedValue],
    driver_reaches_full_displacement: bool,
) -> Result<()> {
    let find = |path: &str| {
        SCHEMA
            .iter()
            .find(|f| f.has_path(path))
            .expect("relation fields are in the schema")
    };
    let from_file = |path: &str| written.iter().find(|w| w.field == path);
    let name = |path: &str| {
        if from_file(path).is_some() {
            join(prefix, path)
        } else {
            path.to_owned()
        }
    };
    let shown = |path: &str, x: f64| match from_file(path) {
        Some(w) => w.written.clone(),
        None => format!("{} {}", fmt_num(x), find(path).base_unit()),
    };
    for &(subject, order, other, why) in RELATIONS {
        if !driver_reaches_full_displacement && subject == "pump.full_displacement_current" {
            continue;
        }
        let a = find(subject).get(params).expect("numeric");
        let b = find(other).get(params).expect("numeric");
        if order.holds(a, b) {
            continue;
        }
        // Name the field this file wrote: an override of `other` is what broke the relation.
        let (s, o, order, a, b) = if from_file(subject).is_none() && from_file(other).is_some() {
            (other, subject, order.flipped(), b, a)
        } else {
            (subject, other, order, a, b)
        };
        return Err(EnvError::InvalidValue {
            origin: origin.to_owned(),
            field: name(s),
            value: shown(s, a),
            reason: format!("must be {} `{}` = {}: {why}", order.symbol(), name(o), shown(o, b)),
        });
    }
    let load = &params.load;
    if load.moving_mass_kg() <= 0.0 {
        let field = if from_file("load.added_mass").is_some() {
            "load.added_mass"
        } else {
            "load.platform_mass"
        };
        return Err(EnvError::InvalidValue {
            origin: origin.to_owned(),
            field: name(field),
            value: shown(field, find(field).get(params).expect("numeric")),
            reason: "the total moving mass platform + added must be positive".to_owned(),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_preset_parses_and_lists_a_source_for_every_field() {
        for name in preset_names() {
            let sources = preset_sources(name).unwrap();
            assert_eq!(sources.len(), SCHEMA.len(), "{name}");
            for s in &sources {
                assert!(s.source.len() > 8, "{name}: {} has source {:?}", s.field, s.source);
            }
            validate(&preset(name).unwrap(), name).unwrap();
        }
    }

    #[test]
    fn unknown_preset_lists_the_builtin_ones() {
        let err = preset("testbad").unwrap_err().to_string();
        assert_eq!(err, "unknown preset `testbad` (built in: testbed, ch3, backhoe)");
    }

    #[test]
    fn validate_catches_a_broken_struct() {
        let mut p = preset("testbed").unwrap();
        p.pump.dead_zone_start_ma = 1700.0;
        let err = validate(&p, "code").unwrap_err().to_string();
        assert!(err.contains("pump.dead_zone_start") && err.contains("1700 mA"), "{err}");
        let mut p = preset("testbed").unwrap();
        p.fluid.bulk_modulus_pa = f64::NAN;
        let err = validate(&p, "code").unwrap_err().to_string();
        assert!(err.contains("fluid.bulk_modulus") && err.contains("NaN"), "{err}");
    }
}
