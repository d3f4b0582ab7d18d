//! The `valveless` command line.

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use valveless_bench::plot::write_episode_svgs;
use valveless_bench::reproduce::{REPRODUCTIONS, format_table, reproduce, to_json};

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
    /// Reproduce a thesis table (table-5.2, table-5.3) and print it beside the thesis values.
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

fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
        Command::Reproduce { name, json, plot, seed } => {
            let names: Vec<&str> = if name == "all" {
                REPRODUCTIONS.to_vec()
            } else {
                vec![name.as_str()]
            };
            for name in names {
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
                            .map_err(|e| format!("{}: cannot write plots: {e}", dir.display()))?;
                    }
                    if !json {
                        println!("plots written to {}", dir.display());
                    }
                }
            }
            Ok(())
        }
    }
}
