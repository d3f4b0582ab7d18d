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
    assert_eq!(v["schema"], "valveless.results/2");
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
        "command_chatter_per_s",
        "reference_chatter_per_s",
        "command_chatter_allowance_per_s",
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
fn seeds_are_a_count_a_range_or_a_list_and_bad_ones_are_refused_naming_the_flag() {
    let dir = std::env::temp_dir().join(format!("valveless-seeds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let suite = dir.join("one.toml");
    std::fs::write(
        &suite,
        "schema = \"valveless.suite/1\"\nname = \"one\"\nversion = \"0\"\ndescription = \"d\"\n\
         [[scenarios]]\nname = \"er\"\nscenario = \"extend-retract\"\n",
    )
    .unwrap();
    let json = dir.join("r.json");
    let seeds_of = |flag: &str| {
        let out = valveless(&[
            "bench",
            "--quiet",
            "--suite",
            suite.to_str().unwrap(),
            "--controllers",
            "p",
            "--seeds",
            flag,
            "--json",
            json.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{flag}: {}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let ran: Vec<u64> = v["runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["seed"].as_u64().unwrap())
            .collect();
        assert_eq!(
            v["seeds"],
            serde_json::json!(ran),
            "{flag}: the results record the seeds that ran"
        );
        ran
    };
    assert_eq!(seeds_of("3"), [1, 2, 3]);
    assert_eq!(seeds_of("101..105"), [101, 102, 103, 104, 105], "inclusive");
    assert_eq!(seeds_of("1,7,9"), [1, 7, 9]);
    for (bad, rule) in [
        ("105..101", "reversed"),
        ("seven", "not a seed"),
        ("0", "at least 1"),
        ("3..", "missing"),
    ] {
        let out = valveless(&["bench", "--quiet", "--controllers", "p", "--seeds", bad]);
        assert!(!out.status.success(), "{bad}");
        assert_ne!(out.status.code(), Some(101), "{bad}: a panic");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("--seeds") && err.contains(bad) && err.contains(rule),
            "{bad}: {err}"
        );
    }
    let help = valveless(&["bench", "--help"]);
    assert!(String::from_utf8_lossy(&help.stdout).contains("inclusive"));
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

/// Full retraction whatever the reference: what `p` with a reversed gain (which its
/// configuration refuses) commands once the rod runs away from a step up.
struct Runaway {
    current_ma: f64,
}

impl valveless_controllers::Controller for Runaway {
    fn name(&self) -> String {
        "runaway".into()
    }
    fn reset(&mut self) {}
    fn update(
        &mut self,
        _: &valveless_controllers::Measurement,
        _: &valveless_controllers::Reference,
        _: f64,
    ) -> valveless_controllers::Command {
        valveless_controllers::Command {
            pump_current_ma: -self.current_ma,
            ..Default::default()
        }
    }
    fn config(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
    fn diagnostics(&self, _: &mut Vec<valveless_controllers::Diagnostic>) {}
}

#[test]
fn a_diverging_controller_is_recorded_as_failed_and_the_run_goes_on() {
    // A controller that drives the rod away from the reference into the end stop.
    let suite = Suite::load("thesis-v1").unwrap();
    let index = suite.scenarios.iter().position(|s| s.name == "step").unwrap();
    let episode = suite.scenarios[index].scenario.sample(1).unwrap();
    let mut c = Runaway {
        current_ma: episode.nominal.pump.full_displacement_current_ma,
    };
    let params = episode.params;
    let run = valveless_bench::runner::run_episode(episode, &mut c);
    let metrics = valveless_bench::metrics::compute(
        &run.trace,
        run.env.plant().energy(),
        run.env.plant().event_counts(),
        &params,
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

#[test]
fn docs_metrics_md_names_every_metric_and_the_score_constants() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/metrics.md");
    let doc = std::fs::read_to_string(path).unwrap();
    let metrics = serde_json::to_value(valveless_bench::metrics::Metrics::default()).unwrap();
    for key in metrics.as_object().unwrap().keys() {
        assert!(
            doc.contains(&format!("`{key}`")),
            "docs/metrics.md does not name `{key}`"
        );
    }
    let c0_times_tau = valveless_bench::metrics::pump_chatter_allowance_per_s(1.0);
    for constant in [
        format!("exp(−rms_error_m / {} m)", valveless_bench::bench::SCORE_ERROR_SCALE_M),
        format!("{c0_times_tau:.4} / τ_p"),
        format!("{} m", valveless_bench::bench::DIVERGENCE_M),
    ] {
        assert!(doc.contains(&constant), "docs/metrics.md does not state {constant}");
    }
}

#[test]
fn a_policy_ranked_on_its_training_or_selection_seeds_gets_a_warning_and_runs() {
    let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/../controllers/tests/fixtures/policy-tiny");
    let dir = std::env::temp_dir().join(format!("valveless-overlap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(format!("{fixture}/policy.safetensors"), dir.join("policy.safetensors")).unwrap();
    let mut manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{fixture}/manifest.json")).unwrap()).unwrap();
    manifest["training"] = serde_json::json!({"training_seed_roots": [1000000], "evaluation_seeds": [3, 4]});
    std::fs::write(dir.join("manifest.json"), manifest.to_string()).unwrap();
    let spec = format!("policy:{}", dir.display());
    let warnings = valveless_bench::bench::seed_overlap_warnings(&[spec.clone(), "p".into()], &[1, 2, 3]);
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(
        warnings[0].contains("[3]") && warnings[0].contains(&spec),
        "{}",
        warnings[0]
    );
    assert!(valveless_bench::bench::seed_overlap_warnings(std::slice::from_ref(&spec), &[101, 102]).is_empty());
    // The benchmark runs a policy like any controller.
    let suite = Suite::load("thesis-v1").unwrap();
    let results = run_suite(&suite, &[format!("{spec}+vl")], &[101], &|_, _| ());
    assert_eq!(results.runs.len(), suite.scenarios.len());
    assert!(
        results
            .runs
            .iter()
            .all(|r| r.failure.as_deref().is_none_or(|f| !f.contains("policy export")))
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
