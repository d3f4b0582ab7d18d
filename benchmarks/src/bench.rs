//! Running a suite: every (controller, scenario, seed) in parallel, scored and ranked
//! (DESIGN §6; `valveless bench`).
//!
//! **Failure.** A run fails — recorded with its reason, scored 0, and the benchmark goes on —
//! when the controller returns a non-finite command, when the true state becomes non-finite,
//! when it hits a safety limit (a relief valve opens, a line cavitates or the rod reaches an end
//! stop: [`valveless_env::plant::StepEvents`]), or when it diverges (|x_d − x| above
//! [`DIVERGENCE_M`]).
//!
//! **Score** (higher is better, 0…100), per run:
//!
//! ```text
//! score = 100 · exp(−rms_error_m / SCORE_ERROR_SCALE_M)   tracking
//!             · (1/2 if oscillation)                      the limit cycle of Tables 5.2/5.3
//!             · (4/5 if not efficient)                    no port held at charge pressure
//!             · S(command_chatter_per_s / command_chatter_allowance_per_s)   actuator wear
//! S(x) = 1 for x ≤ 1,   S(x) = x / (x² − x + 1) for x > 1
//! ```
//!
//! and 0 for a failed run. The smoothness factor S ([`smoothness_factor`]) is 1 for any command
//! whose travel above the pump's bandwidth stays within the allowance: that of a full-scale sine
//! at the pump's corner frequency plus what the reference itself demands of the pump
//! ([`crate::metrics`], "Command chatter"). It leaves the allowance with zero slope (no cliff),
//! is 1/2 at x = (3 + √5)/2 ≈ 2.6 and falls as 1/x beyond: a command that travels k times the
//! allowance, and so wears the solenoids, the spool and the swash plate k times as fast as a
//! command the pump follows, keeps about 1/k of its score. Every controller is judged alike, by
//! its recorded command against the true pump of its episode.
//!
//! A controller's score is the mean over all its runs (every scenario and seed weighs the same);
//! its scenario scores are the means over seeds. Ties (equal scores to 1e-9) share a rank,
//! listed by name. Each row also carries the score's 95% confidence interval, the interquartile
//! mean (IQM) with its interval, and the probability that the controller beats the best
//! classical (not learned) controller, all over seeds with scenarios as strata
//! ([`crate::statistics`]). Compute times are measured apart and never enter the score, so results other
//! than `compute_ns_per_update` are identical on any thread count.

use crate::error::BenchError;
use crate::metrics::{Metrics, compute};
use crate::runner::run_episode;
use crate::statistics::{self, ScoreMatrix};
use crate::suite::{Suite, SuiteInfo};
use crate::trace::Trace;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use valveless_controllers::{controller_names, make};
use valveless_env::scenario::Scenario;

/// Tracking error scale of the score [m]: an RMS error of 20 mm scores 100/e ≈ 37.
pub const SCORE_ERROR_SCALE_M: f64 = 0.02;
/// Tracking error beyond which a run counts as diverged [m].
pub const DIVERGENCE_M: f64 = 0.25;
/// Schema identifier of result files.
pub const RESULTS_SCHEMA: &str = "valveless.results/2";
/// The schema before the leaderboard's interval estimates; such files still read, their rows
/// ranked again from their runs (which gives the same ranks and scores, and the estimates).
pub const RESULTS_SCHEMA_V1: &str = "valveless.results/1";

/// One (controller, scenario, seed) run.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RunResult {
    /// Controller spec, e.g. `"p+vl"`.
    pub controller: String,
    /// Scenario name within the suite.
    pub scenario: String,
    /// Episode seed.
    pub seed: u64,
    /// The metrics (of the part that ran, for a failed run).
    pub metrics: Metrics,
    /// Whether the run failed.
    pub failed: bool,
    /// Why it failed (or, for a run that is not applicable, why not).
    pub failure: Option<String>,
    /// The run's score (0 if failed).
    pub score: f64,
    /// The controller needs hardware the scenario's circuit lacks (`vl` without flow-control
    /// valves): the cell is listed, neither scored nor failed.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub not_applicable: bool,
}

/// One leaderboard row.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LeaderboardRow {
    /// Rank, 1 = best; equal scores share a rank.
    pub rank: usize,
    /// Controller spec.
    pub controller: String,
    /// Mean score over its runs.
    pub score: f64,
    /// Mean RMS tracking error over its runs that did not fail [m].
    pub mean_rms_error_m: f64,
    /// Mean command chatter over its runs that did not fail [1/s] ([`Metrics`]).
    #[serde(default)]
    pub mean_command_chatter_per_s: f64,
    /// Runs whose command chatter exceeds the pump's allowance (smoothness factor below 1).
    #[serde(default)]
    pub chattering_runs: usize,
    /// Runs that failed.
    pub failed_runs: usize,
    /// Runs with pressure oscillation.
    pub oscillating_runs: usize,
    /// Total runs scored (the not-applicable ones aside).
    pub runs: usize,
    /// Runs not applicable: the controller needs hardware the circuit lacks.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub not_applicable_runs: usize,
    /// Scenarios whose every run was not applicable, in suite order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub not_applicable_scenarios: Vec<String>,
    /// Median controller update time over its runs [ns] (measured, not part of the score).
    pub compute_ns_per_update: f64,
    /// Mean score per scenario, in suite order.
    pub scenario_scores: Vec<(String, f64)>,
    /// 95% stratified-bootstrap confidence interval of `score`, [low, high]
    /// ([`crate::statistics`]).
    pub score_ci95: [f64; 2],
    /// Interquartile mean of its runs' scores.
    pub iqm: f64,
    /// 95% confidence interval of `iqm`, [low, high].
    pub iqm_ci95: [f64; 2],
    /// The best classical entry (see [`is_learned`]), which `probability_of_improvement` is over.
    pub improvement_baseline: Option<String>,
    /// Probability that a run of this entry scores higher than one of `improvement_baseline` on
    /// the same scenario, averaged over scenarios; `None` for the baseline itself (or without
    /// one).
    pub probability_of_improvement: Option<f64>,
    /// 95% confidence interval of `probability_of_improvement`, [low, high].
    pub probability_of_improvement_ci95: Option<[f64; 2]>,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// A results file (`--json`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Results {
    /// [`RESULTS_SCHEMA`].
    pub schema: String,
    /// Version of the tool that produced it.
    pub tool_version: String,
    /// The suite that ran.
    pub suite: SuiteInfo,
    /// The seeds of every (controller, scenario).
    pub seeds: Vec<u64>,
    /// Preset of each scenario, in suite order: a built-in name, or a file's path (with its
    /// FNV-1a checksum when the whole suite ran on it, `valveless bench --preset FILE`).
    pub presets: Vec<(String, String)>,
    /// Every run.
    pub runs: Vec<RunResult>,
    /// The ranking.
    pub leaderboard: Vec<LeaderboardRow>,
    /// Wall time of the run [s] (measured, not reproducible).
    pub wall_time_s: f64,
}

impl Results {
    /// Reads a results file (`valveless bench --json`).
    pub fn load(path: &std::path::Path) -> Result<Self, BenchError> {
        let text = std::fs::read_to_string(path).map_err(|e| BenchError::io(path, "read", e))?;
        Self::from_json_str(&text, &path.display().to_string())
    }

    /// Parses a results file; `origin` names it in errors. A file of another schema is refused
    /// by its `schema` before anything else is read; any other error names the field (`runs[3].
    /// metrics.rms_error_m`) or, for broken JSON, the line and column.
    pub fn from_json_str(text: &str, origin: &str) -> Result<Self, BenchError> {
        let bad = |reason: String| BenchError::Results {
            origin: origin.into(),
            reason,
        };
        let mut value: serde_json::Value = serde_json::from_str(text).map_err(|e| bad(format!("not JSON: {e}")))?;
        let v1 = match value.get("schema") {
            Some(serde_json::Value::String(s)) if s == RESULTS_SCHEMA => false,
            Some(serde_json::Value::String(s)) if s == RESULTS_SCHEMA_V1 => true,
            Some(other) => {
                return Err(bad(format!(
                    "field `schema` = {other}: expected \"{RESULTS_SCHEMA}\" (or \"{RESULTS_SCHEMA_V1}\")"
                )));
            }
            None => {
                return Err(bad(format!(
                    "missing field `schema`: not a results file ({RESULTS_SCHEMA})"
                )));
            }
        };
        if let (true, Some(rows)) = (v1, value.get_mut("leaderboard")) {
            // Ranked again below; the old rows lack the estimates.
            *rows = serde_json::Value::Array(Vec::new());
        }
        let mut results: Self = serde_path_to_error::deserialize(value).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            if path == "." {
                bad(format!("not a results file: {inner}"))
            } else {
                bad(format!("field `{path}`: {inner}"))
            }
        })?;
        if v1 {
            let order: Vec<String> = results.presets.iter().map(|(s, _)| s.clone()).collect();
            results.leaderboard = rank_with(&results.runs, &order);
            results.schema = RESULTS_SCHEMA.into();
        }
        Ok(results)
    }
}

/// Merges result files in order for one ranking: a later file's run replaces an earlier run of
/// the same (controller, scenario, seed); the scenario order is that of first appearance. Files
/// of different suites or suite versions are refused (they ran other scenarios or another
/// plant).
pub fn merge_results(files: &[(String, Results)]) -> Result<(Vec<RunResult>, Vec<String>), BenchError> {
    let mut runs: Vec<RunResult> = Vec::new();
    let mut order: Vec<String> = Vec::new();
    let Some((first, expected)) = files.first() else {
        return Ok((runs, order));
    };
    for (path, r) in files {
        if (&r.suite.name, &r.suite.version) != (&expected.suite.name, &expected.suite.version) {
            return Err(BenchError::MixedSuites {
                path: path.clone(),
                suite: format!("`{}` v{}", r.suite.name, r.suite.version),
                first: first.clone(),
                first_suite: format!("`{}` v{}", expected.suite.name, expected.suite.version),
                tool: env!("CARGO_PKG_VERSION"),
            });
        }
        for (scenario, _) in &r.presets {
            if !order.contains(scenario) {
                order.push(scenario.clone());
            }
        }
        for run in &r.runs {
            runs.retain(|x| !(x.controller == run.controller && x.scenario == run.scenario && x.seed == run.seed));
            runs.push(run.clone());
        }
    }
    Ok((runs, order))
}

/// Most seeds one benchmark runs per (controller, scenario) (a guard against a typo such as
/// `--seeds 1..10000000`).
pub const MAX_SEEDS: usize = 100_000;

/// The seeds of `--seeds`: a count `n` (seeds 1…n), an inclusive range `a..b` (also written
/// `a..=b`: a, a + 1, …, b) or a comma-separated list of seeds and ranges (`1,7,9`, `1..3,9`).
/// An error ([`BenchError::Seeds`]) names the offending part and the rule it breaks (a count of
/// 0, an empty bound, a reversed range, something that is not a whole number, a seed given
/// twice, more than [`MAX_SEEDS`]); the command line adds the flag and the whole value.
pub fn parse_seeds(text: &str) -> Result<Vec<u64>, BenchError> {
    let text = text.trim();
    let bad = |part: &str, reason: String| BenchError::Seeds {
        part: if part.trim().is_empty() {
            text.to_owned()
        } else {
            part.trim().to_owned()
        },
        reason,
    };
    let number = |s: &str, item: &str| -> Result<u64, BenchError> {
        let s = s.trim();
        if s.is_empty() {
            return Err(bad(item, "a seed or range bound is missing".into()));
        }
        s.parse::<u64>()
            .map_err(|_| bad(s, format!("not a seed (a whole number 0…{})", u64::MAX)))
    };
    let too_many = || bad(text, format!("more than {MAX_SEEDS} seeds"));
    if !text.contains([',', '.']) {
        let count = number(text, text)?;
        if count == 0 {
            return Err(bad(
                text,
                "a count must be at least 1 (a range such as 0..4 starts at 0)".into(),
            ));
        }
        if count > MAX_SEEDS as u64 {
            return Err(too_many());
        }
        return Ok((1..=count).collect());
    }
    let mut seeds: Vec<u64> = Vec::new();
    for item in text.split(',') {
        let (from, to) = match item.split_once("..") {
            Some((from, to)) => {
                let (from, to) = (
                    number(from, item)?,
                    number(to.trim_start().strip_prefix('=').unwrap_or(to), item)?,
                );
                if to < from {
                    return Err(bad(
                        item,
                        format!("the range is reversed (ranges are inclusive and go up: {to}..{from})"),
                    ));
                }
                (from, to)
            }
            None => {
                let seed = number(item, item)?;
                (seed, seed)
            }
        };
        if to - from >= (MAX_SEEDS - seeds.len()) as u64 {
            return Err(too_many());
        }
        seeds.extend(from..=to);
    }
    let mut sorted = seeds.clone();
    sorted.sort_unstable();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(bad(&w[0].to_string(), "the seed is given twice".into()));
    }
    Ok(seeds)
}

/// The seeds in words for report headers: `1…5` when they are consecutive, else the list.
pub fn describe_seeds(seeds: &[u64]) -> String {
    match (seeds.first(), seeds.last()) {
        (Some(first), Some(last)) if seeds.len() > 2 && seeds.windows(2).all(|w| w[1] == w[0] + 1) => {
            format!("{first}…{last}")
        }
        _ => seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(", "),
    }
}

/// Expands `all` and checks every controller of the comma-separated `list` up front (each is
/// built once for the testbed prior: an unknown name or an unreadable policy export is an
/// error here, not a failed run).
pub fn resolve_controllers(list: &str) -> Result<Vec<String>, BenchError> {
    let mut out = Vec::new();
    for spec in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        if spec == "all" {
            out.extend(classical_controllers());
            continue;
        }
        let prior = valveless_env::config::preset("testbed")?;
        make(spec, &prior, &serde_json::Value::Null)?;
        out.push(spec.to_owned());
    }
    out.dedup();
    if out.is_empty() {
        return Err(BenchError::NoControllers { list: list.into() });
    }
    Ok(out)
}

/// For each learned policy among `controllers` (`policy:<dir>`, alone or composed) whose
/// manifest lists episode seeds it trained or was selected on (`training.training_seed_roots`,
/// `training.evaluation_seeds`) among `seeds`, a warning naming them: a fair comparison ranks a
/// policy on seeds disjoint from its training.
pub fn seed_overlap_warnings(controllers: &[String], seeds: &[u64]) -> Vec<String> {
    let mut warnings = Vec::new();
    for spec in controllers {
        for part in spec.split('+').filter_map(|p| p.trim().strip_prefix("policy:")) {
            let Ok(policy) = valveless_controllers::policy::Policy::load(part) else {
                continue;
            };
            let training = &policy.manifest().training;
            let used: Vec<u64> = ["training_seed_roots", "evaluation_seeds"]
                .iter()
                .filter_map(|key| training.get(*key).and_then(|v| v.as_array()))
                .flatten()
                .filter_map(|v| v.as_u64())
                .filter(|s| seeds.contains(s))
                .collect();
            if !used.is_empty() {
                warnings.push(format!(
                    "warning: `policy:{part}` trained or was selected on seeds {used:?} that this run ranks it on; \
                     rank it on other seeds (e.g. --seeds 101..105)"
                ));
            }
        }
    }
    warnings
}

/// Controllers that only act as inner loops (valves or a pump correction), ranked composed.
pub const INNER_LOOPS: [&str; 2] = ["vl", "vl-pump"];

/// The registered classical controllers as the leaderboard ranks them: each outer loop alone
/// and with the `vl` inner loop.
pub fn classical_controllers() -> Vec<String> {
    let names = controller_names();
    let outer: Vec<&str> = names.iter().copied().filter(|n| !INNER_LOOPS.contains(n)).collect();
    outer
        .iter()
        .map(|n| n.to_string())
        .chain(outer.iter().map(|n| format!("{n}+vl")))
        .collect()
}

/// Runs every (controller, scenario, seed) of `suite` in parallel; `progress` is called after
/// each finished run with (done, total).
pub fn run_suite(
    suite: &Suite,
    controllers: &[String],
    seeds: &[u64],
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Results {
    let started = std::time::Instant::now();
    let jobs: Vec<(&String, usize, u64)> = controllers
        .iter()
        .flat_map(|c| (0..suite.scenarios.len()).flat_map(move |s| seeds.iter().map(move |&seed| (c, s, seed))))
        .collect();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let runs: Vec<RunResult> = jobs
        .par_iter()
        .map(|&(controller, s, seed)| {
            let result = run_one(suite, controller, s, seed);
            progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1, jobs.len());
            result
        })
        .collect();
    let leaderboard = rank(&runs, suite);
    Results {
        schema: RESULTS_SCHEMA.into(),
        tool_version: env!("CARGO_PKG_VERSION").into(),
        suite: suite.info(),
        seeds: seeds.to_vec(),
        presets: suite
            .scenarios
            .iter()
            .map(|s| {
                let preset = match (&s.scenario.plant, &suite.preset_file) {
                    (_, Some(file)) => format!("{} (fnv1a-64 {})", file.path, file.fnv1a_64),
                    (valveless_env::scenario::PlantSource::Preset(p), None) => p.clone(),
                    (valveless_env::scenario::PlantSource::File(f), None) => f.display().to_string(),
                };
                (s.name.clone(), preset)
            })
            .collect(),
        runs,
        leaderboard,
        wall_time_s: started.elapsed().as_secs_f64(),
    }
}

/// One run, never panicking on a controller's or scenario's failure.
pub fn run_one(suite: &Suite, controller: &str, scenario_index: usize, seed: u64) -> RunResult {
    let s = &suite.scenarios[scenario_index];
    run_scenario(&s.name, &s.scenario, controller, seed).0
}

/// The run of `controller` on `scenario` (named `name` in the result) for episode `seed`, and
/// its trace (none if the episode or the controller could not be built); failures are recorded
/// in the result, never panics.
pub fn run_scenario(name: &str, scenario: &Scenario, controller: &str, seed: u64) -> (RunResult, Option<Trace>) {
    run_scenario_with(name, scenario, controller, &serde_json::Value::Null, seed)
}

/// [`run_scenario`] with the controller built from `config` (its JSON configuration, as
/// [`make`] takes it; `Null` for the registry defaults): the same episode, metrics, failure rule
/// and score, e.g. for tuning a controller's gains.
pub fn run_scenario_with(
    name: &str,
    scenario: &Scenario,
    controller: &str,
    config: &serde_json::Value,
    seed: u64,
) -> (RunResult, Option<Trace>) {
    let mut result = RunResult {
        controller: controller.into(),
        scenario: name.into(),
        seed,
        metrics: Metrics::default(),
        failed: true,
        failure: None,
        score: 0.0,
        not_applicable: false,
    };
    let episode = match scenario.sample(seed) {
        Ok(e) => e,
        Err(e) => {
            result.failure = Some(format!("scenario: {e}"));
            return (result, None);
        }
    };
    let params = episode.params;
    let mut c = match make(controller, &episode.nominal, config) {
        Ok(c) => c,
        Err(e @ valveless_controllers::ControllerError::UnsupportedCircuit { .. }) => {
            result.failed = false;
            result.not_applicable = true;
            result.failure = Some(format!("not applicable: {e}"));
            return (result, None);
        }
        Err(e) => {
            result.failure = Some(e.to_string());
            return (result, None);
        }
    };
    let run = run_episode(episode, c.as_mut());
    let energy = *run.env.plant().energy();
    let events = *run.env.plant().event_counts();
    result.metrics = compute(&run.trace, &energy, &events, &params);
    result.failure = run.failure.or_else(|| failure_of(&run.trace, &result.metrics));
    result.failed = result.failure.is_some();
    result.score = if result.failed { 0.0 } else { score(&result.metrics) };
    (result, Some(run.trace))
}

/// Why a completed run counts as failed, if it does (see the module docs).
pub fn failure_of(trace: &Trace, m: &Metrics) -> Option<String> {
    if let Some(row) = trace
        .rows
        .iter()
        .find(|r| !(r.position_m.is_finite() && r.pressure_a_pa.is_finite() && r.pressure_b_pa.is_finite()))
    {
        return Some(format!("non-finite state at t = {:.2} s", row.time_s));
    }
    if m.safety_events > 0 {
        return Some(format!(
            "safety limit: {} relief, {} cavitation, {} end-stop periods",
            m.relief_events, m.cavitation_events, m.end_stop_events
        ));
    }
    if let Some(row) = trace
        .rows
        .iter()
        .find(|r| (r.reference_end_m - r.position_m).abs() > DIVERGENCE_M)
    {
        return Some(format!(
            "diverged: tracking error above {DIVERGENCE_M} m at t = {:.2} s",
            row.time_s
        ));
    }
    None
}

/// The score of a run that did not fail (module docs).
pub fn score(m: &Metrics) -> f64 {
    let mut s = 100.0 * (-m.rms_error_m / SCORE_ERROR_SCALE_M).exp();
    if m.oscillation {
        s *= 0.5;
    }
    if !m.efficient {
        s *= 0.8;
    }
    s * smoothness_factor(m.command_chatter_per_s, m.command_chatter_allowance_per_s)
}

/// The score's smoothness factor S(x), x = `chatter_per_s / allowance_per_s` (module docs):
/// 1 up to the allowance, then x/(x² − x + 1), continuous with its slope, falling as 1/x.
pub fn smoothness_factor(chatter_per_s: f64, allowance_per_s: f64) -> f64 {
    let x = chatter_per_s / allowance_per_s;
    if x.is_nan() || x <= 1.0 {
        1.0
    } else if x.is_finite() {
        x / (x * x - x + 1.0)
    } else {
        0.0
    }
}

/// Whether the controller spec runs a learned policy (`policy:<dir>`, alone or composed); the
/// others are the classical controllers, and the best of them is the baseline of the
/// probability of improvement.
pub fn is_learned(spec: &str) -> bool {
    spec.split('+').any(|part| part.trim().starts_with("policy:"))
}

/// Ranks the controllers of `runs` (any order; `suite` orders the scenario columns).
pub fn rank(runs: &[RunResult], suite: &Suite) -> Vec<LeaderboardRow> {
    let scenario_order: Vec<String> = suite.scenarios.iter().map(|s| s.name.clone()).collect();
    rank_with(runs, &scenario_order)
}

/// [`rank`] with an explicit scenario order (for merged result files).
pub fn rank_with(runs: &[RunResult], scenario_order: &[String]) -> Vec<LeaderboardRow> {
    let mut controllers: Vec<&str> = runs.iter().map(|r| r.controller.as_str()).collect();
    controllers.sort_unstable();
    controllers.dedup();
    let mut rows: Vec<LeaderboardRow> = controllers
        .iter()
        .map(|&c| {
            let listed: Vec<&RunResult> = runs.iter().filter(|r| r.controller == c).collect();
            let mine: Vec<&RunResult> = listed.iter().copied().filter(|r| !r.not_applicable).collect();
            let ok: Vec<&&RunResult> = mine.iter().filter(|r| !r.failed).collect();
            let mean =
                |xs: &mut dyn Iterator<Item = f64>, n: usize| if n == 0 { 0.0 } else { xs.sum::<f64>() / n as f64 };
            let mut compute: Vec<f64> = mine.iter().map(|r| r.metrics.compute_ns_per_update).collect();
            compute.sort_by(f64::total_cmp);
            LeaderboardRow {
                rank: 0,
                controller: c.into(),
                score: mean(&mut mine.iter().map(|r| r.score), mine.len()),
                mean_rms_error_m: mean(&mut ok.iter().map(|r| r.metrics.rms_error_m), ok.len()),
                mean_command_chatter_per_s: mean(&mut ok.iter().map(|r| r.metrics.command_chatter_per_s), ok.len()),
                chattering_runs: mine
                    .iter()
                    .filter(|r| {
                        smoothness_factor(
                            r.metrics.command_chatter_per_s,
                            r.metrics.command_chatter_allowance_per_s,
                        ) < 1.0
                    })
                    .count(),
                failed_runs: mine.len() - ok.len(),
                oscillating_runs: mine.iter().filter(|r| r.metrics.oscillation).count(),
                runs: mine.len(),
                not_applicable_runs: listed.len() - mine.len(),
                not_applicable_scenarios: scenario_order
                    .iter()
                    .filter(|s| {
                        listed.iter().any(|r| &r.scenario == *s)
                            && listed.iter().all(|r| &r.scenario != *s || r.not_applicable)
                    })
                    .cloned()
                    .collect(),
                compute_ns_per_update: compute.get(compute.len() / 2).copied().unwrap_or(0.0),
                scenario_scores: scenario_order
                    .iter()
                    .filter_map(|s| {
                        let of: Vec<f64> = mine.iter().filter(|r| &r.scenario == s).map(|r| r.score).collect();
                        (!of.is_empty()).then(|| (s.clone(), of.iter().sum::<f64>() / of.len() as f64))
                    })
                    .collect(),
                score_ci95: [0.0; 2],
                iqm: 0.0,
                iqm_ci95: [0.0; 2],
                improvement_baseline: None,
                probability_of_improvement: None,
                probability_of_improvement_ci95: None,
            }
        })
        .collect();
    let matrices: Vec<ScoreMatrix> = rows
        .iter()
        .map(|row| {
            let mine = runs.iter().filter(|r| r.controller == row.controller);
            ScoreMatrix::of(mine.map(|r| (r.scenario.as_str(), r.seed, r.score)), scenario_order)
        })
        .collect();
    for (row, matrix) in rows.iter_mut().zip(&matrices) {
        let e = statistics::estimates(matrix, &row.controller);
        (row.score_ci95, row.iqm, row.iqm_ci95) = (e.score_ci95, e.iqm, e.iqm_ci95);
    }
    let baseline = (0..rows.len())
        .filter(|&i| !is_learned(&rows[i].controller))
        .max_by(|&a, &b| {
            rows[a]
                .score
                .total_cmp(&rows[b].score)
                .then_with(|| rows[b].controller.cmp(&rows[a].controller))
        });
    if let Some(b) = baseline {
        let name = rows[b].controller.clone();
        for (i, row) in rows.iter_mut().enumerate() {
            row.improvement_baseline = Some(name.clone());
            if i == b {
                continue;
            }
            let estimate =
                statistics::probability_of_improvement_ci95(&matrices[i], &matrices[b], [&row.controller, &name]);
            row.probability_of_improvement = estimate.map(|(p, _)| p);
            row.probability_of_improvement_ci95 = estimate.map(|(_, ci)| ci);
        }
    }
    rows.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then_with(|| a.controller.cmp(&b.controller))
    });
    for i in 0..rows.len() {
        rows[i].rank = if i > 0 && (rows[i].score - rows[i - 1].score).abs() < 1e-9 {
            rows[i - 1].rank
        } else {
            i + 1
        };
    }
    rows
}

/// A controller spec as the leaderboard shows it: in backticks, each policy part followed by the
/// base controller its manifest declares (`policy:policies/residual-ppo` (on `hybrid+vl`)), so
/// that no residual policy passes for a pure one.
pub fn controller_label(spec: &str) -> String {
    let bases: Vec<String> = spec
        .split('+')
        .filter_map(|part| part.trim().strip_prefix("policy:"))
        .filter_map(valveless_controllers::policy::declared_base)
        .collect();
    if bases.is_empty() {
        format!("`{spec}`")
    } else {
        format!("`{spec}` (on `{}`)", bases.join("`, `"))
    }
}

/// The leaderboard as a Markdown table (also readable in a terminal). A rank followed by `≈`
/// marks an entry whose score interval overlaps that of the entry ranked above it.
pub fn leaderboard_markdown(rows: &[LeaderboardRow]) -> String {
    let baseline = rows.iter().find_map(|r| r.improvement_baseline.as_deref());
    let improvement = baseline.map_or("P(improvement)".to_owned(), |b| format!("P(> `{b}`)"));
    let mut out = format!(
        "| rank | controller | score | score 95% CI | IQM [95% CI] | {improvement} | mean RMS error [mm] | chatter [1/s] | failed | oscillating | chattering | runs | compute [ns/update] |\n|---:|---|---:|:---:|:---:|:---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for (i, r) in rows.iter().enumerate() {
        let tie = if i > 0 && intervals_overlap(r.score_ci95, rows[i - 1].score_ci95) {
            " ≈"
        } else {
            ""
        };
        let p = match (r.probability_of_improvement, r.probability_of_improvement_ci95) {
            (Some(p), Some([lo, hi])) => format!("{p:.2} [{lo:.2}, {hi:.2}]"),
            _ => "–".into(),
        };
        out += &format!(
            "| {}{tie} | {} | {:.1} | [{:.1}, {:.1}] | {:.1} [{:.1}, {:.1}] | {p} | {:.2} | {:.2} | {} | {} | {} | {} | {:.0} |\n",
            r.rank,
            controller_label(&r.controller),
            r.score,
            r.score_ci95[0],
            r.score_ci95[1],
            r.iqm,
            r.iqm_ci95[0],
            r.iqm_ci95[1],
            r.mean_rms_error_m * 1e3,
            r.mean_command_chatter_per_s,
            r.failed_runs,
            r.oscillating_runs,
            r.chattering_runs,
            if r.not_applicable_runs > 0 {
                format!("{} (+{} n/a)", r.runs, r.not_applicable_runs)
            } else {
                r.runs.to_string()
            },
            r.compute_ns_per_update
        );
    }
    out
}

/// Whether two [low, high] intervals share a point: the leaderboard's mark of a tie.
pub fn intervals_overlap(a: [f64; 2], b: [f64; 2]) -> bool {
    a[0] <= b[1] && b[0] <= a[1]
}

/// Scores per scenario as a Markdown table (controllers in leaderboard order).
pub fn scenario_markdown(rows: &[LeaderboardRow]) -> String {
    // The columns of a row with every scenario scored (one without not-applicable cells).
    let Some(first) = rows
        .iter()
        .find(|r| r.not_applicable_scenarios.is_empty())
        .or(rows.first())
    else {
        return String::new();
    };
    let names: Vec<&str> = first.scenario_scores.iter().map(|(s, _)| s.as_str()).collect();
    let mut out = format!(
        "| controller | {} |\n|---|{}\n",
        names.join(" | "),
        "---:|".repeat(names.len())
    );
    for r in rows {
        let cells: Vec<String> = names
            .iter()
            .map(|n| {
                if r.not_applicable_scenarios.iter().any(|s| s == n) {
                    return "n/a".into();
                }
                r.scenario_scores
                    .iter()
                    .find(|(s, _)| s == n)
                    .map_or("–".into(), |(_, v)| format!("{v:.1}"))
            })
            .collect();
        out += &format!("| `{}` | {} |\n", r.controller, cells.join(" | "));
    }
    out
}

/// Every run as CSV, one row per run with every metric.
pub fn runs_csv(runs: &[RunResult]) -> String {
    let mut out = String::from(
        "controller,scenario,seed,failed,score,rms_error_m,max_error_m,steady_state_error_m,overshoot_m,settling_time_s,\
pressure_oscillation_index_pa,oscillation,efficient,shuttle_switching_per_s,pump_energy_j,regenerated_energy_j,\
valve_loss_energy_j,charge_energy_j,effort_rms_ma,effort_total_variation_ma,saturation_fraction,command_chatter_per_s,\
reference_chatter_per_s,command_chatter_allowance_per_s,safety_events,compute_ns_per_update,failure\n",
    );
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v}"));
    for r in runs {
        let m = &r.metrics;
        out += &format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},\"{}\"\n",
            r.controller,
            r.scenario,
            r.seed,
            r.failed,
            r.score,
            m.rms_error_m,
            m.max_error_m,
            m.steady_state_error_m,
            opt(m.overshoot_m),
            opt(m.settling_time_s),
            m.pressure_oscillation_index_pa,
            m.oscillation,
            m.efficient,
            m.shuttle_switching_per_s,
            m.pump_energy_j,
            m.regenerated_energy_j,
            m.valve_loss_energy_j,
            m.charge_energy_j,
            m.effort_rms_ma,
            m.effort_total_variation_ma,
            m.saturation_fraction,
            m.command_chatter_per_s,
            m.reference_chatter_per_s,
            m.command_chatter_allowance_per_s,
            m.safety_events,
            m.compute_ns_per_update,
            r.failure.as_deref().unwrap_or("").replace('"', "'")
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(controller: &str, scenario: &str, score: f64, failed: bool) -> RunResult {
        RunResult {
            controller: controller.into(),
            scenario: scenario.into(),
            seed: 1,
            metrics: Metrics::default(),
            failed,
            failure: failed.then(|| "diverged".into()),
            score,
            not_applicable: false,
        }
    }

    #[test]
    fn ranking_orders_by_mean_score_and_shares_ties() {
        let runs = [
            run("a", "s1", 50.0, false),
            run("a", "s2", 30.0, false),
            run("b", "s1", 40.0, false),
            run("b", "s2", 40.0, false),
            run("c", "s1", 80.0, false),
            run("c", "s2", 0.0, true),
        ];
        let rows = rank_with(&runs, &["s1".into(), "s2".into()]);
        let order: Vec<(&str, usize)> = rows.iter().map(|r| (r.controller.as_str(), r.rank)).collect();
        assert_eq!(
            order,
            [("a", 1), ("b", 1), ("c", 1)],
            "every mean is 40: one shared rank, by name"
        );
        assert_eq!(rows.iter().find(|r| r.controller == "c").unwrap().failed_runs, 1);
        let rows = rank_with(&runs[..4], &["s1".into(), "s2".into()]);
        assert_eq!(
            rows[0].scenario_scores,
            [("s1".to_string(), 50.0), ("s2".to_string(), 30.0)]
        );
    }

    #[test]
    fn score_penalizes_oscillation_and_inefficiency() {
        let calm = Metrics {
            rms_error_m: SCORE_ERROR_SCALE_M,
            efficient: true,
            ..Metrics::default()
        };
        assert!((score(&calm) - 100.0 / std::f64::consts::E).abs() < 1e-9);
        let shaky = Metrics {
            oscillation: true,
            efficient: false,
            ..calm.clone()
        };
        assert!((score(&shaky) - score(&calm) * 0.4).abs() < 1e-9);
        let chattering = Metrics {
            command_chatter_per_s: 2.0,
            command_chatter_allowance_per_s: 1.0,
            ..calm.clone()
        };
        assert!(
            (score(&chattering) - score(&calm) * 2.0 / 3.0).abs() < 1e-9,
            "S(2) = 2/3"
        );
    }

    #[test]
    fn smoothness_factor_is_one_up_to_the_allowance_then_falls_smoothly_and_monotonically() {
        let allowance = 0.75;
        let s = |x: f64| smoothness_factor(x * allowance, allowance);
        for x in [0.0, 0.5, 1.0] {
            assert_eq!(s(x), 1.0, "x = {x}");
        }
        // No cliff: continuous with zero slope at the allowance.
        assert!(1.0 - s(1.01) < 1e-4, "{}", s(1.01));
        let golden = (3.0 + 5f64.sqrt()) / 2.0;
        assert!((s(golden) - 0.5).abs() < 1e-12);
        let grid: Vec<f64> = (0..=400).map(|k| s(1.0 + k as f64 * 0.1)).collect();
        assert!(
            grid.windows(2).all(|w| w[1] < w[0]),
            "strictly decreasing above the allowance"
        );
        // Beyond it about 1/x: chatter k times the allowance keeps about 1/k of the score.
        assert!((s(10.0) * 10.0 - 1.0).abs() < 0.15, "{}", s(10.0));
        assert_eq!(smoothness_factor(1.0, 0.0), 0.0, "no allowance: any chatter scores 0");
        assert_eq!(smoothness_factor(0.0, 0.0), 1.0, "no chatter, no penalty");
    }

    fn results(version: &str, runs: Vec<RunResult>) -> Results {
        Results {
            schema: RESULTS_SCHEMA.into(),
            tool_version: "0".into(),
            suite: SuiteInfo {
                name: "s".into(),
                version: version.into(),
                origin: "s.toml".into(),
            },
            seeds: vec![1],
            presets: vec![("s1".into(), "testbed".into()), ("s2".into(), "testbed".into())],
            leaderboard: rank_with(&runs, &["s1".into(), "s2".into()]),
            runs,
            wall_time_s: 0.0,
        }
    }

    #[test]
    fn results_files_round_trip_and_errors_name_the_file_and_field() {
        let r = results("1", vec![run("a", "s1", 50.0, false)]);
        let text = serde_json::to_string(&r).unwrap();
        assert_eq!(Results::from_json_str(&text, "r.json").unwrap(), r);
        let other = text.replace(RESULTS_SCHEMA, "valveless.suite/1");
        let e = Results::from_json_str(&other, "r.json").unwrap_err().to_string();
        assert_eq!(
            e,
            "r.json: field `schema` = \"valveless.suite/1\": expected \"valveless.results/2\" (or \"valveless.results/1\")"
        );
        let bad_seed = text.replace("\"seed\":1", "\"seed\":\"one\"");
        let e = Results::from_json_str(&bad_seed, "r.json").unwrap_err().to_string();
        assert!(e.starts_with("r.json: field `runs[0].seed`: invalid type"), "{e}");
        let e = Results::from_json_str(&text[..40], "r.json").unwrap_err().to_string();
        assert!(e.starts_with("r.json: not JSON") && e.contains("line 1"), "{e}");
    }

    #[test]
    fn a_version_1_file_reads_with_its_rows_ranked_again_from_its_runs() {
        let runs = vec![run("a", "s1", 50.0, false), run("b", "s1", 30.0, false)];
        let current = results("1", runs);
        let mut old: serde_json::Value = serde_json::to_value(&current).unwrap();
        old["schema"] = RESULTS_SCHEMA_V1.into();
        for row in old["leaderboard"].as_array_mut().unwrap() {
            let row = row.as_object_mut().unwrap();
            for key in [
                "score_ci95",
                "iqm",
                "iqm_ci95",
                "improvement_baseline",
                "probability_of_improvement",
            ] {
                row.remove(key);
            }
        }
        let read = Results::from_json_str(&old.to_string(), "old.json").unwrap();
        assert_eq!(read, current, "the same ranks and scores, and the estimates filled in");
        // Without the upgrade, a current file missing a row's estimate is refused by field.
        let mut broken = serde_json::to_value(&current).unwrap();
        broken["leaderboard"][0].as_object_mut().unwrap().remove("iqm");
        let e = Results::from_json_str(&broken.to_string(), "r.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("`leaderboard[0]`") && e.contains("iqm"), "{e}");
    }

    #[test]
    fn rows_carry_intervals_and_the_improvement_over_the_best_classical_entry() {
        let mut runs = Vec::new();
        for (c, base) in [("pd", 40.0), ("p", 20.0), ("policy:x", 43.0), ("policy:x+vl", 10.0)] {
            for (s, offset) in [("s1", 0.0), ("s2", 30.0)] {
                for seed in 1..=5 {
                    runs.push(RunResult {
                        seed,
                        ..run(c, s, base + offset + seed as f64, false)
                    });
                }
            }
        }
        let rows = rank_with(&runs, &["s1".into(), "s2".into()]);
        let row = |c: &str| rows.iter().find(|r| r.controller == c).unwrap();
        assert!(rows.iter().all(|r| r.improvement_baseline.as_deref() == Some("pd")));
        assert_eq!(row("pd").probability_of_improvement, None, "none over itself");
        // policy:x runs 3 above pd on each seed: of the 25 seed pairs per scenario 22 are higher and
        // 2 tied (1/2 each).
        assert_eq!(row("policy:x").probability_of_improvement, Some(0.92));
        assert_eq!(row("p").probability_of_improvement, Some(0.0));
        for r in &rows {
            assert!(r.score_ci95[0] <= r.score && r.score <= r.score_ci95[1], "{r:?}");
            assert!(r.iqm_ci95[0] <= r.iqm && r.iqm <= r.iqm_ci95[1], "{r:?}");
        }
        // Each row's intervals depend on its own runs only: ranking it alone gives the same.
        let alone: Vec<RunResult> = runs.iter().filter(|r| r.controller == "p").cloned().collect();
        assert_eq!(
            rank_with(&alone, &["s1".into(), "s2".into()])[0].score_ci95,
            row("p").score_ci95
        );
        let table = leaderboard_markdown(&rows);
        assert!(table.contains("P(> `pd`)") && table.contains("| 0.92 ["), "{table}");
        assert!(is_learned("policy:x+vl") && is_learned("adaptive+policy:y") && !is_learned("hybrid+vl"));
    }

    #[test]
    fn merged_results_keep_the_last_run_of_a_cell_and_refuse_other_suite_versions() {
        let first = results("1", vec![run("a", "s1", 50.0, false), run("a", "s2", 10.0, false)]);
        let rerun = results("1", vec![run("a", "s2", 30.0, false)]);
        let (runs, order) = merge_results(&[("1.json".into(), first.clone()), ("2.json".into(), rerun)]).unwrap();
        assert_eq!(order, ["s1", "s2"]);
        assert_eq!(
            rank_with(&runs, &order)[0].score,
            40.0,
            "(50 + 30) / 2: the rerun replaced 10"
        );
        let e = merge_results(&[("1.json".into(), first), ("old.json".into(), results("0.9", vec![]))])
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("old.json: suite `s` v0.9, but 1.json has `s` v1"), "{e}");
    }

    #[test]
    fn seeds_are_a_count_an_inclusive_range_or_a_list() {
        assert_eq!(parse_seeds("5").unwrap(), [1, 2, 3, 4, 5], "a count, as before");
        assert_eq!(parse_seeds("101..105").unwrap(), [101, 102, 103, 104, 105]);
        assert_eq!(parse_seeds("101..=105").unwrap(), [101, 102, 103, 104, 105]);
        assert_eq!(parse_seeds("7..7").unwrap(), [7], "one seed");
        assert_eq!(parse_seeds("1,7,9").unwrap(), [1, 7, 9]);
        assert_eq!(parse_seeds(" 9, 1 ,3..4 ").unwrap(), [9, 1, 3, 4], "in the order given");
        assert_eq!(parse_seeds("0..2").unwrap(), [0, 1, 2], "seed 0 is a seed");
        assert_eq!(describe_seeds(&parse_seeds("101..105").unwrap()), "101…105");
        assert_eq!(describe_seeds(&[1, 7, 9]), "1, 7, 9");
    }

    #[test]
    fn bad_seeds_are_refused_naming_the_offending_part_and_the_rule() {
        for (text, needle) in [
            ("0", "at least 1"),
            ("", "missing"),
            ("5..", "missing"),
            ("..5", "missing"),
            ("1,,3", "missing"),
            ("105..101", "reversed"),
            ("abc", "`abc`: not a seed"),
            ("-3", "`-3`: not a seed"),
            ("2.5", "`2.5`: not a seed"),
            ("1..x", "`x`: not a seed"),
            ("1,2,1", "`1`: the seed is given twice"),
            ("1..3,2", "`2`: the seed is given twice"),
            ("105..101", "`105..101`: the range is reversed"),
            ("1000000", "more than"),
            ("0..18446744073709551615", "more than"),
        ] {
            let e = parse_seeds(text).unwrap_err().to_string();
            assert!(e.contains(needle), "{text}: {e}");
        }
    }
}
