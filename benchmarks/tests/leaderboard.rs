//! The benchmark runner and the `valveless` CLI as users meet them.

use std::process::Command;
use valveless_bench::bench::{Results, run_suite};
use valveless_bench::suite::Suite;
use valveless_env::scenario::Scenario;

fn without_timings(mut r: Results) -> Results {
    r.wall_time_s = 0.0;
    for run in &mut r.runs {
        run.metrics.compute_ns_per_update = 0.0;
    }
    for row in &mut r.leaderboard {
        row.compute_ns_per_update = 0.0;
    }
    r
}

#[test]
fn results_are_identical_on_one_and_two_threads() {
    let suite = Suite::load("thesis-v1").unwrap();
    let controllers = ["p".to_string(), "pd+vl".to_string()];
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| run_suite(&suite, &controllers, &[1, 2], &|_, _| ()))
    };
    let (one, two) = (without_timings(run(1)), without_timings(run(2)));
    assert_eq!(one.runs.len(), 2 * suite.scenarios.len() * 2);
    assert_eq!(one, two);
}

fn valveless(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_valveless"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn bench_writes_schema_versioned_results_with_the_issue_metrics() {
    let dir = std::env::temp_dir().join(format!("valveless-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("r.json");
    let out = valveless(&[
        "bench",
        "--quiet",
        "--controllers",
        "p,p+vl",
        "--seeds",
        "1",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["schema"], "valveless.results/1");
    assert_eq!(v["suite"]["name"], "thesis-v1");
    assert_eq!(v["seeds"], serde_json::json!([1]));
    let run = &v["runs"][0];
    for key in ["controller", "scenario", "seed", "metrics", "failed"] {
        assert!(!run[key].is_null(), "run field {key}");
    }
    for metric in [
        "rms_error_m",
        "max_error_m",
        "oscillation",
        "efficient",
        "pump_energy_j",
        "regenerated_energy_j",
        "valve_loss_energy_j",
        "effort_rms_ma",
        "safety_events",
        "compute_ns_per_update",
    ] {
        assert!(!run["metrics"][metric].is_null(), "metric {metric}");
    }
    let row = &v["leaderboard"][0];
    assert_eq!(row["rank"], 1);
    assert!(row["score"].as_f64().unwrap() >= v["leaderboard"][1]["score"].as_f64().unwrap());
    // Merging the file with itself gives the same ranking.
    let merged = valveless(&["leaderboard", json.to_str().unwrap(), json.to_str().unwrap()]);
    assert!(merged.status.success());
    let text = String::from_utf8_lossy(&merged.stdout);
    assert!(text.contains("| 1 | `"), "{text}");
    // Results of another suite version (another plant or other scenarios) are not merged.
    let mut older: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    older["suite"]["version"] = "0.9.0".into();
    let older_path = dir.join("older.json");
    std::fs::write(&older_path, older.to_string()).unwrap();
    let refused = valveless(&["leaderboard", json.to_str().unwrap(), older_path.to_str().unwrap()]);
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("older.json") && err.contains("v0.9.0"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_bad_suite_file_is_reported_naming_file_scenario_and_field() {
    let dir = std::env::temp_dir().join(format!("valveless-suite-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("mine.toml");
    std::fs::write(
        &path,
        "schema = \"valveless.suite/1\"\nname = \"mine\"\nversion = \"0\"\ndescription = \"d\"\n\
         [[scenarios]]\nname = \"heavy\"\nscenario = \"extend-retract\"\n\
         [scenarios.overrides.load]\nadded_mass = { value = -1.0, unit = \"kg\", source = \"typo\" }\n",
    )
    .unwrap();
    let out = valveless(&[
        "bench",
        "--quiet",
        "--suite",
        path.to_str().unwrap(),
        "--controllers",
        "p",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("mine.toml") && err.contains("heavy") && err.contains("added_mass"),
        "{err}"
    );
    let out = valveless(&["bench", "--quiet", "--controllers", "p,pid"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown controller `pid`"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_diverging_controller_is_recorded_as_failed_and_the_run_goes_on() {
    // `p` with a reversed gain drives the rod away from the reference into the end stop.
    let suite = Suite::load("thesis-v1").unwrap();
    let index = suite.scenarios.iter().position(|s| s.name == "step").unwrap();
    let episode = suite.scenarios[index].scenario.sample(1).unwrap();
    let mut c = valveless_controllers::make("p", &episode.nominal, &serde_json::json!({"gain_per_m": -3.0})).unwrap();
    let max_current_ma = episode.params.pump.max_current_ma;
    let run = valveless_bench::runner::run_episode(episode, c.as_mut());
    let metrics = valveless_bench::metrics::compute(
        &run.trace,
        run.env.plant().energy(),
        run.env.plant().event_counts(),
        max_current_ma,
    );
    let failure = valveless_bench::bench::failure_of(&run.trace, &metrics).expect("recorded as failed");
    assert!(
        failure.contains("safety limit") && failure.contains("end-stop"),
        "{failure}"
    );
    let results = run_suite(&suite, &["p".into()], &[1], &|_, _| ());
    assert_eq!(results.runs.len(), suite.scenarios.len(), "every scenario still ran");
}

#[test]
fn overrides_on_a_scenario_whose_overrides_are_not_a_table_are_an_error_not_a_panic() {
    let dir = std::env::temp_dir().join(format!("valveless-overrides-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = Scenario::builtin_text("extend-retract")
        .unwrap()
        .replace("name = \"extend-retract\"", "overrides = 5\nname = \"extend-retract\"");
    std::fs::write(dir.join("odd.toml"), scenario).unwrap();
    let suite = dir.join("suite.toml");
    std::fs::write(
        &suite,
        "schema = \"valveless.suite/1\"\nname = \"mine\"\nversion = \"0\"\ndescription = \"d\"\n\
         [[scenarios]]\nname = \"heavy\"\nscenario = \"odd.toml\"\n\
         [scenarios.overrides.load]\nadded_mass = { value = 20.4, unit = \"kg\", source = \"test\" }\n",
    )
    .unwrap();
    let out = valveless(&[
        "bench",
        "--quiet",
        "--suite",
        suite.to_str().unwrap(),
        "--controllers",
        "p",
    ]);
    assert!(!out.status.success());
    assert_ne!(out.status.code(), Some(101), "a panic");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("heavy") && err.contains("overrides") && err.contains("integer"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
