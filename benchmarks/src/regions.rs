//! Reproductions of the working regions of §4.2 (Figs. 4.10–4.12): the Ch. 5 protocol on each
//! circuit of the comparison, its (p_a, p_b) trajectories over the analytic regions and the time
//! spent in each.
//!
//! Protocol: the built-in scenario `extend-retract` under the proportional outer loop `p` (the
//! loop of Table 5.2, which drives the pump only and so runs on every circuit), once per added
//! mass of Table 5.2 (0 … 142.8 kg, the load sweep), on the circuit of the figure:
//! - `fig-4.10`: `po-ideal` (regions I = {p_a > P01}, II = {p_b > P01});
//! - `fig-4.11`: `po-common` (I = {p_a − p_b/α > P0}, II = {p_b − p_a/α > P0});
//! - `fig-4.12`: `shuttle` and `hewett` (I = {p_a > p_b}, I' = {p_a < p_b}).
//!
//! Each period's end-of-period true pressures are placed in the analytic regions
//! ([`valveless_env::plant::analytic_charge_ports`]); the time in a region is the number of
//! periods there times the period. The region names are by the lines they open to the charge
//! line: `b_open` (I), `a_open` (II, or I' on the shuttle), `both_open` (I ∩ II) and
//! `both_closed` (III, or N on the shuttle). The oscillation and efficiency flags follow
//! [`crate::criteria`].

use std::io;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use serde::Serialize;
use valveless_controllers::make;
use valveless_env::params::{Choice, CircuitKind, PlantParams};
use valveless_env::plant::analytic_charge_ports;
use valveless_env::scenario::Scenario;

use crate::criteria::judge;
use crate::error::BenchError;
use crate::output::write_atomically;
use crate::reproduce::{PROTOCOL_SCENARIO, TABLE_5_2};
use crate::runner::run_episode;
use crate::trace::Trace;

/// The figures [`reproduce_figure`] knows.
pub const FIGURES: [&str; 3] = ["fig-4.10", "fig-4.11", "fig-4.12"];

/// The controller of the protocol.
pub const PROTOCOL_CONTROLLER: &str = "p";

/// Time spent in each analytic region [s].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct RegionTimes {
    /// Only line B open to charge: region I.
    pub b_open_s: f64,
    /// Only line A open to charge: region II (I' on the shuttle circuit).
    pub a_open_s: f64,
    /// Both lines open to charge: I ∩ II.
    pub both_open_s: f64,
    /// Both lines blocked: III (N on the shuttle circuit).
    pub both_closed_s: f64,
}

impl RegionTimes {
    /// The times of `trace`'s periods on `params`' circuit.
    pub fn of(trace: &Trace, params: &PlantParams) -> Self {
        let mut t = Self::default();
        for row in &trace.rows {
            let slot = match analytic_charge_ports(params, row.pressure_a_pa, row.pressure_b_pa) {
                [false, true] => &mut t.b_open_s,
                [true, false] => &mut t.a_open_s,
                [true, true] => &mut t.both_open_s,
                [false, false] => &mut t.both_closed_s,
            };
            *slot += trace.period_s;
        }
        t
    }

    /// The whole time [s].
    pub fn total_s(&self) -> f64 {
        self.b_open_s + self.a_open_s + self.both_open_s + self.both_closed_s
    }
}

/// One run of the load sweep.
#[derive(Clone, Debug, Serialize)]
pub struct RegionRun {
    /// The circuit (`valves.circuit`).
    pub circuit: &'static str,
    /// Added mass [kg].
    pub added_mass_kg: f64,
    /// Time in each region.
    pub regions: RegionTimes,
    /// Oscillation flag of [`crate::criteria`].
    pub oscillation: bool,
    /// Efficiency flag of [`crate::criteria`].
    pub efficient: bool,
    /// Fraction of periods flagged oscillating.
    pub oscillating_fraction: f64,
    /// RMS tracking error [m].
    pub rms_error_m: f64,
    /// Hydraulic energy the pump delivered [J].
    pub pump_delivered_j: f64,
    /// Throttling loss in the valve in the shuttle's place (shuttle, Hewett's valve or the
    /// P.O. valves) [J]: what the pump pushes through to the charge line.
    pub shuttle_valve_loss_j: f64,
    /// The recorded episode (for plots; not serialized).
    #[serde(skip)]
    pub trace: Trace,
    /// The plant's parameters (for the region boundaries of the plot; not serialized).
    #[serde(skip)]
    pub params: PlantParams,
}

/// A reproduced figure.
#[derive(Clone, Debug, Serialize)]
pub struct FigureReproduction {
    /// "4.10", "4.11" or "4.12".
    pub figure: &'static str,
    /// The controller that ran.
    pub controller: &'static str,
    /// The scenario that ran.
    pub scenario: &'static str,
    /// Seed of the episodes (sensor noise).
    pub seed: u64,
    /// One run per circuit and added mass.
    pub runs: Vec<RegionRun>,
}

/// The figure and the circuits it compares.
fn figure_circuits(name: &str) -> Result<(&'static str, &'static [CircuitKind]), BenchError> {
    Ok(match name {
        "fig-4.10" => ("4.10", &[CircuitKind::PoIdeal]),
        "fig-4.11" => ("4.11", &[CircuitKind::PoCommon]),
        "fig-4.12" => ("4.12", &[CircuitKind::Shuttle, CircuitKind::Hewett]),
        _ => {
            return Err(BenchError::UnknownReproduction {
                name: name.into(),
                known: FIGURES.join(", "),
            });
        }
    })
}

/// Runs the reproduction `name` (one of [`FIGURES`]) with sensor-noise seed `seed`.
pub fn reproduce_figure(name: &str, seed: u64) -> Result<FigureReproduction, BenchError> {
    reproduce_figure_with(name, seed, &|_| {})
}

/// [`reproduce_figure`] on plants whose parameters `adjust` changes after the circuit and the
/// added mass are set (true plant and prior alike), e.g. a reference pressure P01 swept
/// towards P0.
pub fn reproduce_figure_with(
    name: &str,
    seed: u64,
    adjust: &dyn Fn(&mut PlantParams),
) -> Result<FigureReproduction, BenchError> {
    let (figure, circuits) = figure_circuits(name)?;
    let scenario = Scenario::builtin(PROTOCOL_SCENARIO)?;
    let mut runs = Vec::new();
    for &circuit in circuits {
        for &(added_mass_kg, _, _) in &TABLE_5_2 {
            let mut episode = scenario.sample(seed)?;
            for params in [&mut episode.params, &mut episode.nominal] {
                params.valves.circuit = circuit;
                params.load.added_mass_kg = added_mass_kg;
                adjust(params);
            }
            let params = episode.params;
            let mut controller = make(PROTOCOL_CONTROLLER, &episode.nominal, &serde_json::Value::Null)?;
            let run = run_episode(episode, controller.as_mut());
            let verdict = judge(&run.trace);
            let errors = run.trace.rows.iter().map(|r| r.position_m - r.reference_m);
            let n = run.trace.rows.len().max(1) as f64;
            runs.push(RegionRun {
                circuit: circuit.name(),
                added_mass_kg,
                regions: RegionTimes::of(&run.trace, &params),
                oscillation: verdict.oscillation,
                efficient: verdict.efficient,
                oscillating_fraction: verdict.oscillating_fraction,
                rms_error_m: (errors.map(|e| e * e).sum::<f64>() / n).sqrt(),
                pump_delivered_j: run.env.plant().energy().pump_delivered_j,
                shuttle_valve_loss_j: run.env.plant().energy().shuttle_valve_loss_j,
                trace: run.trace,
                params,
            });
        }
    }
    Ok(FigureReproduction {
        figure,
        controller: PROTOCOL_CONTROLLER,
        scenario: PROTOCOL_SCENARIO,
        seed,
        runs,
    })
}

/// The reproduction as readable text: per run the share of time in each region and the flags.
pub fn format_figure(r: &FigureReproduction) -> String {
    let yes_no = |b: bool| if b { "Yes" } else { "No" };
    let mut out = format!(
        "Fig. {} ({} on scenario `{}`, seed {}): share of time per region\n",
        r.figure, r.controller, r.scenario, r.seed
    );
    out += "circuit   | added mass [kg] | B open (I) | A open (II/I') | both open (I∩II) | both closed (III/N) | oscillation | efficient | RMS error [mm] | pump [J] | valve loss [J]\n";
    out += "----------|-----------------|------------|----------------|------------------|---------------------|-------------|-----------|----------------|----------|---------------\n";
    for run in &r.runs {
        let t = &run.regions;
        let share = |x: f64| 100.0 * x / t.total_s().max(f64::MIN_POSITIVE);
        out += &format!(
            "{:<9} | {:>15.1} | {:>9.1}% | {:>13.1}% | {:>15.1}% | {:>18.1}% | {:>11} | {:>9} | {:>14.1} | {:>8.0} | {:>13.0}\n",
            run.circuit,
            run.added_mass_kg,
            share(t.b_open_s),
            share(t.a_open_s),
            share(t.both_open_s),
            share(t.both_closed_s),
            yes_no(run.oscillation),
            yes_no(run.efficient),
            1e3 * run.rms_error_m,
            run.pump_delivered_j,
            run.shuttle_valve_loss_j
        );
    }
    out
}

/// The JSON object of `valveless reproduce fig-4.1x --json`.
pub fn figure_to_json(r: &FigureReproduction) -> serde_json::Value {
    serde_json::to_value(r).unwrap_or_default()
}

/// Region shading: I ∩ II (both open), III (both closed), I, II.
const BOTH_OPEN: RGBColor = RGBColor(230, 90, 90);
const BOTH_CLOSED: RGBColor = RGBColor(120, 120, 120);
const B_OPEN: RGBColor = RGBColor(120, 170, 230);
const A_OPEN: RGBColor = RGBColor(240, 200, 110);

/// Writes `fig-{figure}-{circuit}.svg` per circuit of `r` into `dir`: the analytic regions of the
/// pressure plane shaded and the end-of-period (p_a, p_b) of every run of the load sweep on top;
/// returns the paths.
pub fn write_figure_svgs(r: &FigureReproduction, dir: &Path) -> io::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let mut circuits: Vec<&str> = r.runs.iter().map(|run| run.circuit).collect();
    circuits.dedup();
    let mut paths = Vec::new();
    for circuit in circuits {
        let runs: Vec<&RegionRun> = r.runs.iter().filter(|run| run.circuit == circuit).collect();
        let mut svg = String::new();
        draw_plane(&mut svg, r.figure, circuit, &runs).map_err(|e| io::Error::other(format!("{circuit}: {e}")))?;
        let path = dir.join(format!("fig-{}-{circuit}.svg", r.figure));
        write_atomically(&path, &svg)?;
        paths.push(path);
    }
    Ok(paths)
}

fn draw_plane(
    svg: &mut String,
    figure: &str,
    circuit: &str,
    runs: &[&RegionRun],
) -> Result<(), Box<dyn std::error::Error>> {
    let Some(params) = runs.first().map(|run| run.params) else {
        return Ok(());
    };
    let top = runs
        .iter()
        .flat_map(|run| run.trace.rows.iter())
        .map(|row| row.pressure_a_pa.max(row.pressure_b_pa))
        .filter(|p| p.is_finite())
        .fold(3.0 * params.valves.charge_pressure_pa, f64::max)
        * 1.05e-6;
    let root = SVGBackend::with_string(svg, (860, 820)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "Fig. {figure}: working regions, circuit `{circuit}`, {PROTOCOL_CONTROLLER} on {PROTOCOL_SCENARIO}"
            ),
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..top, 0.0..top)?;
    chart.configure_mesh().x_desc("p_a [MPa]").y_desc("p_b [MPa]").draw()?;
    // The regions on a grid of 200 × 200 cells, each row's runs of one colour merged into one
    // rectangle.
    let cells = 200;
    let step = top / cells as f64;
    let color_at = |i: usize, j: usize| {
        let (pa, pb) = ((i as f64 + 0.5) * step, (j as f64 + 0.5) * step);
        match analytic_charge_ports(&params, pa * 1e6, pb * 1e6) {
            [true, true] => BOTH_OPEN,
            [false, false] => BOTH_CLOSED,
            [false, true] => B_OPEN,
            [true, false] => A_OPEN,
        }
    };
    let mut shade = Vec::new();
    for j in 0..cells {
        let mut start = 0;
        for i in 1..=cells {
            if i == cells || color_at(i, j) != color_at(start, j) {
                shade.push(Rectangle::new(
                    [
                        (start as f64 * step, j as f64 * step),
                        (i as f64 * step, (j + 1) as f64 * step),
                    ],
                    color_at(start, j).mix(0.35).filled(),
                ));
                start = i;
            }
        }
    }
    chart.draw_series(shade)?;
    for (color, label) in [
        (B_OPEN, "I: line B open to charge"),
        (A_OPEN, "II (I'): line A open to charge"),
        (BOTH_OPEN, "I ∩ II: both open to charge"),
        (BOTH_CLOSED, "III (N): both blocked"),
    ] {
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label(label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], color.mix(0.5).filled()));
    }
    for (k, run) in runs.iter().enumerate() {
        let color = Palette99::pick(k).to_rgba();
        // One point per cell of 1/400 of the span, so that long episodes stay small.
        let mut seen = std::collections::HashSet::new();
        let cell = top / 400.0;
        let points: Vec<(f64, f64)> = run
            .trace
            .rows
            .iter()
            .map(|row| (row.pressure_a_pa * 1e-6, row.pressure_b_pa * 1e-6))
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .filter(|&(a, b)| seen.insert(((a / cell) as i64, (b / cell) as i64)))
            .collect();
        chart
            .draw_series(points.into_iter().map(|p| Circle::new(p, 2, color.filled())))?
            .label(format!("{} kg added", run.added_mass_kg))
            .legend(move |(x, y)| Circle::new((x + 7, y), 3, color.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    root.present()?;
    Ok(())
}
