//! The identified preset as a file of the preset format (`valveless_env::config`): the base
//! preset's entries as written, except the identified fields, whose `source` says where each
//! value came from, its uncertainty and the fit's errors. The text is parsed back as a preset
//! before it is returned, so a file that would not load is never written.

use super::{Identification, IdentifiedValue};
use crate::error::{BenchError, Result};
use valveless_env::config;

/// The preset fields each identified value fills, with the value in the field's stored unit.
fn fields(id: &Identification) -> Vec<(&'static str, f64, &'static str)> {
    let p = &id.params;
    let mut out = vec![
        ("load.platform_mass", p.load.platform_mass_kg, "moving_mass_kg"),
        ("load.added_mass", p.load.added_mass_kg, "moving_mass_kg"),
        ("fluid.bulk_modulus", p.fluid.bulk_modulus_pa, "bulk_modulus_scale"),
        (
            "friction.static_friction",
            p.friction.static_friction_n,
            "static_friction_n",
        ),
        (
            "friction.coulomb_friction",
            p.friction.coulomb_friction_n,
            "coulomb_friction_n",
        ),
        (
            "friction.viscous_friction",
            p.friction.viscous_friction_n_s_per_m,
            "viscous_friction_n_s_per_m",
        ),
        (
            "friction.stribeck_velocity",
            p.friction.stribeck_velocity_m_per_s,
            "stribeck_velocity_m_per_s",
        ),
        ("pump.time_constant", p.pump.time_constant_s, "pump_time_constant_s"),
        ("pump.dead_zone_start", p.pump.dead_zone_start_ma, "dead_zone_scale"),
        (
            "pump.full_displacement_current",
            p.pump.full_displacement_current_ma,
            "dead_zone_scale",
        ),
        (
            "pump.cross_port_leakage",
            p.pump.cross_port_leakage_m3_per_s_pa,
            "leakage_scale",
        ),
        (
            "sensors.delay_periods",
            f64::from(p.sensors.delay_periods),
            "delay_periods",
        ),
    ];
    if p.pump.max_current_ma != p.pump.full_displacement_current_ma {
        return out;
    }
    out.push(("pump.max_current", p.pump.max_current_ma, "dead_zone_scale"));
    out
}

/// A number as a TOML literal that reads back to the same `f64` (exponent form for the
/// conductances' 1e-12).
fn literal(x: f64) -> String {
    if x != 0.0 && !(1e-4..1e9).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        toml::Value::Float(x).to_string()
    }
}

/// The source of one identified field.
fn source(id: &Identification, v: &IdentifiedValue, field: &str) -> String {
    let f = &id.fit;
    let fit = format!(
        "fit RMS {:.3} mm, p_a {:.3} bar, p_b {:.3} bar",
        f.rms_position_m * 1e3,
        f.rms_pressure_a_pa * 1e-5,
        f.rms_pressure_b_pa * 1e-5
    );
    let how = match v.method {
        "force balance" => "the force balance of Eq. 4.1 by least squares (§2.4)",
        "replay" => "simulation-error fit of the replayed commands",
        _ => "force balance of Eq. 4.1 (§2.4), refined by the simulation-error fit",
    };
    let value = if v.name == "delay_periods" {
        format!(
            "{} periods (the best of 0…{} in the fit)",
            v.value,
            id.fit.cost_by_delay.len() - 1
        )
    } else {
        format!(
            "{} = {} ± {} {} (1σ)",
            v.name,
            super::fmt(v.value),
            super::fmt(v.uncertainty),
            v.unit
        )
    };
    let note = match field {
        "pump.max_current" => "; raised to the full-displacement current (the file needs i_b ≤ i_max)",
        "load.platform_mass" | "load.added_mass" => "; platform + added mass is the moving mass",
        _ => "",
    };
    format!(
        "identified from {} by valveless identify ({how}): {value}; {fit}{note}",
        id.origin
    )
}

/// The preset file of `id`, starting from the base preset's text `base_text` (named
/// `base_origin` in messages and in the description).
pub fn preset_text(id: &Identification, base_text: &str, base_origin: &str) -> Result<String> {
    let mut doc = config::parse_toml_document(base_text, base_origin)?;
    let description = format!(
        "{} identified from {} (valveless identify on preset `{}`)",
        doc.get("description").and_then(|d| d.as_str()).unwrap_or("A rig"),
        id.origin,
        id.preset
    );
    doc.insert("description".into(), toml::Value::String(description));
    let schema = config::schema();
    let base_platform_mass = config::parse_preset(base_text, base_origin)?.load.platform_mass_kg;
    for (path, value, name) in fields(id) {
        let Some(v) = id.values.iter().find(|v| v.name == name && v.identified) else {
            continue;
        };
        if path == "load.platform_mass" && value == base_platform_mass {
            continue;
        }
        let info = schema
            .iter()
            .find(|f| f.has_path(path))
            .ok_or_else(|| BenchError::Identify {
                origin: base_origin.to_owned(),
                reason: format!("no preset field {path}"),
            })?;
        let mut entry = toml::Table::new();
        entry.insert(
            "value".into(),
            if info.base_unit() == "1" && path == "sensors.delay_periods" {
                toml::Value::Integer(value as i64)
            } else {
                toml::Value::Float(value)
            },
        );
        entry.insert("unit".into(), toml::Value::String(info.base_unit().to_owned()));
        entry.insert("source".into(), toml::Value::String(source(id, v, path)));
        if let Some(section) = doc.get_mut(info.section).and_then(|s| s.as_table_mut()) {
            section.insert(info.name.into(), toml::Value::Table(entry));
        }
    }
    let text = render(&doc, id);
    config::parse_preset(&text, "the identified preset").map_err(|e| BenchError::Identify {
        origin: id.origin.clone(),
        reason: format!("the identified preset does not check: {e}"),
    })?;
    Ok(text)
}

/// The document in the preset files' layout: the sections and fields in the schema's order,
/// one inline table `{ value, unit, source }` per field.
fn render(doc: &toml::Table, id: &Identification) -> String {
    let mut out = format!(
        "# Identified by `valveless identify` from {} on preset `{}` (docs/identification.md).\n\
         # Every identified value's source gives its 1σ uncertainty and the fit's errors; the other\n\
         # values are the preset's as it wrote them.\n",
        id.origin, id.preset
    );
    if let Some(d) = doc.get("description") {
        out.push_str(&format!("description = {d}\n"));
    }
    let mut section = "";
    for info in config::schema() {
        if info.section != section {
            section = info.section;
            out.push_str(&format!("\n[{section}]\n"));
        }
        let Some(entry) = doc
            .get(info.section)
            .and_then(|s| s.get(info.name))
            .and_then(|e| e.as_table())
        else {
            continue;
        };
        let parts: Vec<String> = ["value", "unit", "source"]
            .iter()
            .filter_map(|k| entry.get(*k).map(|v| format!("{k} = {}", value_literal(v))))
            .collect();
        out.push_str(&format!("{} = {{ {} }}\n", info.name, parts.join(", ")));
    }
    out
}

fn value_literal(v: &toml::Value) -> String {
    match v {
        toml::Value::Float(x) => literal(*x),
        other => other.to_string(),
    }
}
