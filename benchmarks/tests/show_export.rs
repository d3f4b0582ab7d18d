//! `valveless show --csv/--json` as a user meets it: the real binary writes an episode's trace,
//! and the files hold the benchmark's own run of that episode, value for value.

use std::path::{Path, PathBuf};
use std::process::Command;
use valveless_bench::bench::run_scenario;
use valveless_bench::export::EpisodeTable;
use valveless_env::scenario::Scenario;

const CONTROLLER: &str = "adaptive+vl";
const SEED: u64 = 3;

/// A 3 s step scenario file (150 periods) in this test's own directory.
fn short_scenario(dir: &Path) -> PathBuf {
    let path = dir.join("short-step.toml");
    std::fs::write(
        &path,
        r#"name = "short-step"
description = "Shaped step 0.1 → 0.2 m at 0.5 s with 60 kg added, 3 s"
thesis = "none: a short episode for the export test"
preset = "testbed"
control_rate_hz = 50.0
duration_s = 3.0
initial_position_m = 0.1
[overrides.load]
added_mass = { value = 60.0, unit = "kg", source = "test" }
[reference]
kind = "steps"
initial_m = 0.1
set_points = [{ time_s = 0.5, position_m = 0.2 }]
shaping = { natural_frequency_rad_per_s = 4.0, damping_ratio = 1.0 }
"#,
    )
    .unwrap();
    path
}

fn test_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("show_export-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn valveless(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_valveless"))
        .args(args)
        .output()
        .unwrap()
}

/// Header and rows of a CSV file of numbers.
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(str::to_owned).collect();
    let rows = lines
        .map(|line| line.split(',').map(|v| v.parse::<f64>().unwrap()).collect())
        .collect();
    (header, rows)
}

/// The `data` records of a JSON trace, each value read from its text by Rust's correctly rounded
/// parser (serde_json's own may miss the last bit) and `null` as NaN. The records hold only names
/// and numbers, so they split at their punctuation.
fn json_records(text: &str) -> Vec<Vec<(String, f64)>> {
    let start = text.find("\"data\":[{").unwrap() + "\"data\":[{".len();
    let end = start + text[start..].find("}]").unwrap();
    (text[start..end].split("},{"))
        .map(|record| {
            (record.split(",\""))
                .map(|entry| {
                    let (name, value) = entry.split_once("\":").unwrap();
                    let value = if value == "null" {
                        f64::NAN
                    } else {
                        value.parse().unwrap()
                    };
                    (name.trim_start_matches('"').to_owned(), value)
                })
                .collect()
        })
        .collect()
}

/// Same bits, or both NaN.
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

#[test]
fn show_writes_the_benchmark_run_as_csv_and_json() {
    let dir = test_dir("files");
    let scenario_path = short_scenario(&dir);
    let scenario_arg = scenario_path.to_str().unwrap();
    let (csv_path, json_path) = (dir.join("trace.csv"), dir.join("trace.json"));
    let out = valveless(&[
        "show",
        "--controller",
        CONTROLLER,
        "--scenario",
        scenario_arg,
        "--seed",
        &SEED.to_string(),
        "--csv",
        csv_path.to_str().unwrap(),
        "--json",
        json_path.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is the metrics JSON alone");

    let scenario = Scenario::from_file(&scenario_path).unwrap();
    let (result, trace) = run_scenario("short-step", &scenario, CONTROLLER, SEED);
    let trace = trace.unwrap();
    assert!(!result.failed, "{:?}", result.failure);
    assert_eq!(
        printed["metrics"]["rms_error_m"].as_f64(),
        Some(result.metrics.rms_error_m)
    );

    let (header, rows) = read_csv(&csv_path);
    assert_eq!(rows.len(), trace.rows.len());
    assert_eq!(rows.len(), 150, "3 s at 50 Hz");
    let column = |name: &str| -> Vec<f64> {
        let j = header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name}"));
        rows.iter().map(|r| r[j]).collect()
    };
    type Field = fn(&valveless_bench::trace::TraceRow) -> f64;
    let traced: [(&str, Field); 9] = [
        ("time_s", |r| r.time_s),
        ("position_m", |r| r.position_m),
        ("reference_position_m", |r| r.reference_end_m),
        ("velocity_m_per_s", |r| r.velocity_m_per_s),
        ("pressure_a_pa", |r| r.pressure_a_pa),
        ("pressure_b_pa", |r| r.pressure_b_pa),
        ("pump_current_ma", |r| r.pump_current_ma),
        ("valve_a", |r| r.valve_a),
        ("valve_b", |r| r.valve_b),
    ];
    for (name, field) in traced {
        let expected: Vec<f64> = trace.rows.iter().map(field).collect();
        assert_eq!(column(name), expected, "{name}");
    }
    // A row's measurement is the one the next period's command was computed from.
    let measured = column("measured_position_m");
    for (k, next) in trace.rows.iter().enumerate().skip(1) {
        assert_eq!(measured[k - 1], next.measured_position_m, "row {k}");
    }
    let errors: Vec<f64> = (column("reference_position_m").iter().zip(column("position_m")))
        .map(|(r, x)| r - x)
        .collect();
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let relative = (rms - result.metrics.rms_error_m).abs() / result.metrics.rms_error_m;
    assert!(relative < 1e-12, "{rms} vs {}", result.metrics.rms_error_m);

    // The diagnostics too: the whole file is the table the library makes of this episode.
    let episode = scenario.sample(SEED).unwrap();
    let mut c = valveless_controllers::make(CONTROLLER, &episode.nominal, &serde_json::Value::Null).unwrap();
    let table = EpisodeTable::record("short-step", "thesis-v1", CONTROLLER, episode, c.as_mut());
    let names: Vec<&str> = table.metadata.columns.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(header, names);
    assert!(names.contains(&"diag_b") && names.contains(&"diag_u_p"), "{names:?}");
    for (a, b) in rows.iter().zip(&table.rows) {
        assert!(a.iter().zip(b).all(|(x, y)| same(*x, *y)), "{a:?} vs {b:?}");
    }

    let text = std::fs::read_to_string(&json_path).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let meta = &json["metadata"];
    assert_eq!(meta["format"], "valveless.trace/1");
    assert_eq!(meta["scenario"], scenario_arg, "the scenario as given");
    assert_eq!(meta["controller"], CONTROLLER);
    assert_eq!(meta["seed"], SEED);
    assert_eq!(meta["period_s"].as_f64(), Some(trace.period_s));
    assert_eq!(meta["periods"], rows.len());
    let units: Vec<(&str, Option<&str>)> = (meta["columns"].as_array().unwrap().iter())
        .map(|c| (c["name"].as_str().unwrap(), c["unit"].as_str()))
        .collect();
    assert_eq!(units.iter().map(|u| u.0).collect::<Vec<_>>(), names);
    for (name, unit) in [("time_s", "s"), ("pressure_a_pa", "Pa"), ("pump_current_ma", "mA")] {
        assert!(units.contains(&(name, Some(unit))), "{name} in {unit}");
    }
    let fields: Vec<&str> = (json["schema"]["fields"].as_array().unwrap().iter())
        .map(|f| f["name"].as_str().unwrap())
        .collect();
    assert_eq!(fields, names);
    let data = json_records(&text);
    assert_eq!(data.len(), rows.len());
    for (record, row) in data.iter().zip(&rows) {
        assert_eq!(record.iter().map(|(name, _)| name.as_str()).collect::<Vec<_>>(), names);
        for ((name, written), &value) in record.iter().zip(row) {
            assert!(same(*written, value), "{name}: {written} vs {value}");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_file_that_cannot_be_written_is_an_error_naming_the_flag_and_the_path() {
    let dir = test_dir("errors");
    // A directory (with a file in it) where the file should go: it cannot be replaced.
    let missing = dir.join("taken");
    std::fs::create_dir_all(missing.join("inside")).unwrap();
    for flag in ["--csv", "--json"] {
        let out = valveless(&[
            "show",
            "--controller",
            "p",
            "--scenario",
            "step",
            flag,
            missing.to_str().unwrap(),
        ]);
        assert!(!out.status.success());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(&format!("{flag} {}", missing.display())) && stderr.contains("cannot write"),
            "{stderr}"
        );
        assert!(missing.join("inside").is_dir(), "the directory is left as it was");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
