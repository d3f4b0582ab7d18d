//! The `valveless` command line.

use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use valveless_bench::BenchError;
use valveless_bench::bench::{
    Results, describe_seeds, leaderboard_markdown, merge_results, parse_seeds, rank_with, resolve_controllers, run_one,
    run_suite, runs_csv, scenario_markdown, seed_overlap_warnings,
};
use valveless_bench::export::EpisodeTable;
use valveless_bench::plot::write_episode_svgs;
use valveless_bench::regions::{FIGURES, figure_to_json, format_figure, reproduce_figure, write_figure_svgs};
use valveless_bench::reproduce::{REPRODUCTIONS, format_table, reproduce, to_json};
use valveless_bench::suite::Suite;

#[derive(Parser)]
#[command(
    name = "valveless",
    version,
    about = "Simulate, benchmark and reproduce the thesis' pump-controlled cylinder"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Reproduce a thesis table (table-5.2, table-5.3) beside the thesis values, or the working
    /// regions of §4.2 (fig-4.10, fig-4.11, fig-4.12) on each circuit.
    Reproduce {
        /// Which reproduction, or `all`.
        name: String,
        /// Print one JSON object per reproduction instead of a table.
        #[arg(long)]
        json: bool,
        /// Write SVG plots of every row into this directory.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Seed of the sensor noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Run a benchmark suite: every (controller, scenario, seed) in parallel, scored and ranked.
    Bench {
        /// Suite: a built-in name (thesis-v1, robustness-v1) or a suite file.
        #[arg(long, default_value = "thesis-v1")]
        suite: String,
        /// Controllers, comma-separated (e.g. `p,p+vl`); `all` = every registered classical one.
        #[arg(long, default_value = "all")]
        controllers: String,
        /// Seeds per (controller, scenario): a count `5` (seeds 1…5), an inclusive range `101..105`
        /// (101, 102, 103, 104 and 105; also `101..=105`), or a list `1,7,9` (items may be ranges).
        #[arg(long, default_value = "5", value_parser = seed_list)]
        seeds: SeedList,
        /// Write the results (schema valveless.results/2) to this JSON file.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write one CSV row per run to this file.
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Write the leaderboard and the per-scenario scores as Markdown to this file.
        #[arg(long)]
        markdown: Option<PathBuf>,
        /// Write SVG plots of each controller's episode at the first seed per scenario into this
        /// directory.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Worker threads (0 = one per core). Results do not depend on it.
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Run every scenario on this preset file (e.g. one `valveless identify` wrote) instead of
        /// its own preset; each scenario's overrides still apply. The results record the file
        /// and its checksum.
        #[arg(long, value_name = "FILE")]
        preset: Option<PathBuf>,
    },
    /// Merge result files and print the ranked leaderboard.
    Leaderboard {
        /// Result files written by `valveless bench --json`.
        #[arg(required = true)]
        results: Vec<PathBuf>,
        /// Print Markdown (with the per-scenario table) instead of the terminal table.
        #[arg(long)]
        markdown: bool,
        /// Print the ranked rows as JSON (a results file's `leaderboard`) instead of a table.
        #[arg(long, conflicts_with = "markdown")]
        json: bool,
    },
    /// Write results files as a static report site (leaderboard with confidence intervals, a
    /// page per controller, scenario and run, with plots), readable offline from `file://`.
    Report {
        /// Result files written by `valveless bench --json`; files of one suite and version are
        /// merged, other suites get a board each.
        #[arg(required = true)]
        results: Vec<PathBuf>,
        /// The site's directory (replaced if it holds an earlier report; refused if it holds
        /// anything else).
        #[arg(long)]
        out: PathBuf,
        /// Also write every run's trace as CSV beside its page (large: thesis-v1 with 14
        /// controllers × 5 seeds is about 1.2 GB).
        #[arg(long)]
        traces: bool,
    },
    /// Run one episode and print its metrics (and plot it).
    Show {
        /// Controller spec, e.g. `p+vl`.
        #[arg(long)]
        controller: String,
        /// Scenario: a scenario of the suite.
        #[arg(long)]
        scenario: String,
        /// Suite the scenario belongs to.
        #[arg(long, default_value = "thesis-v1")]
        suite: String,
        /// Episode seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Write SVG plots (tracking, command, pressures, pressure plane) into this directory.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Write the episode's trace to this CSV file: one row per control period (time,
        /// reference, true and measured states, commands, the controller's diagnostics), units
        /// in the column names.
        #[arg(long, value_name = "FILE")]
        csv: Option<PathBuf>,
        /// Write the same trace to this JSON file (pandas' Table Schema layout, with the run's
        /// metadata and the columns' units): `pandas.read_json(FILE, orient="table", precise_float=True)`.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
    },
    /// Identify a rig's parameters from a recorded run and write them as a preset file
    /// (docs/identification.md).
    Identify {
        /// A candump log of the deployed loop (`valveless-controller --log`).
        #[arg(long, value_name = "FILE")]
        log: Option<PathBuf>,
        /// A `valveless show --csv` trace of the run.
        #[arg(long, value_name = "FILE")]
        trace: Option<PathBuf>,
        /// The preset to start from: a built-in name or a preset file.
        #[arg(long, default_value = "testbed")]
        preset: String,
        /// Write the identified preset to this file.
        #[arg(long, value_name = "FILE")]
        out: Option<PathBuf>,
        /// Print every identified parameter ({name, value, unit, uncertainty}) and the fit's RMS
        /// errors as JSON instead of the report.
        #[arg(long)]
        json: bool,
        /// Write the fit plot (record against the identified and the preset's replay of
        /// position and pressures) into this directory.
        #[arg(long, value_name = "DIR")]
        plot: Option<PathBuf>,
    },
}

/// The seeds of `bench --seeds` ([`parse_seeds`]), never empty.
#[derive(Clone, Debug)]
struct SeedList(Vec<u64>);

/// clap's parser for `--seeds`; clap's message names the flag and the value.
fn seed_list(text: &str) -> Result<SeedList, BenchError> {
    parse_seeds(text).map(SeedList)
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<(), BenchError> {
    match cli.command {
        Command::Reproduce { name, json, plot, seed } => {
            let names: Vec<&str> = if name == "all" {
                REPRODUCTIONS.iter().chain(&FIGURES).copied().collect()
            } else {
                vec![name.as_str()]
            };
            for name in names {
                if name.starts_with("fig-") {
                    reproduce_working_regions(name, json, plot.as_deref(), seed)?;
                    continue;
                }
                let r = reproduce(name, seed)?;
                if json {
                    println!("{}", to_json(&r));
                } else {
                    println!("{}", format_table(&r));
                }
                if let Some(dir) = &plot {
                    for row in &r.rows {
                        let stem = format!("table-{}-{}kg", r.table, row.added_mass_kg);
                        let title = format!("Table {}, {} kg added, {}", r.table, row.added_mass_kg, r.controller);
                        write_episode_svgs(&row.trace, dir, &stem, &title)
                            .map_err(|e| BenchError::io(dir, "write plots", e))?;
                    }
                    if !json {
                        println!("plots written to {}", dir.display());
                    }
                }
            }
            Ok(())
        }
        Command::Bench {
            suite,
            controllers,
            seeds,
            json,
            csv,
            markdown,
            plot,
            threads,
            quiet,
            preset,
        } => {
            let mut suite = Suite::load(&suite)?;
            if let Some(path) = &preset {
                suite.on_preset_file(path)?;
            }
            let controllers = resolve_controllers(&controllers)?;
            let SeedList(seeds) = seeds;
            for warning in seed_overlap_warnings(&controllers, &seeds) {
                eprintln!("{warning}");
            }
            // An output that cannot be written is refused before the run, not after it.
            for path in [&json, &csv, &markdown].into_iter().flatten() {
                valveless_bench::output::prepare(path)
                    .map_err(|e| BenchError::io(path, "create the directory of", e))?;
            }
            let pool = rayon_pool(threads)?;
            let total = controllers.len() * suite.scenarios.len() * seeds.len();
            let bar = progress_bar(total as u64, quiet);
            let results =
                pool.install(|| run_suite(&suite, &controllers, &seeds, &|done, _| bar.set_position(done as u64)));
            bar.finish_and_clear();
            println!(
                "suite `{}` v{}: {} controllers × {} scenarios × {} seeds = {} runs in {:.1} s\n",
                suite.name,
                suite.version,
                controllers.len(),
                suite.scenarios.len(),
                seeds.len(),
                results.runs.len(),
                results.wall_time_s
            );
            println!("{}", leaderboard_markdown(&results.leaderboard));
            for r in results.runs.iter().filter(|r| r.failed) {
                println!(
                    "failed: {} on {} seed {}: {}",
                    r.controller,
                    r.scenario,
                    r.seed,
                    r.failure.as_deref().unwrap_or("")
                );
            }
            if let Some(path) = json {
                write_atomically(&path, &pretty_json(&results))?;
            }
            if let Some(path) = csv {
                write_atomically(&path, &runs_csv(&results.runs))?;
            }
            if let Some(path) = markdown {
                let text = format!(
                    "## Leaderboard: suite `{}` v{}, seeds {}\n\n{}\n### Score per scenario\n\n{}",
                    suite.name,
                    suite.version,
                    describe_seeds(&seeds),
                    leaderboard_markdown(&results.leaderboard),
                    scenario_markdown(&results.leaderboard)
                );
                write_atomically(&path, &text)?;
            }
            if let Some(dir) = plot {
                for controller in &controllers {
                    for (i, s) in suite.scenarios.iter().enumerate() {
                        show_episode(
                            &suite,
                            controller,
                            i,
                            seeds[0],
                            Some(&dir),
                            &format!("{}-{}", s.name, controller),
                        )?;
                    }
                }
                println!("plots written to {}", dir.display());
            }
            Ok(())
        }
        Command::Leaderboard {
            results,
            markdown,
            json,
        } => {
            let files = results
                .iter()
                .map(|path| Ok((path.display().to_string(), Results::load(path)?)))
                .collect::<Result<Vec<_>, BenchError>>()?;
            let (runs, order) = merge_results(&files)?;
            let rows = rank_with(&runs, &order);
            if json {
                println!("{}", pretty_json(&rows));
                return Ok(());
            }
            print!("{}", leaderboard_markdown(&rows));
            if markdown {
                print!("\n{}", scenario_markdown(&rows));
            }
            Ok(())
        }
        Command::Identify {
            log,
            trace,
            preset,
            out,
            json,
            plot,
        } => {
            let request = valveless_bench::identify::Request {
                log,
                trace,
                preset,
                out,
                json,
                plot,
            };
            print!("{}", valveless_bench::identify::run(&request)?);
            Ok(())
        }
        Command::Report { results, out, traces } => {
            let files = results
                .iter()
                .map(|path| Ok((path.display().to_string(), Results::load(path)?)))
                .collect::<Result<Vec<_>, BenchError>>()?;
            let command = std::iter::once("valveless".to_owned())
                .chain(std::env::args().skip(1))
                .collect::<Vec<_>>()
                .join(" ");
            let started = std::time::Instant::now();
            let options = valveless_bench::report::ReportOptions { out, traces, command };
            let summary = valveless_bench::report::write_report(&files, &options)?;
            println!(
                "report written to {}: {} pages, {} files, {:.1} MB, {} runs replayed ({} scoring otherwise than recorded) in {:.1} s; open {}",
                options.out.display(),
                summary.pages,
                summary.files,
                summary.bytes as f64 / 1e6,
                summary.replayed,
                summary.differing,
                started.elapsed().as_secs_f64(),
                options.out.join("index.html").display()
            );
            Ok(())
        }
        Command::Show {
            controller,
            scenario,
            suite,
            seed,
            plot,
            csv,
            json,
        } => {
            let mut suite = Suite::load(&suite)?;
            // A scenario of the suite, else a built-in scenario or a scenario file.
            let resolved = suite.resolve_scenario(&scenario, None, None)?;
            let index = match suite.scenarios.iter().position(|s| s.name == resolved.name) {
                Some(i) => i,
                None => {
                    suite.scenarios.push(resolved);
                    suite.scenarios.len() - 1
                }
            };
            resolve_controllers(&controller)?;
            // Refused, naming the circuit, if it needs hardware the scenario's circuit lacks.
            let prior = suite.scenarios[index].scenario.sample(seed)?.nominal;
            valveless_controllers::make(&controller, &prior, &serde_json::Value::Null)?;
            let result = run_one(&suite, &controller, index, seed);
            println!("{}", pretty_json(&result));
            if let Some(dir) = plot {
                show_episode(
                    &suite,
                    &controller,
                    index,
                    seed,
                    Some(&dir),
                    &format!("{scenario}-{controller}"),
                )?;
                // Notes go to stderr: stdout holds only the metrics JSON.
                eprintln!("plots written to {}", dir.display());
            }
            if csv.is_some() || json.is_some() {
                let s = &suite.scenarios[index];
                let episode = s.scenario.sample(seed)?;
                let mut c = valveless_controllers::make(&controller, &episode.nominal, &serde_json::Value::Null)?;
                let table = EpisodeTable::record(&scenario, &suite.name, &controller, episode, c.as_mut());
                if let Some(path) = csv {
                    write_atomically(&path, &table.to_csv()).map_err(|e| with_flag("--csv", e))?;
                    eprintln!("trace written to {}", path.display());
                }
                if let Some(path) = json {
                    write_atomically(&path, &table.to_json()).map_err(|e| with_flag("--json", e))?;
                    eprintln!("trace written to {}", path.display());
                }
            }
            Ok(())
        }
    }
}

/// `e` with the flag that named its file before the path (`--csv out/a.csv: cannot write: …`).
fn with_flag(flag: &str, e: BenchError) -> BenchError {
    match e {
        BenchError::Io { path, action, source } => BenchError::Io {
            path: format!("{flag} {path}"),
            action,
            source,
        },
        other => other,
    }
}

/// Runs one episode again and writes its plots.
fn show_episode(
    suite: &Suite,
    controller: &str,
    index: usize,
    seed: u64,
    dir: Option<&Path>,
    stem: &str,
) -> Result<(), BenchError> {
    let s = &suite.scenarios[index];
    let episode = s.scenario.sample(seed)?;
    let mut c = valveless_controllers::make(controller, &episode.nominal, &serde_json::Value::Null)?;
    let run = valveless_bench::runner::run_episode(episode, c.as_mut());
    if let Some(dir) = dir {
        // A file name of the spec: `adaptive+vl` → `adaptive_vl`, `policy:policies/ppo-vl` →
        // `policy_policies_ppo-vl`.
        let stem = valveless_bench::report::html::slug(stem);
        write_episode_svgs(
            &run.trace,
            dir,
            &stem,
            &format!("{} on {} (seed {seed})", controller, s.name),
        )
        .map_err(|e| BenchError::io(dir, "write plots", e))?;
    }
    Ok(())
}

/// `valveless reproduce fig-4.1x`: the working regions of §4.2 ([`valveless_bench::regions`]).
fn reproduce_working_regions(name: &str, json: bool, plot: Option<&Path>, seed: u64) -> Result<(), BenchError> {
    let r = reproduce_figure(name, seed)?;
    if json {
        println!("{}", figure_to_json(&r));
    } else {
        println!("{}", format_figure(&r));
    }
    if let Some(dir) = plot {
        write_figure_svgs(&r, dir).map_err(|e| BenchError::io(dir, "write plots", e))?;
    }
    Ok(())
}

/// Writes `text` to `path` through a temporary file and a rename, so a reader never sees half.
fn write_atomically(path: &Path, text: &str) -> Result<(), BenchError> {
    valveless_bench::output::write_atomically(path, text).map_err(|e| BenchError::io(path, "write", e))
}

/// Pretty JSON of a result: plain structs of numbers, strings and lists, which serde_json always
/// serializes (non-finite numbers become `null`).
fn pretty_json(value: &impl serde::Serialize) -> String {
    serde_json::to_string_pretty(value).unwrap_or_default()
}

fn rayon_pool(threads: usize) -> Result<rayon::ThreadPool, BenchError> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| BenchError::Threads {
            threads,
            reason: e.to_string(),
        })
}

fn progress_bar(total: u64, quiet: bool) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total);
    if let Ok(style) = indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs {elapsed}") {
        bar.set_style(style);
    }
    bar
}
