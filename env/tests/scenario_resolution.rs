//! Resolving a user's scenario spec (`Scenario::resolve`): a built-in name or a file, with a
//! preset and a control rate replacing the scenario's own, checked as a file would be.

use std::path::PathBuf;
use valveless_env::EnvError;
use valveless_env::config;
use valveless_env::scenario::{Scenario, ScenarioSource};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("valveless-resolve-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn a_spec_is_a_builtin_name_unless_it_looks_like_or_names_a_file() {
    assert_eq!(
        ScenarioSource::from_spec("randomized"),
        ScenarioSource::Builtin("randomized".into())
    );
    assert_eq!(
        ScenarioSource::from_spec("mine/a.toml"),
        ScenarioSource::File("mine/a.toml".into())
    );
    // A typo of a built-in name is an unknown name listing them, not a missing file.
    let e = Scenario::resolve("randomised", None, None).unwrap_err();
    assert!(matches!(e, EnvError::UnknownName { kind: "scenario", .. }), "{e}");
    assert!(e.to_string().contains("extend-retract, randomized"), "{e}");
    let e = Scenario::resolve("no/such/file.toml", None, None).unwrap_err();
    assert!(
        matches!(&e, EnvError::Io { path, .. } if path == "no/such/file.toml"),
        "{e}"
    );
    // A file without the extension is still read when it exists.
    let dir = scratch("bare");
    let path = dir.join("bare");
    std::fs::write(&path, Scenario::builtin_text("ch3-step").unwrap()).unwrap();
    assert_eq!(
        ScenarioSource::from_spec(path.to_str().unwrap()),
        ScenarioSource::File(path.clone())
    );
    assert_eq!(
        Scenario::resolve(path.to_str().unwrap(), None, None).unwrap().name,
        "ch3-step"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_replaced_preset_or_rate_is_checked_with_the_whole_scenario_and_named_in_the_origin() {
    let plain = Scenario::resolve("extend-retract", None, None).unwrap();
    assert_eq!(plain, Scenario::builtin("extend-retract").unwrap());
    let ch3 = Scenario::resolve("extend-retract", Some("ch3"), None).unwrap();
    assert_eq!(ch3.nominal, config::preset("ch3").unwrap());
    assert!(ch3.origin.ends_with("with preset = \"ch3\""), "{}", ch3.origin);
    // The randomized mass range reaches below ch3's platform: an error of the scenario's field.
    let e = Scenario::resolve("randomized", Some("ch3"), None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("with preset = \"ch3\"") && e.contains("randomize.moving_mass_kg"),
        "{e}"
    );
    let e = Scenario::resolve("randomized", Some("testbad"), None).unwrap_err();
    assert!(matches!(e, EnvError::UnknownName { kind: "preset", .. }), "{e}");
    for (rate, needle) in [
        (0.0, "must be > 0"),
        (f64::NAN, "must be finite"),
        (-5.0, "must be > 0"),
        (1e9, "≤ 10000 Hz"),
    ] {
        let e = Scenario::resolve("randomized", None, Some(rate))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("with control_rate_hz = ") && e.contains("field `control_rate_hz`") && e.contains(needle),
            "{rate}: {e}"
        );
    }
    assert_eq!(
        Scenario::resolve("randomized", None, Some(100.0))
            .unwrap()
            .control_rate_hz,
        100.0
    );
}

#[test]
fn a_preset_replaces_a_preset_file_and_tables_resolve_like_files() {
    let dir = scratch("preset-file");
    std::fs::write(dir.join("rig.toml"), config::preset_text("backhoe").unwrap()).unwrap();
    let text = Scenario::builtin_text("ch3-step")
        .unwrap()
        .replace("preset = \"ch3\"", "preset_file = \"rig.toml\"");
    let path = dir.join("mine.toml");
    std::fs::write(&path, &text).unwrap();
    let spec = path.to_str().unwrap();
    let own = Scenario::resolve(spec, None, None).unwrap();
    assert_eq!(
        own.nominal,
        config::preset("backhoe").unwrap(),
        "its own file, beside it"
    );
    let replaced = Scenario::resolve(spec, Some("ch3"), None).unwrap();
    assert_eq!(replaced.nominal, config::preset("ch3").unwrap());
    let table = ScenarioSource::Table {
        table: Scenario::builtin_text("ch3-step").unwrap().parse().unwrap(),
        origin: "scenario dict".into(),
    };
    let from_table = Scenario::resolve_source(&table, None, Some(200.0)).unwrap();
    assert_eq!(from_table.control_rate_hz, 200.0);
    assert!(from_table.origin.starts_with("scenario dict"), "{}", from_table.origin);
    std::fs::remove_dir_all(&dir).ok();
}
