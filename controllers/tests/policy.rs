//! `policy:<dir>`: loading and validating exports, the network against a plain loop, and the
//! controller against the RL task it was trained in (bitwise the same commands).

mod common;

use common::export::{Export, TempDir, Tensor, write_manifest, write_safetensors};
use serde_json::{Value, json};
use valveless_controllers::policy::{Policy, PolicyController};
use valveless_controllers::{Command, Controller, ControllerError, Measurement, Reference, base_factory, make};
use valveless_env::config;
use valveless_env::env::Env;
use valveless_env::observation::ObservationLayout;
use valveless_env::scenario::Scenario;
use valveless_env::task::{PumpAction, Task, TaskConfig};

fn small(seed: u64) -> Export {
    Export::random(ObservationLayout::default(), &[16, 8], "tanh", seed)
}

fn written(export: &Export, tag: &str) -> TempDir {
    let dir = TempDir::new(tag);
    export.write(dir.path());
    dir
}

/// The load error of `dir`: its file name and message.
fn load_error(dir: &TempDir) -> (String, String) {
    match Policy::load(dir.path()) {
        Ok(_) => panic!("{} loaded", dir.str()),
        Err(ControllerError::InvalidPolicy { path, message }) => {
            (path.file_name().unwrap().to_string_lossy().into_owned(), message)
        }
        Err(other) => panic!("not an InvalidPolicy error: {other}"),
    }
}

#[test]
fn a_correct_export_loads_and_reproduces_its_golden_vectors() {
    let export = small(1);
    let dir = written(&export, "ok");
    let mut policy = Policy::load(dir.path()).unwrap();
    assert_eq!(policy.manifest().name, "test-policy");
    assert_eq!((policy.observation_size(), policy.action_size()), (14, 1));
    let golden = policy.manifest().golden.clone();
    assert_eq!(golden.len(), 4);
    for g in &golden {
        let got = policy.act(&g.observation).unwrap();
        assert!((got[0] - g.action[0]).abs() <= 1e-6, "{got:?} vs {:?}", g.action);
    }
    let e = policy.act(&[0.0; 3]).unwrap_err().to_string();
    assert!(e.contains("3 entries") && e.contains("14"), "{e}");
}

#[test]
fn a_2x64_network_computes_what_a_plain_loop_computes() {
    for (activation, squash, normalized) in [
        ("tanh", "tanh", true),
        ("relu", "clip", true),
        ("relu", "clip", false),
        ("tanh", "clip", false),
    ] {
        let mut export = Export::random(ObservationLayout::default(), &[64, 64], activation, 7);
        export.squash = squash;
        if !normalized {
            export.normalization = None;
        }
        let dir = written(&export, "plain-loop");
        let mut policy = Policy::load(dir.path()).unwrap();
        let mut saturated = 0;
        for observation in export.sample_observations(200, 3) {
            let want = export.reference_act(&observation);
            let got = policy.act(&observation).unwrap();
            if activation == "relu" && squash == "clip" {
                // The layer accumulates b_i + W_i0·h_0 + W_i1·h_1 + … in the loop's order.
                assert_eq!(got, want.as_slice(), "{activation}/{squash}, normalized {normalized}");
            } else {
                // The policy's tanh is its own (within 1 ulp), the loop's the C library's.
                let d = (got[0] - want[0]).abs();
                assert!(d <= 1e-6, "{activation}/{squash}, normalized {normalized}: {d:e}");
            }
            saturated += usize::from(got[0].abs() == 1.0);
        }
        assert!(saturated < 200, "the actions are not all at the bounds");
    }
}

#[test]
fn golden_vectors_within_the_tolerance_pass_and_beyond_it_name_the_vector() {
    let export = small(2);
    let mut manifest = export.manifest();
    let a = manifest["golden"][1]["action"][0].as_f64().unwrap();
    manifest["golden"][1]["action"][0] = json!(a + 4e-6);
    let dir = TempDir::new("golden-near");
    write_manifest(dir.path(), &manifest);
    write_safetensors(dir.path(), &export.tensors());
    Policy::load(dir.path()).expect("4e-6 is within 1e-5");

    manifest["golden"][1]["action"][0] = json!(a + 1e-3);
    write_manifest(dir.path(), &manifest);
    let (file, message) = load_error(&dir);
    assert_eq!(file, "manifest.json");
    assert!(
        message.contains("`golden[1]`") && message.contains("1.000e-3"),
        "{message}"
    );
}

/// One broken export: what to change, and what the error must say.
struct Case {
    what: &'static str,
    manifest: fn(&mut Value),
    tensors: fn(&mut Vec<Tensor>),
    file: &'static str,
    says: &'static [&'static str],
}

fn keep_manifest(_: &mut Value) {}
fn keep_tensors(_: &mut Vec<Tensor>) {}

#[test]
fn every_invalid_export_is_refused_naming_the_file_and_the_field() {
    let cases = [
        Case {
            what: "wrong schema",
            manifest: |m| m["schema"] = json!("valveless.policy/2"),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`schema`", "valveless.policy/2", "valveless.policy/1"],
        },
        Case {
            what: "no schema",
            manifest: |m| {
                m.as_object_mut().unwrap().remove("schema");
            },
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`schema` is missing"],
        },
        Case {
            what: "unknown top-level field",
            manifest: |m| m["extras"] = json!(1),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["unknown field `extras`"],
        },
        Case {
            what: "unknown nested field",
            manifest: |m| m["network"]["dropout"] = json!(0.1),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["network", "unknown field `dropout`"],
        },
        Case {
            what: "missing field",
            manifest: |m| {
                m["normalization"].as_object_mut().unwrap().remove("clip");
            },
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["normalization", "missing field `clip`"],
        },
        Case {
            what: "old layout version",
            manifest: |m| m["observation"]["layout_version"] = json!(1),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["layout_version", "reads layout versions [2, 3]"],
        },
        Case {
            what: "history in a version-2 layout",
            manifest: |m| {
                m["observation"]["layout_version"] = json!(2);
                m["observation"]["layout"]["command_history"] = json!(3);
            },
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`observation.layout_version` = 2", "of version 3"],
        },
        Case {
            what: "renamed field",
            manifest: |m| m["observation"]["fields"][3] = json!("preview_2"),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`observation.fields[3]` = \"preview_2\"", "\"reference_preview_2\""],
        },
        Case {
            what: "missing field name",
            manifest: |m| {
                m["observation"]["fields"].as_array_mut().unwrap().pop();
            },
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`observation.fields` has 13 names", "has 14"],
        },
        Case {
            what: "preview stride 0",
            manifest: |m| m["observation"]["layout"]["preview_stride"] = json!(0),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`observation.layout.preview_stride` = 0", "≥ 1"],
        },
        Case {
            what: "unknown activation",
            manifest: |m| m["network"]["activation"] = json!("gelu"),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`network.activation`", "unknown variant `gelu`"],
        },
        Case {
            what: "unknown squash",
            manifest: |m| m["action"]["squash"] = json!("sigmoid"),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`action.squash`", "unknown variant `sigmoid`"],
        },
        Case {
            what: "unknown pump action",
            manifest: |m| m["action"]["pump_action"] = json!("pressure"),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`action.pump_action`", "unknown variant `pressure`"],
        },
        Case {
            what: "valve actions without observing them",
            manifest: |m| m["action"]["valve_actions"] = json!(true),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &[
                "`action.valve_actions` = true",
                "`observation.layout.valve_actions` = false",
            ],
        },
        Case {
            what: "input size",
            manifest: |m| m["network"]["layers"][0] = json!([13, 16]),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`network.layers[0]` = [13, 16]", "the observation has 14"],
        },
        Case {
            what: "broken chain",
            manifest: |m| m["network"]["layers"][1] = json!([15, 8]),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &[
                "`network.layers[1]` = [15, 8] takes 15",
                "`network.layers[0]` = [14, 16] gives 16",
            ],
        },
        Case {
            what: "action size",
            manifest: |m| m["network"]["layers"][2] = json!([8, 3]),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`network.layers[2]` = [8, 3] gives 3 outputs", "the action has 1"],
        },
        Case {
            what: "no layers",
            manifest: |m| m["network"]["layers"] = json!([]),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`network.layers` is empty"],
        },
        Case {
            what: "normalization size",
            manifest: |m| {
                m["normalization"]["mean"].as_array_mut().unwrap().pop();
            },
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`normalization.mean` has 13 entries", "14"],
        },
        Case {
            what: "negative variance",
            manifest: |m| m["normalization"]["var"][2] = json!(-0.5),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`normalization.var[2]` = -0.5", "≥ 0"],
        },
        Case {
            what: "zero variance and zero epsilon",
            manifest: |m| {
                m["normalization"]["var"][4] = json!(0.0);
                m["normalization"]["epsilon"] = json!(0.0);
            },
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`normalization.var[4]` = 0", "var + epsilon must be > 0"],
        },
        Case {
            what: "clip 0",
            manifest: |m| m["normalization"]["clip"] = json!(0.0),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`normalization.clip` = 0"],
        },
        Case {
            what: "golden observation beyond f32",
            manifest: |m| m["golden"][0]["observation"][5] = json!(1e39),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`golden[0].observation[5]` = inf", "finite"],
        },
        Case {
            what: "golden action of the wrong size",
            manifest: |m| m["golden"][2]["action"] = json!([0.1, 0.2, 0.3]),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`golden[2].action` has 3 entries", "the action has 1"],
        },
        Case {
            what: "no golden vectors",
            manifest: |m| m["golden"] = json!([]),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`golden` is empty"],
        },
        Case {
            what: "control period",
            manifest: |m| m["control_period_s"] = json!(-0.02),
            tensors: keep_tensors,
            file: "manifest.json",
            says: &["`control_period_s` = -0.02"],
        },
        Case {
            what: "transposed weight",
            manifest: keep_manifest,
            tensors: |t| t[0].shape = vec![14, 16],
            file: "policy.safetensors",
            says: &[
                "tensor `layers.0.weight` has shape [14, 16]",
                "`network.layers[0]` = [14, 16] needs [16, 14]",
            ],
        },
        Case {
            what: "bias of the wrong length",
            manifest: keep_manifest,
            tensors: |t| t[3] = Tensor::f32("layers.1.bias", &[7], &[0.0; 7]),
            file: "policy.safetensors",
            says: &["tensor `layers.1.bias` has shape [7]", "needs [8]"],
        },
        Case {
            what: "missing tensor",
            manifest: keep_manifest,
            tensors: |t| {
                t.pop();
            },
            file: "policy.safetensors",
            says: &["tensor `layers.2.bias` is missing", "3 layers"],
        },
        Case {
            what: "stray tensor",
            manifest: keep_manifest,
            tensors: |t| t.push(Tensor::f32("log_std", &[1], &[-0.5])),
            file: "policy.safetensors",
            says: &["tensor `log_std` is not part of the network", "layers.2.bias"],
        },
        Case {
            what: "float64 tensor",
            manifest: keep_manifest,
            tensors: |t| {
                let values: Vec<u8> = [0.1f64; 8].iter().flat_map(|v| v.to_le_bytes()).collect();
                t[3] = Tensor {
                    name: "layers.1.bias".into(),
                    dtype: "F64",
                    shape: vec![8],
                    data: values,
                };
            },
            file: "policy.safetensors",
            says: &["tensor `layers.1.bias` has dtype F64", "expected F32"],
        },
        Case {
            what: "NaN weight",
            manifest: keep_manifest,
            tensors: |t| {
                let at = 4 * (3 * 16 + 7);
                t[2].data[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
            },
            file: "policy.safetensors",
            says: &["tensor `layers.1.weight`[3, 7] = NaN", "finite"],
        },
    ];
    let export = small(3);
    for case in &cases {
        let mut manifest = export.manifest();
        (case.manifest)(&mut manifest);
        let mut tensors = export.tensors();
        (case.tensors)(&mut tensors);
        let dir = TempDir::new("invalid");
        write_manifest(dir.path(), &manifest);
        write_safetensors(dir.path(), &tensors);
        let (file, message) = load_error(&dir);
        assert_eq!(file, case.file, "{}: {message}", case.what);
        for s in case.says {
            assert!(message.contains(s), "{}: `{s}` not in: {message}", case.what);
        }
    }
}

#[test]
fn unreadable_files_and_bad_json_are_refused_naming_the_file() {
    let export = small(4);
    let dir = TempDir::new("files");
    let missing = dir.path().join("nowhere");
    let e = Policy::load(&missing).unwrap_err().to_string();
    assert!(e.contains("nowhere/manifest.json") && e.contains("cannot read"), "{e}");

    write_manifest(dir.path(), &export.manifest());
    let (file, message) = load_error(&dir);
    assert_eq!(file, "policy.safetensors");
    assert!(message.contains("cannot read"), "{message}");

    std::fs::write(dir.path().join("policy.safetensors"), [1, 2, 3]).unwrap();
    let (file, message) = load_error(&dir);
    assert_eq!(file, "policy.safetensors");
    assert!(message.contains("not a valid safetensors file"), "{message}");

    write_safetensors(dir.path(), &export.tensors());
    std::fs::write(dir.path().join("manifest.json"), "{\"schema\": ").unwrap();
    let (file, message) = load_error(&dir);
    assert_eq!(file, "manifest.json");
    assert!(
        message.contains("not valid JSON") && message.contains("line 1"),
        "{message}"
    );

    // Python's json.dumps writes NaN for a non-finite statistic; JSON has no such number.
    let text = serde_json::to_string_pretty(&export.manifest()).unwrap().replacen(
        "\"var\": [\n      ",
        "\"var\": [\n      NaN, ",
        1,
    );
    std::fs::write(dir.path().join("manifest.json"), text).unwrap();
    let (file, message) = load_error(&dir);
    assert_eq!(file, "manifest.json");
    assert!(
        message.contains("`NaN`") && message.contains("`var`") && message.contains("finite"),
        "{message}"
    );
}

/// The Python user's loop: `Task::observe` into the policy, `Task::step` with its action; the
/// commands the task applied.
fn task_commands(dir: &TempDir, config: TaskConfig, seed: u64) -> Vec<Command> {
    let mut policy = Policy::load(dir.path()).unwrap();
    let mut task = Task::with_bases(Scenario::builtin("randomized").unwrap(), config, seed, &base_factory).unwrap();
    let mut observation = vec![0.0f32; task.observation_size()];
    let mut commands = Vec::new();
    while !task.is_done() {
        task.observe(&mut observation);
        let action = policy.act(&observation).unwrap().to_vec();
        commands.push(task.command(&action).unwrap());
        task.step(&action).unwrap();
    }
    commands
}

/// The benchmark's loop (`valveless-bench`'s `run_env`): the controller on the episode of `seed`.
fn benchmark_commands(controller: &mut dyn Controller, seed: u64) -> Vec<Command> {
    let episode = Scenario::builtin("randomized").unwrap().sample(seed).unwrap();
    let mut env = Env::new(episode);
    env.reset();
    controller.reset();
    let dt = env.period_s();
    let mut observation = *env.observation();
    let mut commands = Vec::new();
    loop {
        let preview = env.reference_preview(controller.preview_periods());
        let command = controller.update_with_preview(&observation.measurement, &observation.reference, preview, dt);
        commands.push(command);
        let step = env.step(&command).unwrap();
        observation = step.observation;
        if step.finished {
            return commands;
        }
    }
}

#[test]
fn the_controller_commands_bitwise_what_the_task_applies_for_the_same_policy() {
    let valve_layout = ObservationLayout {
        preview_steps: 3,
        preview_stride: 2,
        valve_actions: true,
        ..Default::default()
    };
    let history = ObservationLayout {
        command_history: 10,
        position_history: 4,
        ..Default::default()
    };
    let with_base = ObservationLayout {
        base_command: true,
        ..history
    };
    for (layout, pump_action, base, seed) in [
        (ObservationLayout::default(), PumpAction::Displacement, None, 5),
        (valve_layout, PumpAction::Current, None, 6),
        (history, PumpAction::Displacement, None, 7),
        (with_base, PumpAction::Displacement, Some("vl"), 8),
        (with_base, PumpAction::Correction, Some("hybrid+vl"), 9),
    ] {
        let mut export = Export::random(layout, &[64, 64], "relu", seed);
        export.pump_action = match pump_action {
            PumpAction::Current => "current",
            PumpAction::Displacement => "displacement",
            PumpAction::Correction => "correction",
        };
        export.base = base;
        let correction_limit_ma = 300.0;
        if pump_action == PumpAction::Correction {
            export.correction_limit_ma = Some(correction_limit_ma);
        }
        let dir = written(&export, "task");
        let config = TaskConfig {
            preview_steps: layout.preview_steps,
            preview_stride: layout.preview_stride,
            valve_actions: layout.valve_actions,
            command_history: layout.command_history,
            position_history: layout.position_history,
            base: base.map(String::from),
            correction_limit_ma,
            pump_action,
            terminate_on_safety_event: false,
            ..Default::default()
        };
        let by_task = task_commands(&dir, config.clone(), seed);
        let nominal = Scenario::builtin("randomized").unwrap().sample(seed).unwrap().nominal;
        let mut controller = PolicyController::load(dir.str(), &nominal).unwrap();
        let by_controller = benchmark_commands(&mut controller, seed);
        assert_eq!(by_task.len(), 2000);
        assert_eq!(by_controller, by_task, "{layout:?} {base:?}");
        let distinct = by_task
            .iter()
            .filter(|c| c.pump_current_ma != by_task[0].pump_current_ma)
            .count();
        assert!(
            distinct > 1000,
            "the policy acts: {distinct} periods differ from the first"
        );
        assert_eq!(
            benchmark_commands(&mut controller, seed),
            by_task,
            "reset returns to rest: a second run repeats the first"
        );
        let other_seed = task_commands(&dir, config, seed + 100);
        assert_ne!(other_seed, by_task, "another episode, other commands");
    }
}

#[test]
fn a_residual_policy_corrects_its_base_by_at_most_its_limit() {
    let layout = ObservationLayout {
        base_command: true,
        ..Default::default()
    };
    let mut export = Export::random(layout, &[16], "tanh", 21);
    export.pump_action = "correction";
    export.base = Some("hybrid+vl");
    export.correction_limit_ma = Some(250.0);
    let dir = written(&export, "residual");
    let nominal = Scenario::builtin("randomized").unwrap().sample(3).unwrap().nominal;
    let mut residual = PolicyController::load(dir.str(), &nominal).unwrap();
    let mut base = make("hybrid+vl", &nominal, &Value::Null).unwrap();
    let ours = benchmark_commands(&mut residual, 3);
    let theirs = benchmark_commands(base.as_mut(), 3);
    let largest = ours
        .iter()
        .zip(&theirs)
        .map(|(a, b)| (a.pump_current_ma - b.pump_current_ma).abs())
        .fold(0.0, f64::max);
    // The runs part ways (another command, another plant state), so compare one period where
    // both saw the same measurement: the first.
    assert!((ours[0].pump_current_ma - theirs[0].pump_current_ma).abs() <= 250.0);
    assert_eq!(
        (ours[0].valve_a, ours[0].valve_b),
        (theirs[0].valve_a, theirs[0].valve_b)
    );
    assert!(largest > 0.0, "the correction acts");
    let e = make(&format!("policy:{}+vl", dir.str()), &nominal, &Value::Null)
        .err()
        .expect("vl twice")
        .to_string();
    assert!(e.contains("runs `vl` already"), "{e}");
    for (edit, expected) in [
        (json!({"base": null}), "a policy with a base observes its command"),
        (
            json!({"action": {"correction_limit_ma": null}}),
            "needs `action.correction_limit_ma`",
        ),
        (json!({"base": "policy:x"}), "not a policy"),
        (json!({"base": "pid"}), "unknown controller `pid`"),
    ] {
        let mut manifest = export.manifest();
        for (key, value) in edit.as_object().unwrap() {
            match (manifest.get_mut(key), value.as_object()) {
                (Some(Value::Object(inner)), Some(fields)) => inner.extend(fields.clone()),
                _ => {
                    manifest[key] = value.clone();
                }
            }
        }
        write_manifest(dir.path(), &manifest);
        let e = match PolicyController::load(dir.str(), &nominal) {
            Ok(_) => panic!("{edit} loads"),
            Err(e) => e.to_string(),
        };
        assert!(e.contains(expected), "{edit}: {e}");
    }
}

#[test]
fn the_observer_is_built_for_the_period_of_the_first_update_and_again_when_it_changes() {
    let dir = written(&small(8), "period");
    let prior = config::preset("testbed").unwrap();
    let m = Measurement {
        position_m: 0.2,
        pressure_a_pa: 2e6,
        pressure_b_pa: 1e6,
        shaft_speed_rpm: 1000.0,
        ..Default::default()
    };
    let r = Reference {
        position_m: 0.3,
        ..Default::default()
    };
    let mut warm = PolicyController::load(dir.str(), &prior).unwrap();
    let first = warm.update(&m, &r, 0.02);
    let second = warm.update(&m, &r, 0.02);
    assert_ne!(
        first, second,
        "the error integral and the previous action move the observation"
    );
    let mut fresh = PolicyController::load(dir.str(), &prior).unwrap();
    assert_eq!(
        warm.update(&m, &r, 0.01),
        fresh.update(&m, &r, 0.01),
        "a new period starts at rest"
    );
    warm.reset();
    assert_eq!(warm.update(&m, &r, 0.02), first, "reset returns to rest");
    let mut terms = Vec::new();
    warm.diagnostics(&mut terms);
    assert_eq!(terms.len(), 1);
    assert_eq!(terms[0].0, "pump_action");
}

#[test]
fn the_registry_builds_policies_alone_and_composed() {
    let dir = written(&small(9), "registry");
    let prior = config::preset("testbed").unwrap();
    let spec = format!("policy:{}", dir.str());
    let c = make(&spec, &prior, &Value::Null).unwrap();
    assert_eq!(c.name(), spec);
    assert_eq!(c.preview_periods(), 25);
    assert_eq!(c.config()["name"], "test-policy");
    assert_eq!(c.config()["algorithm"], "sac");
    assert_eq!(c.config()["dir"], dir.str());

    let composed = make(&format!("{spec}+vl"), &prior, &json!({})).unwrap();
    assert_eq!(composed.name(), format!("{spec}+vl"));
    assert_eq!(composed.preview_periods(), 25);

    let e = make(&spec, &prior, &json!({"gain": 1})).err().unwrap().to_string();
    assert!(e.contains("takes no configuration"), "{e}");
    let e = make("policy:", &prior, &Value::Null).err().unwrap().to_string();
    assert!(e.contains("no export directory"), "{e}");
    let e = make("policy:/no/such/export", &prior, &Value::Null)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("/no/such/export/manifest.json") && e.contains("cannot read"),
        "{e}"
    );
    let e = make("polcy", &prior, &Value::Null).err().unwrap().to_string();
    assert!(e.contains("policy:<dir>"), "{e}");
}

#[test]
fn a_pytorch_export_loads_and_its_torch_golden_vectors_hold() {
    // An untrained stable-baselines3 SAC actor (2×8, relu) written by `valveless.policy.export`;
    // its golden actions are torch's, so this checks the network against an independent
    // implementation (the last golden input, all 50, exercises the normalization clip).
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/policy-tiny");
    let mut policy = Policy::load(dir).expect("the committed fixture loads");
    let golden = policy.manifest().golden.clone();
    assert_eq!(golden.len(), 4);
    for g in &golden {
        let action = policy.act(&g.observation).unwrap();
        assert!((action[0] - g.action[0]).abs() <= 1e-5, "{action:?} vs {:?}", g.action);
    }
    let prior = config::preset("testbed").unwrap();
    let c = make(&format!("policy:{dir}"), &prior, &Value::Null).unwrap();
    assert_eq!(c.preview_periods(), 25);
}
