//! `valveless report`: one or more results files as a static site that works offline from
//! `file://` (no network, fonts or scripts from elsewhere; one small script, [`html::SCRIPT`],
//! sorts and filters the tables).
//!
//! Results files of one suite and version are merged as `valveless leaderboard` merges them
//! (a later file's run replaces an earlier one of the same cell) into one **board**; each
//! suite and version gets its own board. The site:
//!
//! ```text
//! index.html                          every board: leaderboard, score matrix, versions, command
//! report.css, report.js, report.json  style, script, what the site holds (valveless.report/1)
//! <board>/index.html                  one board
//! <board>/controllers/<c>.html        a controller: what it is, config or manifest, its runs
//! <board>/scenarios/<s>.html, .svg    a scenario: definition, scores, every controller's tracking
//! <board>/runs/<c>/<s>-seed<n>.html   a run: metrics and the plot (.svg); with --traces, its
//!                                     trace (.csv, the columns of `valveless show --csv`)
//! ```
//!
//! The plots need the episodes, which a results file does not hold: each run is replayed from
//! the suite the file names (built-in, or the suite file at the recorded path) when the suite's
//! version is the recorded one. The replay is the benchmark's own run (the same episode and
//! controller), so its score equals the recorded one; a run whose replay scores otherwise (a
//! results file of another tool version) is marked on its page. Without the suite, the pages
//! carry the recorded numbers and say why there is no plot. Plots are decimated to
//! [`crate::plot::DECIMATION_BUCKETS`] buckets per series, keeping every bucket's extremes
//! ([`crate::plot::decimate`]), so a 250 s run's plot is as small as a 15 s one's.
//!
//! The site is written into `DIR.partial` and moved to `DIR` when complete, so a reader never
//! sees half a report; an existing `DIR` is replaced only if it is empty or a report (it holds
//! `report.json`), never another directory.

pub mod html;

use crate::bench::{
    LeaderboardRow, Results, RunResult, describe_seeds, intervals_overlap, is_learned, merge_results, rank_with,
    run_scenario,
};
use crate::error::BenchError;
use crate::export::EpisodeTable;
use crate::plot::{OVERLAY_COLORS, overlay_svg, run_svg};
use crate::suite::{Suite, SuiteInfo};
use html::{cell, escape, interval_bar, number, page, score_color, slug};
use rayon::prelude::*;
use std::collections::HashMap;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// Format of `report.json`.
pub const REPORT_FORMAT: &str = "valveless.report/1";

/// What to write.
#[derive(Clone, Debug)]
pub struct ReportOptions {
    /// The site's directory.
    pub out: PathBuf,
    /// Also write every run's trace as CSV (large: a 250 s run is about 7 MB).
    pub traces: bool,
    /// The command that made the report, shown on the index.
    pub command: String,
}

/// What was written.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Summary {
    /// Boards (suite and version).
    pub boards: usize,
    /// HTML pages.
    pub pages: usize,
    /// Runs replayed for their plots.
    pub replayed: usize,
    /// Replayed runs whose score differs from the recorded one.
    pub differing: usize,
    /// Files written.
    pub files: usize,
    /// Their total size [bytes].
    pub bytes: u64,
}

/// The classical controllers' descriptions: (name, what it is, thesis section, module).
const CONTROLLERS: [(&str, &str, &str, &str); 7] = [
    (
        "p",
        "proportional outer loop with dead-zone compensation",
        "Ch. 5; §7.1",
        "controllers/src/proportional.rs",
    ),
    ("pd", "PD benchmark, no integral", "§7.3", "controllers/src/pd.rs"),
    (
        "sp",
        "singular perturbation controller",
        "Ch. 3, Eqs. 3.13–3.26",
        "controllers/src/singular_perturbation.rs",
    ),
    (
        "adaptive",
        "adaptive controller: model 7.11, square-root RLS, law 7.4/7.8",
        "§6.4–6.6, §7.2",
        "controllers/src/adaptive.rs",
    ),
    (
        "hybrid",
        "hybrid adaptive controller: filtered regressors 7.18–7.21, sampled RLS, model 7.30",
        "§7.4",
        "controllers/src/hybrid.rs",
    ),
    (
        "vl",
        "virtual-leakage valve inner loop",
        "§4.4",
        "controllers/src/virtual_leakage.rs",
    ),
    (
        "vl-pump",
        "virtual leakage through the pump, Eq. 4.21",
        "§4.5",
        "controllers/src/virtual_leakage_pump.rs",
    ),
];

/// One suite and version: its merged runs, ranked.
struct Board {
    slug: String,
    info: SuiteInfo,
    description: String,
    files: Vec<(String, String)>,
    seeds: Vec<u64>,
    order: Vec<String>,
    runs: Vec<RunResult>,
    rows: Vec<LeaderboardRow>,
    suite: Result<Suite, String>,
    controller_slugs: HashMap<String, String>,
    scenario_slugs: HashMap<String, String>,
}

/// (time, value) points of one series.
type Series = Vec<(f64, f64)>;

/// What replaying a run gave.
#[derive(Default)]
struct Replay {
    score: Option<f64>,
    plotted: bool,
    csv: bool,
    /// (time, position) and (time, reference) for the scenario's overlay (first seed only).
    overlay: Option<(Series, Series)>,
    problem: Option<String>,
}

/// Writes the report of `files` ((name, results), in the order given) as the module docs say.
pub fn write_report(files: &[(String, Results)], options: &ReportOptions) -> Result<Summary, BenchError> {
    let out = &options.out;
    check_replaceable(out)?;
    let partial = partial_dir(out);
    if partial.exists() {
        std::fs::remove_dir_all(&partial).map_err(|e| BenchError::io(&partial, "remove the unfinished", e))?;
    }
    std::fs::create_dir_all(&partial).map_err(|e| BenchError::io(&partial, "create", e))?;
    let boards = boards(files)?;
    let mut summary = Summary {
        boards: boards.len(),
        ..Summary::default()
    };
    let writer = Writer(partial.clone());
    writer.put("report.css", html::STYLE)?;
    writer.put("report.js", html::SCRIPT)?;
    let mut index = String::new();
    if boards.len() > 1 {
        index += "<p>Boards in this report:</p>\n<ul>\n";
        for b in &boards {
            let _ = writeln!(
                index,
                "<li><a href=\"#{s}\">suite <code>{n}</code> v{v}</a> (<a href=\"{s}/index.html\">its page</a>)</li>",
                s = b.slug,
                n = escape(&b.info.name),
                v = escape(&b.info.version)
            );
        }
        index += "</ul>\n";
    }
    for board in &boards {
        let replays = replay_all(board, &partial, options.traces)?;
        summary.replayed += replays.values().filter(|r| r.score.is_some()).count();
        summary.differing += replays
            .iter()
            .filter(|((c, s, seed), r)| {
                let recorded = board
                    .runs
                    .iter()
                    .find(|x| (&x.controller, &x.scenario, x.seed) == (c, s, *seed));
                matches!((recorded, r.score), (Some(x), Some(y)) if (x.score - y).abs() > 1e-9)
            })
            .count();
        index += &board_section(board, &format!("{}/", board.slug), &options.command);
        let page_of_board = page(
            "../",
            &format!("Suite {} v{}", board.info.name, board.info.version),
            &[],
            &board_section(board, "", &options.command),
        );
        writer.put(&format!("{}/index.html", board.slug), &page_of_board)?;
        summary.pages += 1;
        for row in &board.rows {
            writer.put(
                &format!(
                    "{}/controllers/{}.html",
                    board.slug, board.controller_slugs[&row.controller]
                ),
                &controller_page(board, row, &replays),
            )?;
            summary.pages += 1;
        }
        for (k, scenario) in board.order.iter().enumerate() {
            let s = &board.scenario_slugs[scenario];
            let (body, svg) = scenario_page(board, k, &replays);
            if let Some(svg) = svg {
                writer.put(&format!("{}/scenarios/{s}.svg", board.slug), &svg)?;
            }
            writer.put(&format!("{}/scenarios/{s}.html", board.slug), &body)?;
            summary.pages += 1;
        }
        for run in &board.runs {
            let key = (run.controller.clone(), run.scenario.clone(), run.seed);
            let replay = replays.get(&key);
            writer.put(&run_path(board, run, "html"), &run_page(board, run, replay))?;
            summary.pages += 1;
        }
    }
    writer.put(
        "index.html",
        &page("", "valveless report", &[], &(index + &versions_footer(files))),
    )?;
    summary.pages += 1;
    let manifest = serde_json::json!({
        "format": REPORT_FORMAT,
        "tool_version": env!("CARGO_PKG_VERSION"),
        "command": options.command,
        "results": files.iter().map(|(name, _)| name).collect::<Vec<_>>(),
        "boards": boards.iter().map(|b| serde_json::json!({
            "dir": b.slug, "suite": b.info.name, "version": b.info.version,
            "controllers": b.rows.iter().map(|r| serde_json::json!({
                "controller": r.controller,
                "page": format!("{}/controllers/{}.html", b.slug, b.controller_slugs[&r.controller]),
                "score": r.score,
            })).collect::<Vec<_>>(),
            "runs": b.runs.len(),
        })).collect::<Vec<_>>(),
    });
    writer.put(
        "report.json",
        &serde_json::to_string_pretty(&manifest).unwrap_or_default(),
    )?;
    let (files_total, bytes_total) = tree_size(&partial);
    summary.files = files_total;
    summary.bytes = bytes_total;
    if out.exists() {
        std::fs::remove_dir_all(out).map_err(|e| BenchError::io(out, "replace", e))?;
    }
    std::fs::rename(&partial, out).map_err(|e| BenchError::io(out, "move the finished report to", e))?;
    Ok(summary)
}

/// Refuses to replace `out` unless it is missing, empty or a report.
fn check_replaceable(out: &Path) -> Result<(), BenchError> {
    if !out.exists() {
        return Ok(());
    }
    let refuse = |why: &str| {
        BenchError::io(
            out,
            "write the report into",
            std::io::Error::new(std::io::ErrorKind::AlreadyExists, why.to_owned()),
        )
    };
    if !out.is_dir() {
        return Err(refuse("it exists and is not a directory"));
    }
    let empty = std::fs::read_dir(out)
        .map_err(|e| BenchError::io(out, "read", e))?
        .next()
        .is_none();
    if empty || out.join("report.json").is_file() {
        Ok(())
    } else {
        Err(refuse(
            "it is a directory that holds no report (no report.json); give a new or empty directory",
        ))
    }
}

fn partial_dir(out: &Path) -> PathBuf {
    let mut name = out.file_name().unwrap_or_default().to_os_string();
    name.push(".partial");
    out.with_file_name(name)
}

/// Files under `dir` and their total size.
fn tree_size(dir: &Path) -> (usize, u64) {
    let mut total = (0, 0);
    if let Ok(entries) = std::fs::read_dir(dir) {
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                let (n, b) = tree_size(&path);
                total = (total.0 + n, total.1 + b);
            } else if let Ok(meta) = entry.metadata() {
                total = (total.0 + 1, total.1 + meta.len());
            }
        }
    }
    total
}

/// Writes the site's files under its (partial) directory.
struct Writer(PathBuf);

impl Writer {
    fn put(&self, relative: &str, text: &str) -> Result<(), BenchError> {
        put(&self.0, relative, text)
    }
}

fn put(dir: &Path, relative: &str, text: &str) -> Result<(), BenchError> {
    let path = dir.join(relative);
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| BenchError::io(parent, "create", e))?;
    }
    // The whole site is moved into place at the end, so each file needs no rename of its own.
    std::fs::write(&path, text).map_err(|e| BenchError::io(&path, "write", e))
}

/// The boards of `files`: one per suite and version, in the order of first appearance.
fn boards(files: &[(String, Results)]) -> Result<Vec<Board>, BenchError> {
    let mut groups: Vec<Vec<(String, Results)>> = Vec::new();
    for (name, r) in files {
        match groups
            .iter_mut()
            .find(|g| (&g[0].1.suite.name, &g[0].1.suite.version) == (&r.suite.name, &r.suite.version))
        {
            Some(g) => g.push((name.clone(), r.clone())),
            None => groups.push(vec![(name.clone(), r.clone())]),
        }
    }
    let mut used: Vec<String> = Vec::new();
    groups
        .into_iter()
        .map(|group| {
            let (runs, order) = merge_results(&group)?;
            let rows = rank_with(&runs, &order);
            let info = group[0].1.suite.clone();
            let board_slug = unique(&mut used, slug(&info.name), &info.version);
            let mut seeds: Vec<u64> = Vec::new();
            for (_, r) in &group {
                for &s in &r.seeds {
                    if !seeds.contains(&s) {
                        seeds.push(s);
                    }
                }
            }
            let suite = match Suite::load(&info.origin) {
                Ok(s) if s.version == info.version => Ok(s),
                Ok(s) => Err(format!(
                    "the suite `{}` here is v{}, the results are of v{}: its episodes are not those that ran",
                    info.origin, s.version, info.version
                )),
                Err(e) => Err(format!("the suite cannot be loaded here: {e}")),
            };
            let description = suite.as_ref().map(|s| s.description.clone()).unwrap_or_default();
            let mut taken = Vec::new();
            let controller_slugs = rows
                .iter()
                .map(|r| (r.controller.clone(), unique(&mut taken, slug(&r.controller), "")))
                .collect();
            let mut taken = Vec::new();
            let scenario_slugs = order
                .iter()
                .map(|s| (s.clone(), unique(&mut taken, slug(s), "")))
                .collect();
            Ok(Board {
                slug: board_slug,
                info,
                description,
                files: group.iter().map(|(n, r)| (n.clone(), r.tool_version.clone())).collect(),
                seeds,
                order,
                runs,
                rows,
                suite,
                controller_slugs,
                scenario_slugs,
            })
        })
        .collect()
}

/// `candidate`, or with `-<suffix>` / a counter appended if `taken` holds it; recorded in `taken`.
fn unique(taken: &mut Vec<String>, candidate: String, suffix: &str) -> String {
    let mut name = candidate.clone();
    if taken.contains(&name) && !suffix.is_empty() {
        name = format!("{candidate}-v{}", slug(suffix));
    }
    let mut k = 2;
    while taken.contains(&name) {
        name = format!("{candidate}-{k}");
        k += 1;
    }
    taken.push(name.clone());
    name
}

fn run_path(board: &Board, run: &RunResult, extension: &str) -> String {
    format!(
        "{}/runs/{}/{}-seed{}.{extension}",
        board.slug, board.controller_slugs[&run.controller], board.scenario_slugs[&run.scenario], run.seed
    )
}

type RunKey = (String, String, u64);

/// Replays every run of `board` in parallel, writing its plot (and trace) under `dir`.
fn replay_all(board: &Board, dir: &Path, traces: bool) -> Result<HashMap<RunKey, Replay>, BenchError> {
    let Ok(suite) = &board.suite else {
        return Ok(HashMap::new());
    };
    let first_seed: HashMap<&str, u64> = board
        .order
        .iter()
        .filter_map(|s| {
            let seeds = board.runs.iter().filter(|r| &r.scenario == s).map(|r| r.seed);
            let first = board
                .seeds
                .iter()
                .copied()
                .find(|x| board.runs.iter().any(|r| &r.scenario == s && r.seed == *x))
                .or_else(|| seeds.min())?;
            Some((s.as_str(), first))
        })
        .collect();
    board
        .runs
        .par_iter()
        .map(|run| {
            let key = (run.controller.clone(), run.scenario.clone(), run.seed);
            let Some(s) = suite.scenario(&run.scenario) else {
                let problem = format!("suite `{}` has no scenario `{}` here", suite.name, run.scenario);
                return Ok((
                    key,
                    Replay {
                        problem: Some(problem),
                        ..Replay::default()
                    },
                ));
            };
            let (result, trace) = run_scenario(&s.name, &s.scenario, &run.controller, run.seed);
            let mut replay = Replay {
                score: Some(result.score),
                ..Replay::default()
            };
            let Some(trace) = trace else {
                replay.problem = result.failure.clone();
                return Ok((key, replay));
            };
            let title = format!("{} on {}, seed {}", run.controller, run.scenario, run.seed);
            let svg = run_svg(&trace, &title).map_err(|e| BenchError::io(dir, "plot", e))?;
            put(dir, &run_path(board, run, "svg"), &svg)?;
            replay.plotted = true;
            if first_seed.get(run.scenario.as_str()) == Some(&run.seed) {
                replay.overlay = Some((
                    trace.rows.iter().map(|r| (r.time_s, r.position_m)).collect(),
                    trace.rows.iter().map(|r| (r.time_s, r.reference_end_m)).collect(),
                ));
            }
            if traces {
                let episode = s.scenario.sample(run.seed)?;
                let mut c = valveless_controllers::make(&run.controller, &episode.nominal, &serde_json::Value::Null)?;
                let table = EpisodeTable::record(&run.scenario, &suite.name, &run.controller, episode, c.as_mut());
                put(dir, &run_path(board, run, "csv"), &table.to_csv())?;
                replay.csv = true;
            }
            Ok((key, replay))
        })
        .collect()
}

/// The leaderboard, score matrix, versions and command of `board`; `prefix` leads from the
/// page to the board's directory.
fn board_section(board: &Board, prefix: &str, command: &str) -> String {
    let id = format!("lb-{}", board.slug);
    let mut out = format!(
        "<section id=\"{slug}\">\n<h2>Suite <code>{name}</code> v{version}</h2>\n<p>{description}</p>\n\
         <p>Seeds {seeds}; {runs} runs of {controllers} controllers on {scenarios} scenarios. Results: {files}. \
         Made by <code>{command}</code> (valveless {tool}).</p>\n",
        slug = board.slug,
        name = escape(&board.info.name),
        version = escape(&board.info.version),
        description = escape(&board.description),
        seeds = escape(&describe_seeds(&board.seeds)),
        runs = board.runs.len(),
        controllers = board.rows.len(),
        scenarios = board.order.len(),
        files = board
            .files
            .iter()
            .map(|(n, v)| format!("<code>{}</code> (valveless {})", escape(n), escape(v)))
            .collect::<Vec<_>>()
            .join(", "),
        command = escape(command),
        tool = env!("CARGO_PKG_VERSION"),
    );
    if let Err(why) = &board.suite {
        let _ = writeln!(out, "<p class=\"note\">No plots: {}.</p>", escape(why));
    }
    let baseline = board.rows.iter().find_map(|r| r.improvement_baseline.clone());
    let _ = write!(
        out,
        "<h3>Leaderboard</h3>\n<p>Score: mean over all runs, with its 95% confidence interval (stratified bootstrap over \
         seeds, scenarios as strata); IQM: interquartile mean; P(&gt; {b}): probability that a run of the entry beats a \
         run of the best classical entry on the same scenario. <span class=\"tie\">≈</span> marks an entry whose score \
         interval overlaps that of the entry above it: a tie at these seeds.</p>\n\
         <div class=\"filters\"><label>Filter <input type=\"search\" data-filter=\"{id}\" placeholder=\"controller\"></label>\
         <label>Kind <select data-filter=\"{id}\"><option value=\"\">all</option><option value=\"classical\">classical</option>\
         <option value=\"learned\">learned</option></select></label></div>\n\
         <table class=\"sortable leaderboard\" id=\"{id}\">\n<thead><tr><th>rank</th><th>controller</th><th>kind</th>\
         <th>score</th><th>score 95% CI</th><th>interval</th><th>IQM</th><th>IQM 95% CI</th><th>P(&gt; best classical)</th>\
         <th>P 95% CI</th><th>mean RMS error [mm]</th><th>chatter [1/s]</th><th>failed</th><th>oscillating</th>\
         <th>chattering</th><th>runs</th><th>compute [ns/update]</th></tr></thead>\n<tbody>\n",
        b = baseline
            .as_deref()
            .map_or("best classical".to_owned(), |b| format!("<code>{}</code>", escape(b))),
    );
    for (i, r) in board.rows.iter().enumerate() {
        let tie = i > 0 && intervals_overlap(r.score_ci95, board.rows[i - 1].score_ci95);
        let kind = if is_learned(&r.controller) {
            "learned"
        } else {
            "classical"
        };
        let tie_mark = if tie {
            format!(
                " <span class=\"tie\" title=\"score interval overlaps that of {}\">≈</span>",
                escape(&board.rows[i - 1].controller)
            )
        } else {
            String::new()
        };
        let (p, p_ci) = match (r.probability_of_improvement, r.probability_of_improvement_ci95) {
            (Some(p), Some([lo, hi])) => (number(p, 2), cell(p, &format!("[{lo:.2}, {hi:.2}]"))),
            _ => (cell(f64::NAN, "–"), cell(f64::NAN, "–")),
        };
        let _ = writeln!(
            out,
            "<tr data-controller=\"{c}\" data-kind=\"{kind}\">{rank}<td><a href=\"{prefix}controllers/{cs}.html\"><code>{c}</code></a></td>\
             <td class=\"{kind}\">{kind}</td>{score}{ci}<td>{bar}</td>{iqm}{iqm_ci}{p}{p_ci}{rms}{chatter}{failed}{osc}{chat}{runs}{compute}</tr>",
            c = escape(&r.controller),
            cs = board.controller_slugs[&r.controller],
            rank = cell(r.rank as f64, &format!("{}{tie_mark}", r.rank)),
            score = number(r.score, 1),
            ci = cell(
                r.score_ci95[0],
                &format!("[{:.1}, {:.1}]", r.score_ci95[0], r.score_ci95[1])
            ),
            bar = interval_bar(r.score, r.score_ci95),
            iqm = number(r.iqm, 1),
            iqm_ci = cell(r.iqm_ci95[0], &format!("[{:.1}, {:.1}]", r.iqm_ci95[0], r.iqm_ci95[1])),
            rms = number(r.mean_rms_error_m * 1e3, 2),
            chatter = number(r.mean_command_chatter_per_s, 2),
            failed = number(r.failed_runs as f64, 0),
            osc = number(r.oscillating_runs as f64, 0),
            chat = number(r.chattering_runs as f64, 0),
            runs = number(r.runs as f64, 0),
            compute = number(r.compute_ns_per_update, 0),
        );
    }
    out += "</tbody>\n</table>\n<h3>Score per scenario</h3>\n<p>Mean over seeds; colour from red (0) to green (100).</p>\n";
    let _ = write!(
        out,
        "<table class=\"sortable matrix\" id=\"matrix-{}\">\n<thead><tr><th>controller</th>",
        board.slug
    );
    for s in &board.order {
        let _ = write!(
            out,
            "<th><a href=\"{prefix}scenarios/{}.html\">{}</a></th>",
            board.scenario_slugs[s],
            escape(s)
        );
    }
    out += "</tr></thead>\n<tbody>\n";
    for r in &board.rows {
        let _ = write!(
            out,
            "<tr><td><a href=\"{prefix}controllers/{}.html\"><code>{}</code></a></td>",
            board.controller_slugs[&r.controller],
            escape(&r.controller)
        );
        for s in &board.order {
            match r.scenario_scores.iter().find(|(n, _)| n == s) {
                Some((_, v)) => {
                    let _ = write!(
                        out,
                        "<td class=\"matrix\" data-value=\"{v}\" style=\"background:{}\">{v:.1}</td>",
                        score_color(*v)
                    );
                }
                None => out += "<td class=\"matrix\" data-value=\"-1e308\">–</td>",
            }
        }
        out += "</tr>\n";
    }
    out += "</tbody>\n</table>\n</section>\n";
    out
}

fn versions_footer(files: &[(String, Results)]) -> String {
    let mut out = String::from(
        "<h2>Versions</h2>\n<table>\n<thead><tr><th>results file</th><th>schema</th><th>suite</th><th>tool</th><th>wall time [s]</th></tr></thead>\n<tbody>\n",
    );
    for (name, r) in files {
        let _ = writeln!(
            out,
            "<tr><td><code>{}</code></td><td>{}</td><td>{} v{} ({})</td><td>valveless {}</td>{}</tr>",
            escape(name),
            escape(&r.schema),
            escape(&r.suite.name),
            escape(&r.suite.version),
            escape(&r.suite.origin),
            escape(&r.tool_version),
            number(r.wall_time_s, 1)
        );
    }
    let _ = writeln!(
        out,
        "</tbody>\n</table>\n<p>This report: valveless {}.</p>",
        env!("CARGO_PKG_VERSION")
    );
    out
}

/// The description of a controller spec's parts, as table rows.
fn describe_parts(spec: &str) -> String {
    let mut out = String::new();
    for part in spec.split('+').map(str::trim) {
        let row = if let Some(dir) = part.strip_prefix("policy:") {
            format!(
                "<tr><td><code>{}</code></td><td>learned policy exported in <code>{}</code></td><td>—</td><td>controllers/src/policy/</td></tr>",
                escape(part),
                escape(dir)
            )
        } else {
            match CONTROLLERS.iter().find(|(n, ..)| *n == part) {
                Some((n, what, thesis, module)) => format!(
                    "<tr><td><code>{n}</code></td><td>{}</td><td>{}</td><td><code>{module}</code></td></tr>",
                    escape(what),
                    escape(thesis)
                ),
                None => format!(
                    "<tr><td><code>{}</code></td><td>(not a registered controller)</td><td>—</td><td>—</td></tr>",
                    escape(part)
                ),
            }
        };
        out += &row;
        out.push('\n');
    }
    out
}

/// The manifest summary of each policy part of `spec`.
fn policy_manifests(spec: &str) -> String {
    let mut out = String::new();
    for dir in spec.split('+').filter_map(|p| p.trim().strip_prefix("policy:")) {
        let _ = writeln!(out, "<h3>Policy <code>{}</code></h3>", escape(dir));
        let policy = match valveless_controllers::policy::Policy::load(dir) {
            Ok(p) => p,
            Err(e) => {
                let _ = writeln!(
                    out,
                    "<p class=\"note\">Its manifest cannot be read here: {}</p>",
                    escape(&e.to_string())
                );
                continue;
            }
        };
        let m = policy.manifest();
        let t = &m.training;
        let get = |key: &str| t.get(key).map_or("—".to_owned(), |v| v.to_string());
        let base: Vec<&str> = spec
            .split('+')
            .map(str::trim)
            .filter(|p| !p.starts_with("policy:"))
            .collect();
        let layers: Vec<String> = m.network.layers.iter().map(|l| format!("{}×{}", l[0], l[1])).collect();
        let _ = writeln!(
            out,
            "<table>\n<tr><th>name</th><td>{}</td></tr>\n<tr><th>algorithm</th><td>{}</td></tr>\n\
             <tr><th>training budget</th><td>{} timesteps requested, {} trained, {} s wall time</td></tr>\n\
             <tr><th>seeds</th><td>training seed {}; episode seed roots {}; selected on evaluation seeds {}</td></tr>\n\
             <tr><th>base controller</th><td>{}</td></tr>\n<tr><th>network</th><td>{} ({})</td></tr>\n\
             <tr><th>control period</th><td>{} s</td></tr>\n<tr><th>command</th><td><code>{}</code></td></tr>\n</table>",
            escape(&m.name),
            escape(&m.algorithm),
            escape(&get("timesteps")),
            escape(&get("trained_timesteps")),
            escape(&get("wall_time_s")),
            escape(&get("seed")),
            escape(&get("training_seed_roots")),
            escape(&get("evaluation_seeds")),
            if base.is_empty() {
                "none: the policy commands alone".to_owned()
            } else {
                format!("composed with <code>{}</code>", escape(&base.join("+")))
            },
            escape(&layers.join(", ")),
            escape(&format!("{:?}", m.network.activation)),
            m.control_period_s,
            escape(t.get("command").and_then(|c| c.as_str()).unwrap_or("—")),
        );
        if let Some(config) = t.get("config") {
            let _ = writeln!(
                out,
                "<details><summary>training configuration</summary><pre>{}</pre></details>",
                escape(&serde_json::to_string_pretty(config).unwrap_or_default())
            );
        }
    }
    out
}

fn controller_page(board: &Board, row: &LeaderboardRow, replays: &HashMap<RunKey, Replay>) -> String {
    let c = &row.controller;
    let mut body = format!(
        "<p>Rank {} of {} on suite <a href=\"../index.html\"><code>{}</code> v{}</a>: score {:.1} [{:.1}, {:.1}], IQM {:.1} \
         [{:.1}, {:.1}]{}.</p>\n<h2>What it is</h2>\n<table>\n<thead><tr><th>part</th><th>what</th><th>thesis</th><th>code</th></tr></thead>\n<tbody>\n{}</tbody>\n</table>\n\
         <h2>Configuration</h2>\n<p>The benchmark ranks every controller with its registry defaults (configuration \
         <code>null</code>); a learned policy's manifest is its configuration.</p>\n{}",
        row.rank,
        board.rows.len(),
        escape(&board.info.name),
        escape(&board.info.version),
        row.score,
        row.score_ci95[0],
        row.score_ci95[1],
        row.iqm,
        row.iqm_ci95[0],
        row.iqm_ci95[1],
        match (&row.probability_of_improvement, &row.improvement_baseline) {
            (Some(p), Some(b)) => format!(", P(&gt; <code>{}</code>) = {p:.2}", escape(b)),
            _ => String::new(),
        },
        describe_parts(c),
        policy_manifests(c),
    );
    body += "<h2>Scenarios</h2>\n<table class=\"sortable\">\n<thead><tr><th>scenario</th><th>score</th><th>mean RMS error [mm]</th><th>failed</th><th>runs (seed: score)</th></tr></thead>\n<tbody>\n";
    let mine: Vec<&RunResult> = board.runs.iter().filter(|r| &r.controller == c).collect();
    let mut plots = String::new();
    for s in &board.order {
        let of: Vec<&&RunResult> = mine.iter().filter(|r| &r.scenario == s).collect();
        if of.is_empty() {
            continue;
        }
        let mean = of.iter().map(|r| r.score).sum::<f64>() / of.len() as f64;
        let ok: Vec<f64> = of.iter().filter(|r| !r.failed).map(|r| r.metrics.rms_error_m).collect();
        let rms = ok.iter().sum::<f64>() / ok.len() as f64;
        let links: Vec<String> = of
            .iter()
            .map(|r| {
                format!(
                    "<a href=\"../runs/{}/{}-seed{}.html\">{}: {:.1}</a>",
                    board.controller_slugs[c], board.scenario_slugs[s], r.seed, r.seed, r.score
                )
            })
            .collect();
        let _ = writeln!(
            body,
            "<tr><td><a href=\"../scenarios/{}.html\">{}</a></td>{}{}{}<td class=\"runs\">{}</td></tr>",
            board.scenario_slugs[s],
            escape(s),
            number(mean, 1),
            number(rms * 1e3, 2),
            number(of.iter().filter(|r| r.failed).count() as f64, 0),
            links.join(" ")
        );
        let first = of[0];
        if replays
            .get(&(c.clone(), s.clone(), first.seed))
            .is_some_and(|r| r.plotted)
        {
            let _ = writeln!(
                plots,
                "<h3>{} (seed {})</h3>\n<img class=\"plot\" loading=\"lazy\" src=\"../runs/{}/{}-seed{}.svg\" alt=\"{} on {}, seed {}\">",
                escape(s),
                first.seed,
                board.controller_slugs[c],
                board.scenario_slugs[s],
                first.seed,
                escape(c),
                escape(s),
                first.seed
            );
        }
    }
    body += "</tbody>\n</table>\n";
    if !plots.is_empty() {
        body += "<h2>Plots, first seed of each scenario</h2>\n";
        body += &plots;
    }
    page(
        "../../",
        c,
        &[(
            "../index.html".into(),
            format!("{} v{}", board.info.name, board.info.version),
        )],
        &body,
    )
}

fn scenario_page(board: &Board, k: usize, replays: &HashMap<RunKey, Replay>) -> (String, Option<String>) {
    let name = &board.order[k];
    let mut body = String::from("<h2>Definition</h2>\n");
    match board.suite.as_ref().ok().and_then(|s| s.scenario(name)) {
        Some(s) => {
            let sc = &s.scenario;
            let plant = match &sc.plant {
                valveless_env::scenario::PlantSource::Preset(p) => format!("preset <code>{}</code>", escape(p)),
                valveless_env::scenario::PlantSource::File(f) => {
                    format!("file <code>{}</code>", escape(&f.display().to_string()))
                }
            };
            let overrides = toml::to_string(&sc.overrides).unwrap_or_default();
            let _ = writeln!(
                body,
                "<table>\n<tr><th>description</th><td>{}</td></tr>\n<tr><th>thesis</th><td>{}</td></tr>\n\
                 <tr><th>plant</th><td>{plant}</td></tr>\n<tr><th>duration</th><td>{} s at {} Hz</td></tr>\n\
                 <tr><th>initial position</th><td><code>{}</code></td></tr>\n<tr><th>reference</th><td><pre>{}</pre></td></tr>\n\
                 <tr><th>overrides</th><td><pre>{}</pre></td></tr>\n<tr><th>randomized</th><td><pre>{}</pre></td></tr>\n\
                 <tr><th>shaft speed steps</th><td><code>{}</code></td></tr>\n<tr><th>force pulses</th><td><code>{}</code></td></tr>\n</table>",
                escape(&sc.description),
                escape(&s.thesis),
                sc.duration_s,
                sc.control_rate_hz,
                escape(&format!("{:?}", sc.initial_position_m)),
                escape(&serde_json::to_string_pretty(&sc.reference).unwrap_or_default()),
                escape(if overrides.trim().is_empty() {
                    "none"
                } else {
                    &overrides
                }),
                escape(&format!("{:#?}", sc.randomize)),
                escape(&format!("{:?}", sc.shaft_speed_steps)),
                escape(&format!("{:?}", sc.force_pulses)),
            );
        }
        None => {
            let _ = writeln!(
                body,
                "<p class=\"note\">Not available: {}.</p>",
                escape(
                    board
                        .suite
                        .as_ref()
                        .err()
                        .map_or("the suite has no such scenario", String::as_str)
                )
            );
        }
    }
    let mut overlay: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut reference: Option<Vec<(f64, f64)>> = None;
    let mut seed_shown = None;
    body += "<h2>Controllers</h2>\n<table class=\"sortable\">\n<thead><tr><th>line</th><th>controller</th><th>score</th><th>mean RMS error [mm]</th><th>failed</th><th>runs (seed: score)</th></tr></thead>\n<tbody>\n";
    for r in &board.rows {
        let of: Vec<&RunResult> = board
            .runs
            .iter()
            .filter(|x| x.controller == r.controller && &x.scenario == name)
            .collect();
        if of.is_empty() {
            continue;
        }
        let found = of.iter().find_map(|x| {
            replays
                .get(&(x.controller.clone(), x.scenario.clone(), x.seed))
                .and_then(|p| p.overlay.as_ref().map(|o| (x.seed, o)))
        });
        let swatch = match found {
            Some((seed, (position, refs))) => {
                let color = OVERLAY_COLORS[overlay.len() % OVERLAY_COLORS.len()];
                let dashed = if overlay.len() >= OVERLAY_COLORS.len() {
                    " (dashed)"
                } else {
                    ""
                };
                overlay.push(position.clone());
                reference.get_or_insert_with(|| refs.clone());
                seed_shown = Some(seed);
                format!(
                    "<span class=\"swatch\" style=\"background:rgb({},{},{})\"></span>{dashed}",
                    color.0, color.1, color.2
                )
            }
            None => "–".into(),
        };
        let mean = of.iter().map(|x| x.score).sum::<f64>() / of.len() as f64;
        let ok: Vec<f64> = of.iter().filter(|x| !x.failed).map(|x| x.metrics.rms_error_m).collect();
        let links: Vec<String> = of
            .iter()
            .map(|x| {
                format!(
                    "<a href=\"../runs/{}/{}-seed{}.html\">{}: {:.1}</a>",
                    board.controller_slugs[&x.controller], board.scenario_slugs[name], x.seed, x.seed, x.score
                )
            })
            .collect();
        let _ = writeln!(
            body,
            "<tr><td>{swatch}</td><td><a href=\"../controllers/{}.html\"><code>{}</code></a></td>{}{}{}<td class=\"runs\">{}</td></tr>",
            board.controller_slugs[&r.controller],
            escape(&r.controller),
            number(mean, 1),
            number(ok.iter().sum::<f64>() / ok.len() as f64 * 1e3, 2),
            number(of.iter().filter(|x| x.failed).count() as f64, 0),
            links.join(" ")
        );
    }
    body += "</tbody>\n</table>\n";
    let svg = match (reference, seed_shown) {
        (Some(reference), Some(seed)) => {
            let title = format!("{name}, seed {seed}: every controller's position (reference dashed black)");
            let svg = overlay_svg(&reference, &overlay, &title).ok();
            if svg.is_some() {
                let _ = writeln!(
                    body,
                    "<h2>Tracking, seed {seed}</h2>\n<img class=\"plot\" src=\"{}.svg\" alt=\"{}\">",
                    board.scenario_slugs[name],
                    escape(&title)
                );
            }
            svg
        }
        _ => None,
    };
    let html = page(
        "../../",
        &format!("Scenario {name}"),
        &[(
            "../index.html".into(),
            format!("{} v{}", board.info.name, board.info.version),
        )],
        &body,
    );
    (html, svg)
}

fn run_page(board: &Board, run: &RunResult, replay: Option<&Replay>) -> String {
    let cs = &board.controller_slugs[&run.controller];
    let ss = &board.scenario_slugs[&run.scenario];
    let mut body = format!(
        "<p><a href=\"../../controllers/{cs}.html\"><code>{}</code></a> on <a href=\"../../scenarios/{ss}.html\">{}</a>, \
         seed {}: score {:.2}{}.</p>\n",
        escape(&run.controller),
        escape(&run.scenario),
        run.seed,
        run.score,
        match &run.failure {
            Some(f) => format!(", <strong>failed</strong>: {}", escape(f)),
            None => String::new(),
        }
    );
    match replay {
        Some(r) => {
            if let Some(score) = r.score {
                if (score - run.score).abs() > 1e-9 {
                    let _ = writeln!(
                        body,
                        "<p class=\"note\">The replay scores {score:.4}, the results file {:.4}: the file was made by \
                         another version of the tool or the controller, so the plot shows today's run.</p>",
                        run.score
                    );
                }
            }
            if let Some(problem) = &r.problem {
                let _ = writeln!(body, "<p class=\"note\">{}</p>", escape(problem));
            }
            if r.plotted {
                let _ = writeln!(
                    body,
                    "<img class=\"plot\" src=\"{ss}-seed{}.svg\" alt=\"position and reference, error, pump command, pressures, valves\">",
                    run.seed
                );
            }
        }
        None => {
            let why = board
                .suite
                .as_ref()
                .err()
                .cloned()
                .unwrap_or_else(|| "not replayed".into());
            let _ = writeln!(body, "<p class=\"note\">No plot: {}.</p>", escape(&why));
        }
    }
    let show = format!(
        "valveless show --suite {} --controller {} --scenario {} --seed {} --csv trace.csv",
        shell_word(&board.info.origin),
        shell_word(&run.controller),
        shell_word(&run.scenario),
        run.seed
    );
    body += "<h2>Trace</h2>\n";
    if replay.is_some_and(|r| r.csv) {
        let _ = writeln!(
            body,
            "<p><a href=\"{ss}-seed{}.csv\" download>Download the trace as CSV</a> (one row per control period, the \
             columns of <code>valveless show --csv</code>).</p>",
            run.seed
        );
    }
    let _ = writeln!(
        body,
        "<p>The same trace, bitwise, from the command line:</p>\n<pre>{}</pre>",
        escape(&show)
    );
    body += "<h2>Metrics</h2>\n<table>\n<tbody>\n";
    if let Ok(serde_json::Value::Object(m)) = serde_json::to_value(&run.metrics) {
        for (k, v) in m {
            let _ = writeln!(
                body,
                "<tr><th><code>{}</code></th><td class=\"num\">{}</td></tr>",
                escape(&k),
                escape(&match v {
                    serde_json::Value::Number(n) => n.as_f64().map_or(n.to_string(), |x| format!("{x:.6}")),
                    serde_json::Value::Null => "–".into(),
                    other => other.to_string(),
                })
            );
        }
    }
    body += "</tbody>\n</table>\n";
    page(
        "../../../",
        &format!("{} on {}, seed {}", run.controller, run.scenario, run.seed),
        &[
            (
                "../../index.html".into(),
                format!("{} v{}", board.info.name, board.info.version),
            ),
            (format!("../../controllers/{cs}.html"), run.controller.clone()),
        ],
        &body,
    )
}

/// `word` quoted for a POSIX shell when it needs it.
fn shell_word(word: &str) -> String {
    if !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./:+=,@".contains(c))
    {
        word.to_owned()
    } else {
        format!("'{}'", word.replace('\'', "'\\''"))
    }
}
