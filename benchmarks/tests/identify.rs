//! `valveless identify` on simulated rigs whose parameters it is not told: the `identify-excitation`
//! scenario run under `pd` on a plant drawn away from the testbed preset, recorded as a
//! `show --csv` trace, identified from the trace alone and compared with the drawn truth
//! (targets: mass within 5%, β scale within 15%, pump time constant within 15%, friction
//! within 25%, delay exact). The same loop over the bus is `identify_over_udp.rs`.

mod drawn_rig;

use valveless_bench::export::EpisodeTable;
use valveless_bench::identify::recording::Recording;
use valveless_bench::identify::{self, Identification, preset_file};
use valveless_env::config;
use valveless_env::params::PlantParams;
use valveless_env::scenario::Scenario;

/// The built-in excitation with the rig's parameters drawn per seed (the plant's truth).
fn excitation_on(randomize: &str) -> Scenario {
    let text = Scenario::builtin_text("identify-excitation").unwrap().to_owned() + randomize;
    Scenario::from_toml_str(&text, "drawn rig").unwrap()
}

/// The run of `pd` on the rig of `seed`, as a `show --csv` trace, and the rig's true parameters.
fn record(scenario: &Scenario, seed: u64) -> (String, PlantParams) {
    let episode = scenario.sample(seed).unwrap();
    let truth = episode.params;
    let mut pd = valveless_controllers::make("pd", &episode.nominal, &serde_json::Value::Null).unwrap();
    let table = EpisodeTable::record("rig", "none", "pd", episode, pd.as_mut());
    (table.to_csv(), truth)
}

fn value(id: &Identification, name: &str) -> f64 {
    id.values.iter().find(|v| v.name == name).unwrap().value
}

/// Relative error of `name` against `truth`.
fn off(id: &Identification, name: &str, truth: f64) -> f64 {
    (value(id, name) - truth).abs() / truth
}

#[test]
fn a_drawn_rig_is_recovered_from_its_trace_within_the_targets() {
    let scenario = excitation_on(drawn_rig::RANDOMIZE);
    let testbed = config::preset("testbed").unwrap();
    let seed = 7;
    let (csv, truth) = record(&scenario, seed);
    let recording = Recording::from_trace_csv(&csv, "rig.csv").unwrap();
    let id = identify::identify(&recording, &testbed, "testbed").unwrap();
    let nominal = &testbed;
    let mass = off(&id, "moving_mass_kg", truth.load.moving_mass_kg());
    let beta = off(
        &id,
        "bulk_modulus_scale",
        truth.fluid.bulk_modulus_pa / nominal.fluid.bulk_modulus_pa,
    );
    let tau = off(&id, "pump_time_constant_s", truth.pump.time_constant_s);
    let friction = off(
        &id,
        "friction_scale",
        truth.friction.coulomb_friction_n / nominal.friction.coulomb_friction_n,
    );
    let report = id.report(&testbed);
    assert!(mass < 0.05, "seed {seed}: mass off by {mass:.3}\n{report}");
    assert!(beta < 0.15, "seed {seed}: β scale off by {beta:.3}\n{report}");
    assert!(tau < 0.15, "seed {seed}: τ_p off by {tau:.3}\n{report}");
    assert!(friction < 0.25, "seed {seed}: friction off by {friction:.3}\n{report}");
    assert_eq!(
        value(&id, "delay_periods"),
        f64::from(truth.sensors.delay_periods),
        "seed {seed}\n{report}"
    );
    // The identified plant replays the record far better than the preset does.
    assert!(id.fit.rms_position_m < 0.2 * id.fit.preset_rms_position_m, "{report}");

    // The fit plot shows the record beside both replays.
    let dir = std::env::temp_dir().join(format!("valveless-identify-plot-{}", std::process::id()));
    let svg = identify::fit_plot::write_fit_svg(&id, &dir, "rig").unwrap();
    let drawn = std::fs::read_to_string(&svg).unwrap();
    for label in [
        "position [mm]",
        "p_a [MPa]",
        "p_b [MPa]",
        "record",
        "identified",
        "preset",
    ] {
        assert!(drawn.contains(label), "{label} not in {}", svg.display());
    }
    std::fs::remove_dir_all(&dir).unwrap();

    // The preset file loads and holds the identified plant.
    let text = preset_file::preset_text(&id, config::preset_text("testbed").unwrap(), "testbed").unwrap();
    let written = config::parse_preset(&text, "rig.toml").unwrap();
    assert_eq!(written, id.params);
    let (_, sources) = config::parse_preset_with_sources(&text, "rig.toml").unwrap();
    let tau_source = sources.iter().find(|s| s.field == "pump.time_constant").unwrap();
    assert!(
        tau_source.source.starts_with("identified from rig.csv") && tau_source.source.contains(" ± "),
        "{}",
        tau_source.source
    );
}

#[test]
fn a_run_without_motion_cannot_identify_mass_and_friction_and_says_so() {
    // The rod held at one place: no sliding samples for the force balance.
    let text = r#"
name = "still"
description = "hold"
thesis = "none"
preset = "testbed"
control_rate_hz = 50.0
duration_s = 12.0
initial_position_m = 0.2
[reference]
kind = "hold"
position_m = 0.2
"#;
    let scenario = Scenario::from_toml_str(text, "still.toml").unwrap();
    let (csv, _) = record(&scenario, 1);
    let recording = Recording::from_trace_csv(&csv, "still.csv").unwrap();
    let e = identify::identify(&recording, &config::preset("testbed").unwrap(), "testbed")
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("still.csv: ")
            && e.contains("sliding samples")
            && e.contains("mass and friction cannot be identified"),
        "{e}"
    );
}

#[test]
fn a_suite_runs_on_a_preset_file_with_each_scenarios_overrides_and_records_its_checksum() {
    let dir = std::env::temp_dir().join(format!("valveless-bench-preset-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("my-rig.toml");
    let text = config::preset_text("testbed")
        .unwrap()
        .replace("time_constant = { value = 0.25,", "time_constant = { value = 0.3,");
    std::fs::write(&path, &text).unwrap();
    let mut suite = valveless_bench::suite::Suite::load("thesis-v1").unwrap();
    let own = suite.clone();
    suite.on_preset_file(&path).unwrap();
    let file = config::parse_preset(&text, "my-rig.toml").unwrap();
    for (s, before) in suite.scenarios.iter().zip(&own.scenarios) {
        let mut expected = file;
        config::apply_overrides(&mut expected, &s.scenario.overrides, "overrides").unwrap();
        assert_eq!(s.scenario.nominal, expected, "{}", s.name);
        assert_eq!(s.scenario.nominal.pump.time_constant_s, 0.3, "{}", s.name);
        // The scenario's own overrides (e.g. step-143kg's added mass) still apply.
        assert_eq!(s.scenario.nominal.load, before.scenario.nominal.load, "{}", s.name);
    }
    suite.scenarios.truncate(2);
    let results = valveless_bench::bench::run_suite(&suite, &["p".to_owned()], &[1], &|_, _| {});
    let checksum = format!("{:016x}", valveless_bench::suite::fnv1a_64(text.as_bytes()));
    for (_, preset) in &results.presets {
        assert!(
            preset.ends_with(&format!("my-rig.toml (fnv1a-64 {checksum})")),
            "{preset}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
