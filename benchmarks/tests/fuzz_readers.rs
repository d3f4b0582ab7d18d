//! Property tests of every reader of user files: presets, scenario files, benchmark suites (alone
//! and on top of a scenario file), result files (`valveless.results/2`), controller specs with
//! their JSON configuration, and learned-policy exports (`policy:<dir>`).
//!
//! Each target starts from the real files of the repository (or, for results, a file written by
//! `valveless bench --json`) and applies 1–3 structured mutations: delete a key or an array
//! element, replace a value by one of another type (integer, string, array, table, NaN, ±inf,
//! ±1e308, i64::MAX), scale a number (×0, ×−1, ×10⁶, ×10³⁰⁰, …), duplicate a table (or an
//! `[[entry]]`, an array element, a line), truncate the text, insert garbage bytes. Two properties hold for every input:
//!
//! - the reader never panics (an accepted input is also used: sampled, stepped, ranked);
//! - every error names where: the file and the field (or key), or the line of a syntax error.
//!
//! The runs are deterministic (a fixed generator seed) with a fixed budget per target
//! ([`CASES`]); `PROPTEST_CASES=n` runs n inputs per target instead. Each target prints how
//! many inputs it tried and how many were accepted (`--no-capture` shows it).

use proptest::collection::vec;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};
use std::cell::Cell;
use std::path::{Path, PathBuf};
use valveless_bench::bench::{Results, leaderboard_markdown, merge_results, rank_with, resolve_controllers, runs_csv};
use valveless_bench::suite::Suite;
use valveless_env::config;
use valveless_env::env::Env;
use valveless_env::plant::{Command, Plant};
use valveless_env::scenario::Scenario;

/// Inputs per target.
const CASES: u32 = 512;

const REPO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

// ------------------------------------------------------------------------------ mutations

/// One change to a file.
#[derive(Clone, Debug)]
enum Mutation {
    /// Remove the `n`-th node (a key of a table or an element of an array, depth first).
    Delete(usize),
    /// Replace the `n`-th node by replacement `k` of the format.
    Replace(usize, usize),
    /// Multiply the `n`-th number by factor `k` of [`FACTORS`] (a value of the right type, out
    /// of its range or extreme: the checks behind the type checks).
    Scale(usize, usize),
    /// Repeat the `n`-th table header with its block, the `n`-th line, or (JSON) an element of
    /// the `n`-th array.
    Duplicate(usize),
    /// Cut the text at byte `n`.
    Truncate(usize),
    /// Insert bytes at byte `n`.
    Garbage(usize, Vec<u8>),
}

/// Factors of [`Mutation::Scale`].
const FACTORS: [f64; 8] = [0.0, -1.0, 0.5, 2.0, 1e3, 1e-3, 1e6, 1e300];

/// Snippets that TOML and JSON parsers find interesting.
const SNIPPETS: &[&[u8]] = &[
    b"\"",
    b"[",
    b"]]",
    b"=",
    b"\n[x]\n",
    b"\n[[scenarios]]\n",
    b"{",
    b"}",
    b",",
    b"#",
    b"\0",
    b"\xff\xfe",
    "é".as_bytes(),
    b"\n",
    b"NaN",
    b"1e999",
    b"-",
    b"..",
];

fn mutation() -> impl Strategy<Value = Mutation> {
    let garbage = prop_oneof![
        vec(any::<u8>(), 1..6),
        proptest::sample::select(SNIPPETS).prop_map(<[u8]>::to_vec)
    ];
    prop_oneof![
        3 => any::<usize>().prop_map(Mutation::Delete),
        5 => (any::<usize>(), any::<usize>()).prop_map(|(n, k)| Mutation::Replace(n, k)),
        4 => (any::<usize>(), any::<usize>()).prop_map(|(n, k)| Mutation::Scale(n, k)),
        2 => any::<usize>().prop_map(Mutation::Duplicate),
        1 => any::<usize>().prop_map(Mutation::Truncate),
        2 => (any::<usize>(), garbage).prop_map(|(n, b)| Mutation::Garbage(n, b)),
    ]
}

/// 1–3 mutations in a row.
fn plan() -> impl Strategy<Value = Vec<Mutation>> {
    vec(mutation(), 1..=3)
}

/// A step of the path to a node.
#[derive(Clone, Debug)]
enum Seg {
    Key(String),
    Index(usize),
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Format {
    Toml,
    Json,
}

fn toml_replacements() -> Vec<toml::Value> {
    use toml::Value as V;
    let mut one = toml::Table::new();
    one.insert("value".into(), V::Integer(1));
    vec![
        V::Integer(0),
        V::Integer(-1),
        V::Integer(i64::MAX),
        V::Integer(i64::MIN),
        V::Integer(1000),
        V::Float(f64::NAN),
        V::Float(f64::INFINITY),
        V::Float(f64::NEG_INFINITY),
        V::Float(1e308),
        V::Float(-1e308),
        V::Float(5e-324),
        V::String(String::new()),
        V::String("x".into()),
        V::String("testbed".into()),
        V::String("../nope.toml".into()),
        V::Array(vec![]),
        V::Array(vec![V::Integer(1), V::String("a".into())]),
        V::Table(toml::Table::new()),
        V::Table(one),
        V::Boolean(true),
    ]
}

fn json_replacements() -> Vec<serde_json::Value> {
    use serde_json::json;
    vec![
        json!(0),
        json!(-1),
        json!(u64::MAX),
        json!(i64::MIN),
        json!(1e308),
        json!(-1e308),
        json!(""),
        json!("x"),
        json!("NaN"),
        json!("valveless.results/1"),
        json!("valveless.results/2"),
        json!([]),
        json!([1, "a"]),
        json!({}),
        json!({"value": 1}),
        json!(null),
        json!(true),
    ]
}

fn toml_paths(value: &toml::Value, at: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>) {
    let visit = |seg: Seg, v: &toml::Value, at: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>| {
        at.push(seg);
        out.push(at.clone());
        toml_paths(v, at, out);
        at.pop();
    };
    match value {
        toml::Value::Table(t) => t.iter().for_each(|(k, v)| visit(Seg::Key(k.clone()), v, at, out)),
        toml::Value::Array(a) => a.iter().enumerate().for_each(|(i, v)| visit(Seg::Index(i), v, at, out)),
        _ => {}
    }
}

fn json_paths(value: &serde_json::Value, at: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>) {
    let visit = |seg: Seg, v: &serde_json::Value, at: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>| {
        at.push(seg);
        out.push(at.clone());
        json_paths(v, at, out);
        at.pop();
    };
    match value {
        serde_json::Value::Object(m) => m.iter().for_each(|(k, v)| visit(Seg::Key(k.clone()), v, at, out)),
        serde_json::Value::Array(a) => a.iter().enumerate().for_each(|(i, v)| visit(Seg::Index(i), v, at, out)),
        _ => {}
    }
}

fn toml_at<'a>(mut v: &'a mut toml::Value, path: &[Seg]) -> Option<&'a mut toml::Value> {
    for seg in path {
        v = match (seg, v) {
            (Seg::Key(k), toml::Value::Table(t)) => t.get_mut(k)?,
            (Seg::Index(i), toml::Value::Array(a)) => a.get_mut(*i)?,
            _ => return None,
        };
    }
    Some(v)
}

fn toml_get<'a>(mut v: &'a toml::Value, path: &[Seg]) -> Option<&'a toml::Value> {
    for seg in path {
        v = match (seg, v) {
            (Seg::Key(k), toml::Value::Table(t)) => t.get(k)?,
            (Seg::Index(i), toml::Value::Array(a)) => a.get(*i)?,
            _ => return None,
        };
    }
    Some(v)
}

fn json_get<'a>(mut v: &'a serde_json::Value, path: &[Seg]) -> Option<&'a serde_json::Value> {
    for seg in path {
        v = match seg {
            Seg::Key(k) => v.get(k)?,
            Seg::Index(i) => v.get(*i)?,
        };
    }
    Some(v)
}

fn json_at<'a>(mut v: &'a mut serde_json::Value, path: &[Seg]) -> Option<&'a mut serde_json::Value> {
    for seg in path {
        v = match (seg, v) {
            (Seg::Key(k), serde_json::Value::Object(m)) => m.get_mut(k)?,
            (Seg::Index(i), serde_json::Value::Array(a)) => a.get_mut(*i)?,
            _ => return None,
        };
    }
    Some(v)
}

/// A structured change on the parsed document; `None` when the text does not parse (an earlier
/// textual mutation broke it) or the change does not apply.
fn structured(text: &[u8], format: Format, m: &Mutation) -> Option<Vec<u8>> {
    let text = std::str::from_utf8(text).ok()?;
    match format {
        Format::Toml => {
            let mut doc = toml::Value::Table(text.parse::<toml::Table>().ok()?);
            let mut paths = Vec::new();
            toml_paths(&doc, &mut Vec::new(), &mut paths);
            match m {
                Mutation::Delete(n) if !paths.is_empty() => {
                    let path = &paths[n % paths.len()];
                    let (last, parent) = path.split_last()?;
                    match (toml_at(&mut doc, parent)?, last) {
                        (toml::Value::Table(t), Seg::Key(k)) => drop(t.remove(k)),
                        (toml::Value::Array(a), Seg::Index(i)) => drop(a.remove(*i)),
                        _ => return None,
                    }
                }
                Mutation::Replace(n, k) if !paths.is_empty() => {
                    let with = toml_replacements();
                    *toml_at(&mut doc, &paths[n % paths.len()])? = with[k % with.len()].clone();
                }
                Mutation::Scale(n, k) => {
                    let numbers: Vec<&Vec<Seg>> = paths
                        .iter()
                        .filter(|p| toml_get(&doc, p).is_some_and(|v| v.is_integer() || v.is_float()))
                        .collect();
                    let path = numbers.get(n % numbers.len().max(1))?.to_vec();
                    let factor = FACTORS[k % FACTORS.len()];
                    let v = toml_at(&mut doc, &path)?;
                    *v = match *v {
                        toml::Value::Integer(i) if (factor * i as f64).abs() < 9e18 && factor.fract() == 0.0 => {
                            toml::Value::Integer((factor * i as f64) as i64)
                        }
                        toml::Value::Integer(i) => toml::Value::Float(factor * i as f64),
                        toml::Value::Float(x) => toml::Value::Float(factor * x),
                        _ => return None,
                    };
                }
                _ => return None,
            }
            toml::to_string(&doc).ok().map(String::into_bytes)
        }
        Format::Json => {
            let mut doc: serde_json::Value = serde_json::from_str(text).ok()?;
            let mut paths = Vec::new();
            json_paths(&doc, &mut Vec::new(), &mut paths);
            match m {
                Mutation::Delete(n) if !paths.is_empty() => {
                    let path = &paths[n % paths.len()];
                    let (last, parent) = path.split_last()?;
                    match (json_at(&mut doc, parent)?, last) {
                        (serde_json::Value::Object(o), Seg::Key(k)) => drop(o.remove(k)),
                        (serde_json::Value::Array(a), Seg::Index(i)) => drop(a.remove(*i)),
                        _ => return None,
                    }
                }
                Mutation::Replace(n, k) if !paths.is_empty() => {
                    let with = json_replacements();
                    *json_at(&mut doc, &paths[n % paths.len()])? = with[k % with.len()].clone();
                }
                Mutation::Scale(n, k) => {
                    let numbers: Vec<&Vec<Seg>> = paths
                        .iter()
                        .filter(|p| json_get(&doc, p).is_some_and(serde_json::Value::is_number))
                        .collect();
                    let path = numbers.get(n % numbers.len().max(1))?.to_vec();
                    let v = json_at(&mut doc, &path)?;
                    let scaled = v.as_f64()? * FACTORS[k % FACTORS.len()];
                    *v = serde_json::json!(scaled);
                }
                Mutation::Duplicate(n) => {
                    let arrays: Vec<&Vec<Seg>> = paths
                        .iter()
                        .filter(|p| json_get(&doc, p).is_some_and(|v| v.as_array().is_some_and(|a| !a.is_empty())))
                        .collect();
                    if arrays.is_empty() {
                        return None;
                    }
                    let array = json_at(&mut doc, arrays[n % arrays.len()])?.as_array_mut()?;
                    array.push(array[n % array.len()].clone());
                }
                _ => return None,
            }
            serde_json::to_string_pretty(&doc).ok().map(String::into_bytes)
        }
    }
}

/// Repeats a TOML table header with its block (a duplicate `[table]`, one more `[[entry]]`), or
/// any line.
fn duplicate_text(text: &[u8], n: usize) -> Vec<u8> {
    let lines: Vec<&[u8]> = text.split_inclusive(|b| *b == b'\n').collect();
    if lines.is_empty() {
        return text.to_vec();
    }
    let headers: Vec<usize> = (0..lines.len())
        .filter(|&i| lines[i].trim_ascii_start().starts_with(b"["))
        .collect();
    let (from, to) = if !headers.is_empty() && n % 2 == 0 {
        let start = headers[(n / 2) % headers.len()];
        let end = headers.iter().copied().find(|&h| h > start).unwrap_or(lines.len());
        (start, end)
    } else {
        let i = n % lines.len();
        (i, i + 1)
    };
    let mut out: Vec<u8> = lines.concat();
    if !out.ends_with(b"\n") {
        out.push(b'\n');
    }
    out.extend(lines[from..to].concat());
    out
}

fn apply(text: &[u8], format: Format, plan: &[Mutation]) -> Vec<u8> {
    let mut bytes = text.to_vec();
    for m in plan {
        bytes = match m {
            Mutation::Delete(_) | Mutation::Replace(..) | Mutation::Scale(..) => {
                structured(&bytes, format, m).unwrap_or(bytes)
            }
            Mutation::Duplicate(n) => match format {
                Format::Toml => duplicate_text(&bytes, *n),
                Format::Json => structured(&bytes, format, m).unwrap_or_else(|| duplicate_text(&bytes, *n)),
            },
            Mutation::Truncate(n) => {
                bytes.truncate(n % (bytes.len() + 1));
                bytes
            }
            Mutation::Garbage(n, garbage) => {
                let at = n % (bytes.len() + 1);
                bytes.splice(at..at, garbage.iter().copied());
                bytes
            }
        };
    }
    bytes
}

// ------------------------------------------------------------------------------ the runs

/// A deterministic runner with the target's budget.
fn runner() -> TestRunner {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|n| n.parse().ok())
        .unwrap_or(CASES);
    let config = Config {
        cases,
        failure_persistence: None,
        // A failure reports within a minute, shrunk as far as that allows.
        max_shrink_iters: 4096,
        max_shrink_time: 60_000,
        ..Config::default()
    };
    TestRunner::new_with_rng(config, TestRng::deterministic_rng(RngAlgorithm::ChaCha))
}

/// Counts of one target, printed at its end.
#[derive(Default)]
struct Tally {
    tried: Cell<u32>,
    accepted: Cell<u32>,
}

impl Tally {
    fn count(&self, accepted: bool) {
        self.tried.set(self.tried.get() + 1);
        self.accepted.set(self.accepted.get() + u32::from(accepted));
    }

    fn report(&self, target: &str) {
        let (tried, accepted) = (self.tried.get(), self.accepted.get());
        eprintln!(
            "fuzz {target}: {tried} inputs tried, {accepted} accepted, {} refused",
            tried - accepted
        );
        assert!(tried > 0, "{target}: no input tried");
    }
}

/// The second property: the message names the file (`origin`) and the field or key, or the line
/// of a syntax error (or says it cannot read the file).
fn names_where(message: &str, origin: &str) -> Result<(), TestCaseError> {
    let said_where = ["field `", "line ", "cannot read"].iter().any(|w| message.contains(w));
    if message.contains(origin) && said_where {
        Ok(())
    } else {
        Err(TestCaseError::fail(format!(
            "the error does not name {origin} and the field or line: {message}"
        )))
    }
}

fn lossy(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn read(path: &str) -> Vec<u8> {
    std::fs::read(Path::new(REPO).join(path)).unwrap()
}

/// A fresh directory for one target.
fn scratch(target: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("valveless-fuzz-{target}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Uses an accepted scenario as a run would: draws two episodes and steps the first.
fn exercise(scenario: &Scenario) -> Result<(), TestCaseError> {
    for seed in [1, u64::MAX] {
        match scenario.sample(seed) {
            Ok(episode) if seed == 1 && episode.period_count() <= 20_000 => {
                let mut env = Env::new(episode);
                for _ in 0..3 {
                    if env.step(&Command::default()).is_err() {
                        break;
                    }
                }
            }
            Ok(_) => {}
            Err(e) => names_where(&e.to_string(), &scenario.origin)?,
        }
    }
    Ok(())
}

#[test]
fn preset_files_never_panic_and_every_error_names_file_and_field() {
    let files: Vec<(String, Vec<u8>)> = config::preset_names()
        .iter()
        .map(|name| {
            let path = format!("env/presets/{name}.toml");
            let text = read(&path);
            (path, text)
        })
        .collect();
    let tally = Tally::default();
    runner()
        .run(&(0..files.len(), plan()), |(k, plan)| {
            let (origin, text) = &files[k];
            match config::parse_preset(&lossy(&apply(text, Format::Toml, &plan)), origin) {
                Ok(params) => {
                    tally.count(true);
                    prop_assert!(config::validate(&params, origin).is_ok(), "accepted but invalid");
                    let mut plant = Plant::new(params, params.cylinder.stroke_m / 2.0);
                    plant.advance(&Command::default(), 0.02);
                }
                Err(e) => {
                    tally.count(false);
                    names_where(&e.to_string(), origin)?;
                }
            }
            Ok(())
        })
        .unwrap();
    tally.report("preset files");
}

#[test]
fn scenario_files_never_panic_and_every_error_names_file_and_field() {
    let files: Vec<(String, Vec<u8>)> = Scenario::builtin_names()
        .iter()
        .map(|name| {
            let path = format!("env/scenarios/{name}.toml");
            let text = read(&path);
            (path, text)
        })
        .collect();
    let dir = scratch("scenarios");
    let tally = Tally::default();
    runner()
        .run(&(0..files.len(), plan(), any::<bool>()), |(k, plan, from_file)| {
            let (name, text) = &files[k];
            let mutated = apply(text, Format::Toml, &plan);
            // Half of the inputs go through a file, raw bytes and all (invalid UTF-8 included).
            let (result, origin) = if from_file {
                let path = dir.join(format!("{k}.toml"));
                std::fs::write(&path, &mutated).unwrap();
                (Scenario::from_file(&path), path.display().to_string())
            } else {
                (Scenario::from_toml_str(&lossy(&mutated), name), name.clone())
            };
            match result {
                Ok(scenario) => {
                    tally.count(true);
                    exercise(&scenario)?;
                }
                Err(e) => {
                    tally.count(false);
                    names_where(&e.to_string(), &origin)?;
                }
            }
            Ok(())
        })
        .unwrap();
    std::fs::remove_dir_all(&dir).ok();
    tally.report("scenario files");
}

#[test]
fn suite_files_never_panic_and_every_error_names_file_scenario_and_field() {
    let suites = Path::new(REPO).join("benchmarks/suites");
    let files: Vec<(String, Vec<u8>)> = Suite::builtin_names()
        .iter()
        .map(|name| {
            let path = format!("benchmarks/suites/{name}.toml");
            let text = read(&path);
            (path, text)
        })
        .collect();
    let tally = Tally::default();
    runner()
        .run(&(0..files.len(), plan()), |(k, plan)| {
            let (origin, text) = &files[k];
            match Suite::parse(&lossy(&apply(text, Format::Toml, &plan)), origin, Some(&suites)) {
                Ok(suite) => {
                    tally.count(true);
                    for s in suite.scenarios.iter().step_by(7) {
                        exercise(&s.scenario)?;
                    }
                }
                Err(e) => {
                    tally.count(false);
                    names_where(&e.to_string(), origin)?;
                }
            }
            Ok(())
        })
        .unwrap();
    tally.report("suite files");
}

/// A suite that adds overrides and sweeps on top of a scenario file (`base.toml`), both mutated:
/// what a suite reads from a file it does not own.
const SUITE_ON_A_FILE: &str = r#"schema = "valveless.suite/1"
name = "on-a-file"
version = "1.0.0"
description = "overrides and sweeps on top of a scenario file"

[[scenarios]]
name = "heavy"
scenario = "base.toml"
[scenarios.overrides.load]
added_mass = { value = 61.2, unit = "kg", source = "suite" }
[scenarios.overrides.sensors]
delay_periods = { value = 1, unit = "1", source = "suite" }

[[sweeps]]
name = "delay"
scenario = "heavy"
randomize = "delay_periods"
values = [0, 2]

[[sweeps]]
name = "beta"
scenario = "base.toml"
field = "fluid.bulk_modulus"
unit = "Pa"
values = { from = 3.0e8, to = 6.0e8, count = 2 }
"#;

#[test]
fn suites_on_top_of_a_scenario_file_never_panic_and_name_where() {
    let bases: Vec<Vec<u8>> = Scenario::builtin_names()
        .iter()
        .map(|n| Scenario::builtin_text(n).unwrap().as_bytes().to_vec())
        .collect();
    let dir = scratch("suite-on-a-file");
    let suite_path = dir.join("suite.toml");
    let origin = suite_path.display().to_string();
    let tally = Tally::default();
    runner()
        .run(
            &(0..bases.len(), plan(), proptest::option::of(plan())),
            |(k, base_plan, suite_plan)| {
                std::fs::write(dir.join("base.toml"), apply(&bases[k], Format::Toml, &base_plan)).unwrap();
                let suite = match &suite_plan {
                    Some(plan) => apply(SUITE_ON_A_FILE.as_bytes(), Format::Toml, plan),
                    None => SUITE_ON_A_FILE.as_bytes().to_vec(),
                };
                std::fs::write(&suite_path, suite).unwrap();
                match Suite::load(&origin) {
                    Ok(suite) => {
                        tally.count(true);
                        for s in &suite.scenarios {
                            exercise(&s.scenario)?;
                        }
                    }
                    Err(e) => {
                        tally.count(false);
                        names_where(&e.to_string(), &origin)?;
                    }
                }
                Ok(())
            },
        )
        .unwrap();
    std::fs::remove_dir_all(&dir).ok();
    tally.report("suites on a scenario file");
}

/// A results file as `valveless bench --json` writes it, for a two-second suite.
fn real_results(dir: &Path) -> Vec<u8> {
    let suite = dir.join("short.toml");
    std::fs::write(
        &suite,
        r#"schema = "valveless.suite/1"
name = "short"
version = "1.0.0"
description = "two seconds of two scenarios"
[[scenarios]]
name = "hold"
[scenarios.definition]
name = "hold"
description = "hold mid-stroke"
thesis = "—"
preset = "testbed"
control_rate_hz = 50.0
duration_s = 2.0
initial_position_m = 0.25
[scenarios.definition.reference]
kind = "hold"
position_m = 0.3
[[scenarios]]
name = "randomized"
scenario = "randomized"
"#,
    )
    .unwrap();
    let json = dir.join("results.json");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_valveless"))
        .args([
            "bench",
            "--quiet",
            "--controllers",
            "p,pd+vl",
            "--seeds",
            "2",
            "--threads",
            "1",
        ])
        .arg("--suite")
        .arg(&suite)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::read(&json).unwrap()
}

#[test]
fn results_files_never_panic_and_every_error_names_file_and_field_or_line() {
    let dir = scratch("results");
    let real = real_results(&dir);
    let origin = "results.json";
    let tally = Tally::default();
    runner()
        .run(&plan(), |plan| {
            match Results::from_json_str(&lossy(&apply(&real, Format::Json, &plan)), origin) {
                Ok(results) => {
                    tally.count(true);
                    let files = [("a.json".to_owned(), results.clone()), ("b.json".to_owned(), results)];
                    let (runs, order) = merge_results(&files).map_err(|e| TestCaseError::fail(e.to_string()))?;
                    let rows = rank_with(&runs, &order);
                    leaderboard_markdown(&rows);
                    valveless_bench::bench::scenario_markdown(&rows);
                    runs_csv(&runs);
                }
                Err(e) => {
                    tally.count(false);
                    names_where(&e.to_string(), origin)?;
                }
            }
            Ok(())
        })
        .unwrap();
    std::fs::remove_dir_all(&dir).ok();
    tally.report("results files");
}

/// Controller specs to mutate; `{policy}` stands for a learned policy's export directory.
const SPECS: &[&str] = &[
    "adaptive+vl",
    "pd",
    "p+vl",
    "hybrid+vl",
    "sp",
    "vl-pump",
    "policy:{policy}",
    "all",
];

/// Text a spec may gain.
const SPEC_SNIPPETS: &[&str] = &["+", ",", " ", ":", "/", "\0", "é", "..", "policy:", "+vl", "all", "+pd"];

#[derive(Clone, Debug)]
enum SpecEdit {
    Insert(usize, usize),
    Delete(usize, usize),
    Truncate(usize),
    Repeat,
}

fn spec_edit() -> impl Strategy<Value = SpecEdit> {
    prop_oneof![
        (any::<usize>(), any::<usize>()).prop_map(|(at, k)| SpecEdit::Insert(at, k)),
        (any::<usize>(), 1usize..4).prop_map(|(at, n)| SpecEdit::Delete(at, n)),
        any::<usize>().prop_map(SpecEdit::Truncate),
        Just(SpecEdit::Repeat),
    ]
}

fn edit_spec(spec: &str, edits: &[SpecEdit]) -> String {
    let mut chars: Vec<char> = spec.chars().collect();
    for e in edits {
        match e {
            SpecEdit::Insert(at, k) => {
                let at = at % (chars.len() + 1);
                let snippet = SPEC_SNIPPETS[k % SPEC_SNIPPETS.len()];
                chars.splice(at..at, snippet.chars());
            }
            SpecEdit::Delete(at, n) => {
                let at = at % (chars.len() + 1);
                chars.drain(at..(at + n).min(chars.len()));
            }
            SpecEdit::Truncate(at) => chars.truncate(at % (chars.len() + 1)),
            SpecEdit::Repeat => {
                let copy = chars.clone();
                chars.push('+');
                chars.extend(copy);
            }
        }
    }
    chars.into_iter().collect()
}

/// Where a controller error says it is: the controller (or the list) and, for a policy, its
/// export.
fn names_the_controller(message: &str) -> Result<(), TestCaseError> {
    if ["controller `", "controllers `", "policy export `"]
        .iter()
        .any(|w| message.contains(w))
    {
        Ok(())
    } else {
        Err(TestCaseError::fail(format!(
            "the error does not name the controller: {message}"
        )))
    }
}

#[test]
fn controller_specs_and_configs_never_panic_and_every_error_names_the_controller() {
    let policy = Path::new(REPO).join("policies/ppo-vl").display().to_string();
    let prior = config::preset("testbed").unwrap();
    // The configuration the registry gives `pd`, written as a user would pass it.
    let pd_config = valveless_controllers::make("pd", &prior, &serde_json::Value::Null)
        .unwrap()
        .config();
    let pd_text = serde_json::to_vec_pretty(&pd_config).unwrap();
    let tally = Tally::default();
    runner()
        .run(
            &(0..SPECS.len(), vec(spec_edit(), 0..3), proptest::option::of(plan())),
            |(k, edits, config_plan)| {
                let spec = edit_spec(&SPECS[k].replace("{policy}", &policy), &edits);
                let listed = resolve_controllers(&spec);
                if let Err(e) = &listed {
                    names_the_controller(&e.to_string())?;
                }
                let config = match &config_plan {
                    Some(plan) => serde_json::from_slice(&apply(&pd_text, Format::Json, plan)).ok(),
                    None => Some(serde_json::Value::Null),
                };
                let Some(config) = config else {
                    tally.count(false);
                    return Ok(());
                };
                match valveless_controllers::make(&spec, &prior, &config) {
                    Ok(mut c) => {
                        tally.count(true);
                        let episode = Scenario::builtin("extend-retract").unwrap().sample(1).unwrap();
                        let mut env = Env::new(episode);
                        let o = *env.observation();
                        let command = c.update(&o.measurement, &o.reference, env.period_s());
                        let _ = env.step(&command);
                    }
                    Err(e) => {
                        tally.count(false);
                        names_the_controller(&e.to_string())?;
                    }
                }
                Ok(())
            },
        )
        .unwrap();
    tally.report("controller specs");
}

#[test]
fn policy_exports_never_panic_and_every_error_names_the_export_file() {
    let source = Path::new(REPO).join("policies/ppo-vl");
    let manifest = std::fs::read(source.join("manifest.json")).unwrap();
    let weights = std::fs::read(source.join("policy.safetensors")).unwrap();
    let dir = scratch("policy");
    let spec = format!("policy:{}", dir.display());
    let prior = config::preset("testbed").unwrap();
    let tally = Tally::default();
    runner()
        .run(&(plan(), any::<bool>()), |(plan, weights_too)| {
            std::fs::write(dir.join("manifest.json"), apply(&manifest, Format::Json, &plan)).unwrap();
            let mutated_weights = if weights_too {
                // A file cut short or with bytes inserted: the header or the tensors break.
                let mut w = weights.clone();
                for m in &plan {
                    if let Mutation::Truncate(n) | Mutation::Garbage(n, _) = m {
                        w.truncate(n % (w.len() + 1));
                    }
                }
                w
            } else {
                weights.clone()
            };
            std::fs::write(dir.join("policy.safetensors"), mutated_weights).unwrap();
            match valveless_controllers::make(&spec, &prior, &serde_json::Value::Null) {
                Ok(mut c) => {
                    tally.count(true);
                    let episode = Scenario::builtin("extend-retract").unwrap().sample(1).unwrap();
                    let env = Env::new(episode);
                    let o = *env.observation();
                    c.update(&o.measurement, &o.reference, env.period_s());
                }
                Err(e) => {
                    tally.count(false);
                    let message = e.to_string();
                    prop_assert!(
                        message.contains(&dir.display().to_string()) && message.contains("policy export `"),
                        "the error does not name the export: {message}"
                    );
                }
            }
            Ok(())
        })
        .unwrap();
    std::fs::remove_dir_all(&dir).ok();
    tally.report("policy exports");
}
