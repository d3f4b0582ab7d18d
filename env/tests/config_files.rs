//! Preset and scenario files: the built-in data matches the thesis, every malformed file gets an
//! error that names the file, the field and the value, and scenario draws are reproducible.

use std::path::PathBuf;

use valveless_env::EnvError;
use valveless_env::config::{self, FieldKind};
use valveless_env::params::ShuttleModel;
use valveless_env::reference::ReferenceSpec;
use valveless_env::scenario::{Distribution, MassDraw, PlantSource, Scenario};
use valveless_env::task::TaskConfig;
use valveless_env::units::{self, Dimension};

const ORIGIN: &str = "my-rig.toml";

fn testbed_text() -> &'static str {
    config::preset_text("testbed").unwrap()
}

/// The testbed file with the line of `key` (in `section`) replaced by `new_line`.
fn edit(section: &str, key: &str, new_line: &str) -> String {
    let mut in_section = false;
    let mut replaced = false;
    let lines: Vec<String> = testbed_text()
        .lines()
        .map(|line| {
            if line.starts_with('[') {
                in_section = line == format!("[{section}]");
            }
            if in_section && line.starts_with(&format!("{key} =")) {
                replaced = true;
                new_line.to_owned()
            } else {
                line.to_owned()
            }
        })
        .collect();
    assert!(replaced, "no line {section}.{key}");
    lines.join("\n")
}

fn parse_err(text: &str) -> (EnvError, String) {
    let err = config::parse_preset(text, ORIGIN).expect_err("the file is invalid");
    let message = err.to_string();
    (err, message)
}

fn assert_mentions(message: &str, parts: &[&str]) {
    for part in parts {
        assert!(message.contains(part), "`{part}` missing from: {message}");
    }
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs()
}

// ---------------------------------------------------------------------------------------------
// Built-in presets

#[test]
fn every_builtin_preset_loads() {
    assert_eq!(config::preset_names(), ["testbed", "ch3", "backhoe"]);
    for name in config::preset_names() {
        let p = config::preset(name).unwrap();
        config::validate(&p, name).unwrap();
    }
}

#[test]
fn testbed_geometry_and_critical_mass_match_design_2_3() {
    let p = config::preset("testbed").unwrap();
    let c = &p.cylinder;
    assert!(
        close(c.piston_area_m2(), 1.1401e-3, 1e-4),
        "A1 = {}",
        c.piston_area_m2()
    );
    assert!(
        close(c.annulus_area_m2(), 6.3338e-4, 1e-4),
        "A2 = {}",
        c.annulus_area_m2()
    );
    assert!((c.area_ratio() - 0.5556).abs() < 1e-4, "α = {}", c.area_ratio());
    assert!(
        (p.critical_mass_kg() - 53.4).abs() < 0.1,
        "m_c = {}",
        p.critical_mass_kg()
    );
    // Critical mass is total moving mass: about 38 kg added to the 15 kg platform (DESIGN §2.3).
    assert!((p.critical_mass_kg() - p.load.platform_mass_kg - 38.4).abs() < 0.2);
    assert_eq!(p.load.moving_mass_kg(), 15.0);
}

#[test]
fn testbed_values_are_the_thesis_values_in_si() {
    let p = config::preset("testbed").unwrap();
    let psi = units::PA_PER_PSI;
    let cases: [(&str, f64, f64); 14] = [
        ("stroke 20 in (Ch. 5.1)", p.cylinder.stroke_m, 0.508),
        ("charge 150 psi (Ch. 5.1)", p.valves.charge_pressure_pa, 150.0 * psi),
        ("relief 1500 psi (Ch. 5.1)", p.valves.relief_pressure_pa, 1500.0 * psi),
        ("H1-045 (Table 5.1)", p.pump.max_displacement_m3_per_rev, 45e-6),
        ("1000 rpm (§3.5)", p.pump.shaft_speed_rpm, 1000.0),
        ("i_a (Fig. 7.2)", p.pump.dead_zone_start_ma, 630.0),
        ("i_b (Fig. 7.2)", p.pump.full_displacement_current_ma, 1650.0),
        ("β (Table 3.1)", p.fluid.bulk_modulus_pa, 6.89e8),
        ("c_l (Table 3.1)", p.pump.cross_port_leakage_m3_per_s_pa, 9.5e-12),
        (
            "line 1 in × 2.03 m (Table 3.1)",
            p.lines.volume_a_m3,
            std::f64::consts::FRAC_PI_4 * 0.0254 * 0.0254 * 2.03,
        ),
        ("π-filter 200 Hz (§5.1)", p.sensors.pressure_filter_cutoff_hz, 200.0),
        ("cracking 0.3 bar", p.valves.check_valve_cracking_pressure_pa, 0.3e5),
        ("cavitation -0.09 MPa", p.fluid.cavitation_pressure_pa, -0.09e6),
        (
            "3000 psi over 2^16 codes",
            p.sensors.pressure_resolution_pa,
            3000.0 * psi / 65536.0,
        ),
    ];
    for (what, got, want) in cases {
        assert!(close(got, want, 2e-3), "{what}: {got} vs {want}");
    }
    assert_eq!(p.valves.shuttle_model, ShuttleModel::Spool);
    assert_eq!(p.sensors.delay_periods, 0);
    // Pump corner frequency below 1 Hz (§7.1).
    assert!(1.0 / (std::f64::consts::TAU * p.pump.time_constant_s) < 1.0);
}

#[test]
fn ch3_is_table_3_1_with_a_nearly_symmetric_cylinder() {
    let p = config::preset("ch3").unwrap();
    assert_eq!(p.load.moving_mass_kg(), 100.0);
    assert_eq!(p.friction.viscous_friction_n_s_per_m, 200.0);
    assert_eq!(p.cylinder.stroke_m, 1.14);
    assert_eq!(p.cylinder.piston_diameter_m, 3.81e-2);
    assert!(
        p.cylinder.area_ratio() > 0.999,
        "Eq. 3.3 has one area: α = {}",
        p.cylinder.area_ratio()
    );
    assert!(p.critical_mass_kg() < 1.0, "far from the Ch. 4 instability");
    assert_eq!(p.valves.shuttle_model, ShuttleModel::Ideal);
}

#[test]
fn backhoe_has_a_10_hz_pump_and_200_psi_charge_and_says_its_values_are_assumed() {
    let p = config::preset("backhoe").unwrap();
    let corner_hz = 1.0 / (std::f64::consts::TAU * p.pump.time_constant_s);
    assert!((corner_hz - 10.0).abs() < 0.1, "§4.5: {corner_hz} Hz");
    assert!(close(p.valves.charge_pressure_pa, 200.0 * units::PA_PER_PSI, 1e-12));
    let testbed = config::preset("testbed").unwrap();
    assert!(p.cylinder.piston_area_m2() > testbed.cylinder.piston_area_m2());
    assert!(p.load.moving_mass_kg() > p.critical_mass_kg());
    for s in config::preset_sources("backhoe").unwrap() {
        if s.field.starts_with("cylinder.") || s.field.starts_with("load.") {
            assert!(
                s.source.contains("Fig. 4.16 not in the text"),
                "{}: {}",
                s.field,
                s.source
            );
        }
    }
}

#[test]
fn every_value_has_a_source_and_calibrated_ones_say_why() {
    for name in config::preset_names() {
        let sources = config::preset_sources(name).unwrap();
        assert_eq!(sources.len(), config::schema().len(), "{name}: one entry per field");
        for s in &sources {
            assert!(s.source.len() >= 10, "{name}: {} has source {:?}", s.field, s.source);
            if let Some(reason) = s.source.strip_prefix("calibrated:") {
                assert!(reason.trim().len() >= 15, "{name}: {} has no reasoning", s.field);
            }
        }
    }
    let testbed = config::preset_sources("testbed").unwrap();
    let piston = testbed.iter().find(|s| s.field == "cylinder.piston_diameter").unwrap();
    assert_eq!(piston.written, "1.5 in");
    assert_eq!(piston.si_unit, "m");
    assert!(close(piston.si_value.unwrap(), 0.0381, 1e-12));
    assert!(piston.source.starts_with("Ch. 5.1"));
}

#[test]
fn schema_covers_every_field_of_plant_params() {
    // Serialized field names of PlantParams, compared with the schema's (section, param): a field
    // added to params.rs without a preset key fails here.
    let json = serde_json::to_value(config::preset("testbed").unwrap()).unwrap();
    let mut fields: Vec<String> = Vec::new();
    for (section, members) in json.as_object().unwrap() {
        for name in members.as_object().unwrap().keys() {
            fields.push(format!("{section}.{name}"));
        }
    }
    let mut schema: Vec<String> = config::schema()
        .iter()
        .map(|f| format!("{}.{}", f.section, f.param))
        .collect();
    fields.sort();
    schema.sort();
    assert_eq!(fields, schema);
    // Every quantity's base unit is the suffix of its struct field (SI inside, units in names).
    for f in config::schema() {
        if let FieldKind::Quantity(d) = f.kind {
            assert!(units::accepted_units(d).contains(&d.base_unit()), "{}", f.path());
        }
    }
}

#[test]
fn unknown_preset_names_the_builtin_ones() {
    let err = config::preset("workbench").unwrap_err();
    assert!(matches!(err, EnvError::UnknownName { kind: "preset", .. }));
    assert_mentions(&err.to_string(), &["workbench", "testbed, ch3, backhoe"]);
}

// ---------------------------------------------------------------------------------------------
// Malformed preset files

#[test]
fn missing_field_names_file_and_field() {
    let text = edit("cylinder", "stroke", "");
    let (err, msg) = parse_err(&text);
    assert!(matches!(err, EnvError::MissingField { .. }), "{msg}");
    assert_eq!(msg, "my-rig.toml: missing field `cylinder.stroke`");
}

#[test]
fn missing_section_names_it() {
    let text = testbed_text().replace("[lines]", "[lines_removed]");
    let (err, msg) = parse_err(&text);
    assert!(matches!(err, EnvError::UnknownField { .. }), "{msg}");
    assert_mentions(&msg, &["my-rig.toml", "`lines_removed`", "did you mean `lines`?"]);
}

#[test]
fn unknown_field_gets_a_hint() {
    let text = edit(
        "cylinder",
        "stroke",
        r#"stroke_m = { value = 20.0, unit = "in", source = "Ch. 5.1" }"#,
    );
    let (err, msg) = parse_err(&text);
    assert!(matches!(err, EnvError::UnknownField { .. }), "{msg}");
    assert_eq!(
        msg,
        "my-rig.toml: unknown field `cylinder.stroke_m`, did you mean `stroke`?"
    );

    let text = edit(
        "pump",
        "shaft_speed",
        r#"charge_pressure = { value = 150, unit = "psi", source = "Ch. 5.1" }"#,
    );
    let (_, msg) = parse_err(&text);
    assert_mentions(
        &msg,
        &["`pump.charge_pressure`", "did you mean `valves.charge_pressure`"],
    );
}

#[test]
fn unknown_key_inside_the_inline_table_gets_a_hint() {
    let text = edit(
        "cylinder",
        "piston_diameter",
        r#"piston_diameter = { value = 1.5, unti = "in", source = "Ch. 5.1" }"#,
    );
    let (err, msg) = parse_err(&text);
    assert!(matches!(err, EnvError::UnknownField { .. }), "{msg}");
    assert_eq!(
        msg,
        "my-rig.toml: unknown field `cylinder.piston_diameter.unti`, did you mean `unit`?"
    );
}

#[test]
fn wrong_unit_names_the_unit_and_lists_the_accepted_ones() {
    let text = edit(
        "cylinder",
        "piston_diameter",
        r#"piston_diameter = { value = 1.5, unit = "psi", source = "Ch. 5.1" }"#,
    );
    let (err, msg) = parse_err(&text);
    assert!(matches!(err, EnvError::WrongUnit { .. }), "{msg}");
    assert_mentions(
        &msg,
        &[
            "my-rig.toml",
            "`cylinder.piston_diameter`",
            "`psi`",
            "m, mm",
            "in",
            "measures pressure",
        ],
    );
    // A unit that measures nothing at all.
    let text = edit(
        "valves",
        "charge_pressure",
        r#"charge_pressure = { value = 150, unit = "PSI", source = "Ch. 5.1" }"#,
    );
    let (err, msg) = parse_err(&text);
    assert!(matches!(err, EnvError::WrongUnit { .. }), "{msg}");
    assert_mentions(&msg, &["`valves.charge_pressure`", "`PSI`", "psi"]);
}

#[test]
fn negative_mass_is_rejected_with_its_value() {
    let text = edit(
        "load",
        "added_mass",
        r#"added_mass = { value = -5.0, unit = "kg", source = "typo" }"#,
    );
    let (err, msg) = parse_err(&text);
    assert!(matches!(err, EnvError::InvalidValue { .. }), "{msg}");
    assert_eq!(
        msg,
        "my-rig.toml: field `load.added_mass` = -5 kg: must be ≥ 0 kg: a mass cannot be negative"
    );
    // In another unit the stored value is shown too.
    let text = edit(
        "load",
        "platform_mass",
        r#"platform_mass = { value = -2.0, unit = "lb", source = "typo" }"#,
    );
    let (_, msg) = parse_err(&text);
    assert_mentions(&msg, &["`load.platform_mass`", "-2 lb (= -0.90718474 kg)"]);
}

#[test]
fn non_finite_values_are_rejected() {
    for (literal, shown) in [("inf", "inf"), ("-inf", "-inf"), ("nan", "NaN")] {
        let line = format!(r#"bulk_modulus = {{ value = {literal}, unit = "Pa", source = "Table 3.1" }}"#);
        let (err, msg) = parse_err(&edit("fluid", "bulk_modulus", &line));
        assert!(matches!(err, EnvError::InvalidValue { .. }), "{msg}");
        assert_eq!(
            msg,
            format!("my-rig.toml: field `fluid.bulk_modulus` = {shown}: must be finite")
        );
    }
}

#[test]
fn missing_or_empty_source_is_an_error() {
    let text = edit(
        "cylinder",
        "rod_diameter",
        r#"rod_diameter = { value = 1.0, unit = "in" }"#,
    );
    let (err, msg) = parse_err(&text);
    assert!(matches!(err, EnvError::MissingField { .. }), "{msg}");
    assert_eq!(msg, "my-rig.toml: missing field `cylinder.rod_diameter.source`");
    let text = edit(
        "cylinder",
        "rod_diameter",
        r#"rod_diameter = { value = 1.0, unit = "in", source = " " }"#,
    );
    let (_, msg) = parse_err(&text);
    assert_mentions(
        &msg,
        &["`cylinder.rod_diameter.source`", "say where the value comes from"],
    );
}

#[test]
fn a_bare_number_is_not_enough() {
    let (err, msg) = parse_err(&edit("cylinder", "stroke", "stroke = 0.508"));
    assert!(matches!(err, EnvError::InvalidValue { .. }), "{msg}");
    assert_mentions(
        &msg,
        &[
            "`cylinder.stroke` = 0.508",
            "inline table { value = …, unit = \"…\", source = \"…\" }",
        ],
    );
    let (_, msg) = parse_err(&edit(
        "cylinder",
        "stroke",
        r#"stroke = { value = "20", unit = "in", source = "Ch. 5.1" }"#,
    ));
    assert_mentions(&msg, &["`cylinder.stroke`", "expected a number, found a string"]);
}

#[test]
fn rod_not_thinner_than_piston_is_rejected() {
    let text = edit(
        "cylinder",
        "rod_diameter",
        r#"rod_diameter = { value = 2.0, unit = "in", source = "typo" }"#,
    );
    let (err, msg) = parse_err(&text);
    assert!(matches!(err, EnvError::InvalidValue { .. }), "{msg}");
    assert_eq!(
        msg,
        "my-rig.toml: field `cylinder.rod_diameter` = 2 in: must be < `cylinder.piston_diameter` = 1.5 in: \
         the rod must be thinner than the bore (A2 > 0)"
    );
    let equal = edit(
        "cylinder",
        "rod_diameter",
        r#"rod_diameter = { value = 1.5, unit = "in", source = "typo" }"#,
    );
    assert_mentions(&parse_err(&equal).1, &["`cylinder.rod_diameter` = 1.5 in"]);
}

#[test]
fn other_physical_relations_and_ranges_are_checked() {
    let cases = [
        (
            "pump",
            "dead_zone_start",
            r#"dead_zone_start = { value = 1700, unit = "mA", source = "x y z" }"#,
            &[
                "`pump.dead_zone_start` = 1700 mA",
                "`pump.full_displacement_current` = 1650 mA",
            ][..],
        ),
        (
            "pump",
            "max_current",
            r#"max_current = { value = 1.2, unit = "A", source = "x y z" }"#,
            &[
                "`pump.max_current` = 1.2 A",
                "`pump.full_displacement_current` = 1650 mA",
                "command full displacement",
            ],
        ),
        (
            "valves",
            "shuttle_overlap",
            r#"shuttle_overlap = { value = 1.0, unit = "1", source = "x y z" }"#,
            &["`valves.shuttle_overlap` = 1", "in [0, 1)"],
        ),
        (
            "valves",
            "relief_pressure",
            r#"relief_pressure = { value = 100, unit = "psi", source = "x y z" }"#,
            &[
                "`valves.relief_pressure` = 100 psi",
                "> `valves.charge_pressure` = 150 psi",
            ],
        ),
        (
            "friction",
            "static_friction",
            r#"static_friction = { value = 100, unit = "N", source = "x y z" }"#,
            &[
                "`friction.static_friction` = 100 N",
                "`friction.coulomb_friction` = 150 N",
            ],
        ),
        (
            "fluid",
            "bulk_modulus",
            r#"bulk_modulus = { value = 0, unit = "Pa", source = "x y z" }"#,
            &["`fluid.bulk_modulus` = 0 Pa", "> 0 Pa"],
        ),
        (
            "pump",
            "time_constant",
            r#"time_constant = { value = -250, unit = "ms", source = "x y z" }"#,
            &["`pump.time_constant` = -250 ms (= -0.25 s)", "> 0 s"],
        ),
        (
            "fluid",
            "cavitation_pressure",
            r#"cavitation_pressure = { value = -2, unit = "bar", source = "x y z" }"#,
            &["`fluid.cavitation_pressure` = -2 bar", "in [-101325, 0] Pa"],
        ),
        (
            "sensors",
            "delay_periods",
            r#"delay_periods = { value = 0.5, unit = "1", source = "x y z" }"#,
            &["`sensors.delay_periods` = 0.5", "whole number"],
        ),
        (
            "sensors",
            "delay_periods",
            r#"delay_periods = { value = 17, unit = "1", source = "x y z" }"#,
            &["`sensors.delay_periods` = 17", "in [0, 16]", "files' limit"],
        ),
        (
            "valves",
            "shuttle_model",
            r#"shuttle_model = { value = "idael", source = "x y z" }"#,
            &[
                "`valves.shuttle_model` = \"idael\"",
                "ideal, spool",
                "did you mean `ideal`?",
            ],
        ),
    ];
    for (section, key, line, parts) in cases {
        let (err, msg) = parse_err(&edit(section, key, line));
        assert!(matches!(err, EnvError::InvalidValue { .. }), "{msg}");
        assert_mentions(&msg, &["my-rig.toml"]);
        assert_mentions(&msg, parts);
    }
}

#[test]
fn syntax_errors_name_the_file_and_line() {
    let text = testbed_text().replacen("[cylinder]", "[cylinder", 1);
    let (err, msg) = parse_err(&text);
    assert!(matches!(err, EnvError::Syntax { .. }), "{msg}");
    assert!(msg.starts_with("my-rig.toml: not valid TOML: line 10"), "{msg}");
}

#[test]
fn preset_files_load_from_disk() {
    let dir = scratch_dir("preset_files_load_from_disk");
    let path = dir.join("rig.toml");
    std::fs::write(&path, testbed_text()).unwrap();
    assert_eq!(
        config::load_preset_file(&path).unwrap(),
        config::preset("testbed").unwrap()
    );
    let missing = dir.join("absent.toml");
    let msg = config::load_preset_file(&missing).unwrap_err().to_string();
    assert_mentions(&msg, &["absent.toml", "cannot read"]);
}

// ---------------------------------------------------------------------------------------------
// Overrides

fn overrides(text: &str) -> toml::Table {
    text.parse().unwrap()
}

#[test]
fn overrides_change_only_the_given_values() {
    let mut p = config::preset("testbed").unwrap();
    let before = p;
    let table = overrides(
        r#"
        [valves]
        charge_pressure = { value = 200, unit = "psi", source = "§4.5" }
        [load]
        added_mass = { value = 61.2, unit = "kg", source = "Fig. 5.11" }
        "#,
    );
    config::apply_overrides(&mut p, &table, "scenario.toml").unwrap();
    assert!(close(p.valves.charge_pressure_pa, 200.0 * units::PA_PER_PSI, 1e-12));
    assert_eq!(p.load.added_mass_kg, 61.2);
    assert!(close(
        p.critical_mass_kg(),
        before.critical_mass_kg() * 200.0 / 150.0,
        1e-12
    ));
    let mut expected = before;
    expected.valves.charge_pressure_pa = p.valves.charge_pressure_pa;
    expected.load.added_mass_kg = 61.2;
    assert_eq!(p, expected, "nothing else changed");
}

#[test]
fn bad_overrides_are_rejected_and_leave_the_parameters_unchanged() {
    let original = config::preset("testbed").unwrap();
    let cases = [
        (
            r#"[cylnder]"#,
            &["scenario.toml", "`cylnder`", "did you mean `cylinder`?"][..],
        ),
        (
            r#"[pump]
            dead_zone = { value = 600, unit = "mA", source = "x" }"#,
            &["`pump.dead_zone`", "did you mean `dead_zone_start`?"],
        ),
        (
            r#"[cylinder]
            rod_diameter = { value = 40, unit = "mm", source = "x" }"#,
            &[
                "`cylinder.rod_diameter` = 40 mm",
                "`cylinder.piston_diameter` = 0.0381 m",
            ],
        ),
        // A valid first value followed by a broken one: neither is applied.
        (
            r#"[load]
            added_mass = { value = 20.4, unit = "kg", source = "x" }
            platform_mass = { value = -1, unit = "kg", source = "x" }"#,
            &["`load.platform_mass` = -1 kg"],
        ),
        // The override breaks a relation with a preset value: the override is named.
        (
            r#"[pump]
            max_current = { value = 1000, unit = "mA", source = "x" }"#,
            &[
                "`pump.max_current` = 1000 mA",
                "≥ `pump.full_displacement_current` = 1650 mA",
            ],
        ),
    ];
    for (text, parts) in cases {
        let mut p = original;
        let msg = config::apply_overrides(&mut p, &overrides(text), "scenario.toml")
            .unwrap_err()
            .to_string();
        assert_mentions(&msg, parts);
        assert_eq!(p, original, "{text}");
    }
}

// ---------------------------------------------------------------------------------------------
// Scenarios

fn scenario_err(text: &str) -> String {
    Scenario::from_toml_str(text, "my-scenario.toml")
        .expect_err("the scenario is invalid")
        .to_string()
}

const MINIMAL: &str = r#"
name = "minimal"
description = "hold"
thesis = "none"
preset = "testbed"
control_rate_hz = 50.0
duration_s = 2.0
initial_position_m = 0.2
[reference]
kind = "hold"
position_m = 0.2
"#;

#[test]
fn builtin_scenarios_load_and_describe_themselves() {
    for name in Scenario::builtin_names() {
        let s = Scenario::builtin(name).unwrap();
        assert_eq!(s.name, *name);
        assert!(!s.description.is_empty() && !s.thesis.is_empty());
        // The Ch. 3 simulation ran the `ch3` preset at 100 Hz (§3.4); the rig 50 Hz (§7.2).
        let (preset, rate) = if name.starts_with("ch3") {
            ("ch3", 100.0)
        } else {
            ("testbed", 50.0)
        };
        assert_eq!(s.plant, PlantSource::Preset(preset.to_owned()), "{name}");
        assert_eq!(s.control_rate_hz, rate, "{name}");
    }
}

#[test]
fn extend_retract_is_the_nominal_testbed() {
    let s = Scenario::builtin("extend-retract").unwrap();
    let e = s.sample(7).unwrap();
    assert_eq!(e.params, config::preset("testbed").unwrap());
    assert_eq!(e.params, e.nominal);
    assert_eq!((e.initial_position_m, e.duration_s, e.period_count()), (0.1, 10.0, 500));
    let ReferenceSpec::Steps {
        initial_m,
        set_points,
        shaping,
    } = &e.reference
    else {
        panic!("steps")
    };
    assert_eq!(*initial_m, 0.1);
    assert_eq!(
        set_points.iter().map(|p| (p.time_s, p.position_m)).collect::<Vec<_>>(),
        [(0.5, 0.4), (5.0, 0.1)]
    );
    let shaping = shaping.unwrap();
    assert_eq!((shaping.natural_frequency_rad_per_s, shaping.damping_ratio), (8.0, 1.0));
}

#[test]
fn motor_speed_step_follows_fig_7_12() {
    let s = Scenario::builtin("motor-speed-step").unwrap();
    assert_eq!(s.nominal.load.added_mass_kg, 142.8);
    assert_eq!(
        s.nominal.pump.shaft_speed_rpm, 800.0,
        "controllers know the speed before the step"
    );
    let e = s.sample(3).unwrap();
    assert_eq!(e.duration_s, 80.0);
    assert_eq!(e.shaft_speed_at(0.0), 800.0);
    assert_eq!(e.shaft_speed_at(39.98), 800.0);
    assert_eq!(e.shaft_speed_at(40.0), 1200.0);
    assert_eq!(e.external_force_at(10.0), 0.0);
    let ReferenceSpec::TwoSine {
        first_frequency_hz,
        second_frequency_hz,
        ..
    } = e.reference
    else {
        panic!()
    };
    assert!(close(first_frequency_hz, 1.0 / (4.0 * std::f64::consts::PI), 1e-15));
    assert!(close(second_frequency_hz, 3.0 / (4.0 * std::f64::consts::PI), 1e-15));
}

#[test]
fn same_seed_gives_the_same_episode_and_another_seed_does_not() {
    let s = Scenario::builtin("randomized").unwrap();
    let a = s.sample(42).unwrap();
    assert_eq!(a, s.sample(42).unwrap());
    assert_eq!(
        a,
        Scenario::builtin("randomized").unwrap().sample(42).unwrap(),
        "a fresh parse too"
    );
    let b = s.sample(43).unwrap();
    assert_ne!(a, b);
    assert_ne!(a.params.load, b.params.load);
    assert_ne!(a.noise_seed, b.noise_seed);
    assert_eq!(a.nominal, b.nominal, "the prior is not drawn");
}

#[test]
fn draws_are_pinned_across_platforms_and_versions() {
    // Bit patterns of seed 42 of the built-in `randomized` scenario. They change only if the RNG,
    // the draw order or the mapping of the module doc changes; regenerate by printing
    // `Scenario::builtin("randomized")?.sample(42)?` and review why they moved.
    let e = Scenario::builtin("randomized").unwrap().sample(42).unwrap();
    let got = [
        e.noise_seed,
        e.params.load.added_mass_kg.to_bits(),
        e.params.fluid.bulk_modulus_pa.to_bits(),
        e.shaft_speed_steps[0].speed_rpm.to_bits(),
    ];
    assert_eq!(got, PINNED_SEED_42, "{e:#?}");
}

const PINNED_SEED_42: [u64; 4] = [
    10580897095847554459,
    4632350171419614540,
    4735239155952857467,
    4651612574602978088,
];

#[test]
fn drawn_values_stay_in_their_ranges_and_cover_them() {
    let s = Scenario::builtin("randomized").unwrap();
    let nominal = s.nominal;
    let mut delays = [0usize; 2];
    let mut mass = (f64::INFINITY, f64::NEG_INFINITY);
    for seed in 0..400 {
        let e = s.sample(seed).unwrap();
        let p = &e.params;
        let m = p.load.moving_mass_kg();
        assert!((15.0..=157.8).contains(&m), "seed {seed}: {m} kg");
        mass = (mass.0.min(m), mass.1.max(m));
        assert!((800.0..=1200.0).contains(&p.pump.shaft_speed_rpm));
        let k = p.fluid.bulk_modulus_pa / nominal.fluid.bulk_modulus_pa;
        assert!((0.5 - 1e-12..=1.0 + 1e-12).contains(&k), "β × {k}");
        let f = p.friction.coulomb_friction_n / nominal.friction.coulomb_friction_n;
        assert!((0.7 - 1e-12..=1.3 + 1e-12).contains(&f));
        assert!(
            close(
                p.friction.static_friction_n / nominal.friction.static_friction_n,
                f,
                1e-12
            ),
            "one factor"
        );
        assert!((0.15..=0.35).contains(&p.pump.time_constant_s));
        let d = p.pump.dead_zone_start_ma / nominal.pump.dead_zone_start_ma;
        assert!((0.9 - 1e-12..=1.1 + 1e-12).contains(&d));
        assert!(close(
            p.pump.full_displacement_current_ma / nominal.pump.full_displacement_current_ma,
            d,
            1e-12
        ));
        assert!((1e4..=4e4).contains(&p.sensors.pressure_noise_pa));
        assert!((0.0..=2e-5).contains(&p.sensors.position_noise_m));
        delays[p.sensors.delay_periods as usize] += 1;
        assert_eq!(e.shaft_speed_steps.len(), 1);
        assert_eq!(e.shaft_speed_steps[0].time_s, 20.0);
        assert!((800.0..=1200.0).contains(&e.shaft_speed_steps[0].speed_rpm));
        // Unrandomized fields keep the nominal value.
        assert_eq!(p.cylinder, nominal.cylinder);
        assert_eq!(p.valves, nominal.valves);
    }
    assert!(
        delays[0] > 150 && delays[1] > 150,
        "both delays drawn about equally: {delays:?}"
    );
    assert!(mass.0 < 25.0 && mass.1 > 147.0, "the mass range is covered: {mass:?}");
}

#[test]
fn randomized_scenario_draws_the_total_mass() {
    let s = Scenario::builtin("randomized").unwrap();
    assert_eq!(
        s.randomize.load_mass,
        Some(MassDraw::Total(Distribution::Uniform { low: 15.0, high: 157.8 }))
    );
    assert_eq!(
        s.randomize.delay_periods,
        Some(Distribution::Uniform { low: 0.0, high: 1.0 })
    );
}

#[test]
fn choice_and_fixed_distributions_and_force_pulses() {
    let text = format!(
        "{MINIMAL}\n[randomize]\nadded_mass_kg = {{ choice = [20.4, 61.2] }}\ndelay_periods = 2\n\
         [[force_pulses]]\nstart_s = {{ uniform = [0.5, 1.0] }}\nduration_s = 0.1\nforce_n = -300.0\n"
    );
    let s = Scenario::from_toml_str(&text, "my-scenario.toml").unwrap();
    for seed in 0..50 {
        let e = s.sample(seed).unwrap();
        assert!([20.4, 61.2].contains(&e.params.load.added_mass_kg));
        assert_eq!(e.params.sensors.delay_periods, 2);
        let pulse = e.force_pulses[0];
        assert!((0.5..=1.0).contains(&pulse.start_s));
        assert_eq!(e.external_force_at(pulse.start_s + 0.05), -300.0);
        assert_eq!(e.external_force_at(pulse.start_s + 0.1), 0.0);
    }
}

#[test]
fn scenario_overrides_change_the_nominal_and_name_their_path_in_errors() {
    let text = format!(
        "{MINIMAL}\n[overrides.valves]\ncharge_pressure = {{ value = 200, unit = \"psi\", source = \"§4.5\" }}\n"
    );
    let s = Scenario::from_toml_str(&text, "my-scenario.toml").unwrap();
    assert!(close(
        s.nominal.valves.charge_pressure_pa,
        200.0 * units::PA_PER_PSI,
        1e-12
    ));
    assert_eq!(s.sample(1).unwrap().params, s.nominal);
    let text = format!("{MINIMAL}\n[overrides.load]\nadded_mass = {{ value = -1, unit = \"kg\", source = \"x\" }}\n");
    assert_mentions(
        &scenario_err(&text),
        &["my-scenario.toml", "`overrides.load.added_mass` = -1 kg"],
    );
}

#[test]
fn malformed_scenarios_name_the_file_and_field() {
    let replace = |from: &str, to: &str| {
        assert!(MINIMAL.contains(from), "{from}");
        MINIMAL.replace(from, to)
    };
    let with = |extra: &str| format!("{MINIMAL}\n{extra}\n");
    let cases: Vec<(String, Vec<&str>)> = vec![
        (replace("name = \"minimal\"\n", ""), vec!["missing field `name`"]),
        (
            replace("duration_s = 2.0", "duration = 2.0"),
            vec!["unknown field `duration`", "did you mean `duration_s`?"],
        ),
        (
            replace("kind = \"hold\"", "kind = \"hould\""),
            vec![
                "`reference.kind` = \"hould\"",
                "hold, steps, two-sine, sweep",
                "did you mean `hold`?",
            ],
        ),
        (replace("kind = \"hold\"\n", ""), vec!["missing field `reference.kind`"]),
        (replace("\nposition_m = 0.2", "\nposition = 0.2"), vec!["reference"]),
        (
            replace("\nposition_m = 0.2", "\nposition_m = nan"),
            vec!["`reference.position_m` = NaN", "finite"],
        ),
        (
            replace("\nposition_m = 0.2", "\nposition_m = 0.9"),
            vec!["`reference.position_m` = 0.9", "[0, 0.508] m"],
        ),
        (
            replace(
                "kind = \"hold\"\nposition_m = 0.2",
                "kind = \"steps\"\ninitial_m = 0.1\nset_points = [{ time_s = 1.0 }]",
            ),
            vec!["missing field `reference.set_points[0].position_m`"],
        ),
        (
            replace("duration_s = 2.0", "duration_s = inf"),
            vec!["`duration_s` = inf", "finite"],
        ),
        (
            replace("control_rate_hz = 50.0", "control_rate_hz = 0"),
            vec!["`control_rate_hz` = 0", "> 0"],
        ),
        (
            replace(
                "initial_position_m = 0.2",
                "initial_position_m = { uniform = [0.3, 0.1] }",
            ),
            vec!["`initial_position_m.uniform`", "low > high"],
        ),
        (
            replace(
                "initial_position_m = 0.2",
                "initial_position_m = { unifrom = [0.1, 0.3] }",
            ),
            vec!["`initial_position_m.unifrom`", "did you mean `uniform`?"],
        ),
        (
            replace("preset = \"testbed\"", "preset = \"tesbed\""),
            vec!["`preset` = \"tesbed\"", "testbed, ch3, backhoe"],
        ),
        (
            with("[randomize]\nadded_mass_kg = { uniform = [-10.0, 20.0] }"),
            vec!["`randomize.added_mass_kg` = -10", "a mass cannot be negative"],
        ),
        (
            with("[randomize]\nmoving_mass_kg = { uniform = [10.0, 20.0] }"),
            vec!["`randomize.moving_mass_kg` = 10", "15 kg platform"],
        ),
        (
            with("[randomize]\nmoving_mass_kg = 20.0\nadded_mass_kg = 5.0"),
            vec!["`randomize.moving_mass_kg`", "not both"],
        ),
        (
            with("[randomize]\ndelay_periods = { choice = [0, 1.5] }"),
            vec!["`randomize.delay_periods` = 1.5", "whole number"],
        ),
        (
            with("[randomize]\nbulk_modulus_scale = { uniform = [0.0, 1.0] }"),
            vec!["`randomize.bulk_modulus_scale` = 0"],
        ),
        (
            with("[randomize]\nfriction_scale = { choice = [] }"),
            vec!["`randomize.friction_scale.choice`", "at least one"],
        ),
        (
            with("[randomize]\nfriction = 1.0"),
            vec!["`randomize.friction`", "did you mean `friction_scale`?"],
        ),
        (
            with(
                "[[shaft_speed_steps]]\ntime_s = 1.0\nspeed_rpm = 1200.0\n[[shaft_speed_steps]]\ntime_s = 0.5\nspeed_rpm = 800.0",
            ),
            vec!["`shaft_speed_steps[1].time_s` = 0.5", "increasing time order"],
        ),
        (
            with("[[shaft_speed_steps]]\ntime_s = 9.0\nspeed_rpm = 1200.0"),
            vec!["`shaft_speed_steps[0].time_s` = 9", "duration_s = 2"],
        ),
        (
            with("[[force_pulses]]\nstart_s = 1.0\nforce_n = 10.0"),
            vec!["missing field `force_pulses[0].duration_s`"],
        ),
    ];
    for (text, parts) in cases {
        let msg = scenario_err(&text);
        assert_mentions(&msg, &["my-scenario.toml"]);
        assert_mentions(&msg, &parts);
    }
}

#[test]
fn a_scenario_can_use_a_preset_file_next_to_it() {
    let dir = scratch_dir("a_scenario_can_use_a_preset_file_next_to_it");
    std::fs::write(dir.join("rig.toml"), config::preset_text("ch3").unwrap()).unwrap();
    let text = MINIMAL.replace("preset = \"testbed\"", "preset_file = \"rig.toml\"");
    let path = dir.join("scenario.toml");
    std::fs::write(&path, &text).unwrap();
    let s = Scenario::from_file(&path).unwrap();
    assert_eq!(s.nominal, config::preset("ch3").unwrap());
    assert_eq!(s.plant, PlantSource::File(dir.join("rig.toml")));
    // A broken preset file is reported with its own path.
    std::fs::write(dir.join("rig.toml"), "[cylinder]\n").unwrap();
    let msg = Scenario::from_file(&path).unwrap_err().to_string();
    assert_mentions(&msg, &["rig.toml", "missing field `cylinder.piston_diameter`"]);
}

// ---------------------------------------------------------------------------------------------
// Units

#[test]
fn unit_conversions_of_the_thesis_quantities() {
    assert_eq!(units::to_si(Dimension::Pressure, 1.0, "psi"), Some(6894.757293168));
    assert_eq!(units::to_si(Dimension::Pressure, 1.0, "bar"), Some(1e5));
    assert!(close(
        units::to_si(Dimension::Length, 1.0, "in").unwrap(),
        0.0254,
        1e-15
    ));
    assert!(close(
        units::to_si(Dimension::DisplacementPerRev, 45.0, "cm3/rev").unwrap(),
        4.5e-5,
        1e-15
    ));
    assert_eq!(units::to_si(Dimension::Current, 1.8, "A"), Some(1800.0));
    assert_eq!(units::to_si(Dimension::Length, 1.0, "psi"), None);
    assert!(
        units::accepted_units(Dimension::Conductance).contains(&"m3/(Pa*s)"),
        "Table 3.1's spelling"
    );
}

/// A fresh directory under the system temp dir (tests never write into the source tree).
fn scratch_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("valveless-config-files-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn episode_sizes_derived_from_rate_and_duration_are_bounded_with_an_error() {
    // Sizes come from arguments (a Python keyword, a file): a rate or duration that would make
    // the reference samples too many is refused, naming the field, before anything is built.
    let text = Scenario::builtin_text("randomized").unwrap();
    let fast = text.replace("control_rate_hz = 50.0", "control_rate_hz = 1e9");
    let e = Scenario::from_toml_str(&fast, "fast.toml").unwrap_err().to_string();
    assert!(
        e.contains("fast.toml") && e.contains("control_rate_hz") && e.contains("10000 Hz"),
        "{e}"
    );
    let long = text.replace("duration_s = 40.0", "duration_s = 1e6");
    let e = Scenario::from_toml_str(&long, "long.toml").unwrap_err().to_string();
    assert!(e.contains("duration_s") && e.contains("periods"), "{e}");
    let delayed = text.replace(
        "delay_periods = { uniform = [0, 1] }",
        "delay_periods = { uniform = [0, 100] }",
    );
    let e = Scenario::from_toml_str(&delayed, "delayed.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("delay_periods") && e.contains("16"), "{e}");
    let config = TaskConfig {
        preview_steps: 1_000_000_000,
        ..TaskConfig::default()
    };
    let e = config.validate().unwrap_err().to_string();
    assert!(e.contains("preview_steps") && e.contains("1000"), "{e}");
}
