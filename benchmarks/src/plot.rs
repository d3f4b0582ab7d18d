//! SVG plots of one recorded episode ([`Trace`]): the time series and the pressure plane.
//!
//! [`write_episode_svgs`] writes two files per episode:
//!
//! - `{stem}-time.svg`: three stacked panels sharing the time axis t [s]:
//!   (a) position: the reference x_d (dashed) and the true position x [mm];
//!   (b) pressures p_a and p_b [MPa]: the lowest-to-highest value within each control period
//!   (`pressure_*_range_pa`) as a light band, the end-of-period value as a line, and the charge
//!   pressure P0 as a dashed horizontal line;
//!   (c) commands: the pump current [mA] on the left axis and the openings of the flow control
//!   valves 4a (solid) and 4b (dashed) [0..1] on a secondary right axis.
//! - `{stem}-pressure-plane.svg`: the pressure plane p_a vs p_b [MPa] of thesis Figs. 4.12, 5.8,
//!   5.11 and 5.15, with equal scales on both axes so that the switching line p_a = p_b of the
//!   shuttle valve (dashed) lies at 45°, and the charge-pressure lines p_a = P0 and p_b = P0
//!   (dotted). The end-of-period pressures are drawn as the trajectory line. A trace has one row
//!   per control period (50 Hz), so a limit cycle of the shuttle valve that is faster than that
//!   aliases in the line; each row therefore also contributes the two opposite corners of its
//!   per-period range box, (min p_a, max p_b) and (max p_a, min p_b), as small points. They are
//!   corners of the box spanned by the period's extremes, not simultaneous samples; for the
//!   alternating cycle of Fig. 5.8 (one port at charge pressure while the other is high) they
//!   are the two ends of the cycle. Points closer than 1/500 of the axis span are drawn once so
//!   that long episodes stay small.
//!
//! For the report site ([`crate::report`]), [`run_svg`] draws one run in five panels and
//! [`overlay_svg`] every controller's position on one scenario, each series thinned by
//! [`decimate`] so that a long run's plot stays as small as a short one's.
//!
//! Values are converted from SI only here: m → mm, Pa → MPa. Non-finite values (a diverged
//! episode) break the lines instead of being drawn; an empty trace gives empty axes.
//!
//! Each file is rendered into a string first and then written to `{file}.tmp` and renamed, so a
//! reader never sees a half-written plot.

use std::collections::HashSet;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use crate::trace::{Trace, TraceRow};

/// Width and height of `{stem}-time.svg` [px].
const TIME_SIZE: (u32, u32) = (1000, 1200);
/// Width and height of `{stem}-pressure-plane.svg` [px].
const PLANE_SIZE: (u32, u32) = (820, 820);
/// Pa → MPa.
const MPA_PER_PA: f64 = 1e-6;
/// m → mm.
const MM_PER_M: f64 = 1e3;

/// Fonts of the panel captions, the axis descriptions and the legends.
const CAPTION_FONT: (&str, u32) = ("sans-serif", 22);
const DESC_FONT: (&str, u32) = ("sans-serif", 16);
const LEGEND_FONT: (&str, u32) = ("sans-serif", 13);
/// Sizes of the axis label areas, the margins and the legend marks [px].
const X_LABEL_AREA: u32 = 45;
const Y_LABEL_AREA: u32 = 75;
const MARGIN: u32 = 10;
const LEGEND_LENGTH: i32 = 20;

/// Colours: p_a / valve 4a, p_b / valve 4b, the pump current, the point sets of the pressure plane.
const COLOR_A: RGBColor = RGBColor(200, 30, 30);
const COLOR_B: RGBColor = RGBColor(30, 70, 200);
const COLOR_PUMP: RGBColor = RGBColor(20, 20, 20);
const COLOR_A_HIGH: RGBColor = RGBColor(230, 120, 0);
const COLOR_B_HIGH: RGBColor = RGBColor(0, 150, 90);

type DrawResult = Result<(), DrawingAreaErrorKind<io::Error>>;

/// A pixel position on the backend (plotters' `BackendCoord`).
type Pixel = (i32, i32);

/// Writes `{stem}-time.svg` and `{stem}-pressure-plane.svg` of `trace` into `dir` and returns
/// their paths, in that order.
///
/// `dir` is created if missing. `title` is prefixed to every panel's caption (e.g.
/// `"Table 5.2, 61.2 kg added: pressures"`). The contents of the two files are described in the
/// [module docs](self). Each file is written atomically (to `{file}.tmp`, then renamed).
///
/// # Errors
///
/// [`io::ErrorKind::InvalidInput`] if `stem` is empty or contains a path separator; otherwise
/// any error of creating `dir`, rendering (mapped to [`io::ErrorKind::Other`] with the file
/// name in the message) or writing the files.
pub fn write_episode_svgs(trace: &Trace, dir: &Path, stem: &str, title: &str) -> io::Result<Vec<PathBuf>> {
    if stem.is_empty() || stem.contains(['/', '\\']) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("plot stem {stem:?} must be a non-empty file name without path separators"),
        ));
    }
    fs::create_dir_all(dir)?;
    let time = dir.join(format!("{stem}-time.svg"));
    let plane = dir.join(format!("{stem}-pressure-plane.svg"));
    let time_svg = render(&time, TIME_SIZE, |root| draw_time_series(root, trace, title))?;
    let plane_svg = render(&plane, PLANE_SIZE, |root| draw_pressure_plane(root, trace, title))?;
    crate::output::write_atomically(&time, &time_svg)
        .map_err(|e| io::Error::new(e.kind(), format!("cannot write {}: {e}", time.display())))?;
    crate::output::write_atomically(&plane, &plane_svg)
        .map_err(|e| io::Error::new(e.kind(), format!("cannot write {}: {e}", plane.display())))?;
    Ok(vec![time, plane])
}

/// Renders one SVG of `size` into a string; `path` only names the file in error messages.
fn render(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> DrawResult,
) -> io::Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE)
            .and_then(|()| draw(&root))
            .and_then(|()| root.present())
            .map_err(|e| io::Error::other(format!("cannot plot {}: {e}", path.display())))?;
    }
    Ok(svg)
}

/// Draws the three time panels (position, pressures, commands) onto `root`.
fn draw_time_series(root: &DrawingArea<SVGBackend<'_>, Shift>, trace: &Trace, title: &str) -> DrawResult {
    let rows = &trace.rows;
    let time = time_range(rows);
    let panels = root.split_evenly((3, 1));

    // (a) position. Panels (a) and (b) leave room for the right axis of (c) so that the time
    // axes line up.
    let position = padded_range(
        rows.iter()
            .flat_map(|r| [r.reference_m, r.position_m])
            .map(|x| x * MM_PER_M),
    );
    let mut chart = ChartBuilder::on(&panels[0])
        .caption(format!("{title}: position"), CAPTION_FONT)
        .margin(MARGIN)
        .margin_right(MARGIN + Y_LABEL_AREA)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(time.clone(), position)?;
    configure_mesh(&mut chart, None, "x [mm]")?;
    let reference = BLACK.stroke_width(1);
    for (i, run) in finite_runs(rows.iter().map(|r| (r.time_s, r.reference_m * MM_PER_M)))
        .into_iter()
        .enumerate()
    {
        let series = chart.draw_series(DashedLineSeries::new(run, 6, 4, reference))?;
        if i == 0 {
            series.label("reference x_d").legend(legend_dashed(reference));
        }
    }
    let true_position = COLOR_B.stroke_width(2);
    for (i, run) in finite_runs(rows.iter().map(|r| (r.time_s, r.position_m * MM_PER_M)))
        .into_iter()
        .enumerate()
    {
        let series = chart.draw_series(LineSeries::new(run, true_position))?;
        if i == 0 {
            series.label("position x").legend(legend_line(true_position));
        }
    }
    draw_legend(&mut chart)?;

    // (b) pressures.
    let mut chart = ChartBuilder::on(&panels[1])
        .caption(format!("{title}: pressures"), CAPTION_FONT)
        .margin(MARGIN)
        .margin_right(MARGIN + Y_LABEL_AREA)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(time.clone(), pressure_range_mpa(trace))?;
    configure_mesh(&mut chart, None, "p [MPa]")?;
    for port in [Port::A, Port::B] {
        let name = port.pressure_name();
        let band = port.color().mix(0.25).filled();
        let bands = finite_runs_by(rows.iter().map(|r| {
            let [lo, hi] = port.pressure_range_pa(r).map(|p| p * MPA_PER_PA);
            [r.time_s, lo, hi]
                .iter()
                .all(|v| v.is_finite())
                .then_some((r.time_s, lo, hi))
        }));
        for (i, run) in bands.into_iter().enumerate() {
            // The lower edge forwards, then the upper edge backwards.
            let outline: Vec<(f64, f64)> = run
                .iter()
                .map(|&(t, lo, _)| (t, lo))
                .chain(run.iter().rev().map(|&(t, _, hi)| (t, hi)))
                .collect();
            let series = chart.draw_series([Polygon::new(outline, band)])?;
            if i == 0 {
                series
                    .label(format!("{name} min..max in period"))
                    .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + LEGEND_LENGTH, y + 5)], band));
            }
        }
        let line = port.color().stroke_width(2);
        let ends = finite_runs(rows.iter().map(|r| (r.time_s, port.pressure_pa(r) * MPA_PER_PA)));
        for (i, run) in ends.into_iter().enumerate() {
            let series = chart.draw_series(LineSeries::new(run, line))?;
            if i == 0 {
                series.label(format!("{name} end of period")).legend(legend_line(line));
            }
        }
    }
    draw_charge_pressure(&mut chart, trace, &time)?;
    draw_legend(&mut chart)?;

    // (c) commands: the pump current on the left axis, the valve openings on the right axis.
    let current = padded_range(rows.iter().map(|r| r.pump_current_ma).chain([0.0]));
    let mut chart = ChartBuilder::on(&panels[2])
        .caption(format!("{title}: commands"), CAPTION_FONT)
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .right_y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(time.clone(), current)?
        .set_secondary_coord(time, -0.05..1.05);
    configure_mesh(&mut chart, Some("t [s]"), "pump current [mA]")?;
    chart
        .configure_secondary_axes()
        .y_desc("valve opening [0..1]")
        .axis_desc_style(DESC_FONT)
        .draw()?;
    let pump = COLOR_PUMP.stroke_width(2);
    for (i, run) in finite_runs(rows.iter().map(|r| (r.time_s, r.pump_current_ma)))
        .into_iter()
        .enumerate()
    {
        let series = chart.draw_series(LineSeries::new(run, pump))?;
        if i == 0 {
            series.label("pump current").legend(legend_line(pump));
        }
    }
    for port in [Port::A, Port::B] {
        let style = port.color().stroke_width(1);
        let openings = finite_runs(rows.iter().map(|r| (r.time_s, port.valve_opening(r))));
        for (i, run) in openings.into_iter().enumerate() {
            // 4b dashed, so that it stays visible where both valves are closed.
            let series = match port {
                Port::A => chart.draw_secondary_series(LineSeries::new(run, style))?,
                Port::B => chart.draw_secondary_series(DashedLineSeries::new(run, 6, 4, style))?,
            };
            if i == 0 {
                match port {
                    Port::A => series.label(port.valve_name()).legend(legend_line(style)),
                    Port::B => series.label(port.valve_name()).legend(legend_dashed(style)),
                };
            }
        }
    }
    draw_legend(&mut chart)
}

/// Draws the pressure plane p_a vs p_b onto `root`.
fn draw_pressure_plane(root: &DrawingArea<SVGBackend<'_>, Shift>, trace: &Trace, title: &str) -> DrawResult {
    let rows = &trace.rows;
    // One range for both axes (and a square plot area), so that p_a = p_b is the 45° diagonal.
    let range = pressure_range_mpa(trace);
    let mut chart = ChartBuilder::on(root)
        .caption(format!("{title}: pressure plane"), CAPTION_FONT)
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(range.clone(), range.clone())?;
    configure_mesh(&mut chart, Some("p_a [MPa]"), "p_b [MPa]")?;

    let diagonal = BLACK.mix(0.6).stroke_width(1);
    chart
        .draw_series(DashedLineSeries::new(
            [(range.start, range.start), (range.end, range.end)],
            8,
            5,
            diagonal,
        ))?
        .label("p_a = p_b (shuttle valve switches)")
        .legend(legend_dashed(diagonal));
    let charge_mpa = trace.charge_pressure_pa * MPA_PER_PA;
    if charge_mpa.is_finite() {
        let dotted = BLACK.stroke_width(1);
        let vertical = DashedLineSeries::new([(charge_mpa, range.start), (charge_mpa, range.end)], 2, 4, dotted);
        let horizontal = DashedLineSeries::new([(range.start, charge_mpa), (range.end, charge_mpa)], 2, 4, dotted);
        chart
            .draw_series(vertical.into_iter().chain(horizontal))?
            .label("p_a = P0, p_b = P0 (charge pressure)")
            .legend(move |(x, y)| DashedPathElement::new([(x, y), (x + LEGEND_LENGTH, y)], 2, 4, dotted));
    }

    let line = COLOR_B.stroke_width(2);
    let trajectory = finite_runs(
        rows.iter()
            .map(|r| (r.pressure_a_pa * MPA_PER_PA, r.pressure_b_pa * MPA_PER_PA)),
    );
    for (i, run) in trajectory.into_iter().enumerate() {
        let series = chart.draw_series(LineSeries::new(run, line))?;
        if i == 0 {
            series.label("(p_a, p_b) end of period").legend(legend_line(line));
        }
    }

    // The per-period range corners on top of the line, one point per grid cell of 1/500 of
    // the span. Index 0 of a range is the lowest value of the period, 1 the highest.
    let cell = (range.end - range.start) / 500.0;
    for (color, name, [a, b]) in [
        (COLOR_B_HIGH, "(min p_a, max p_b) in period", [0, 1]),
        (COLOR_A_HIGH, "(max p_a, min p_b) in period", [1, 0]),
    ] {
        let mut seen = HashSet::new();
        let points: Vec<(f64, f64)> = rows
            .iter()
            .map(|r| {
                (
                    r.pressure_a_range_pa[a] * MPA_PER_PA,
                    r.pressure_b_range_pa[b] * MPA_PER_PA,
                )
            })
            .filter(|&(pa, pb)| pa.is_finite() && pb.is_finite())
            .filter(|&(pa, pb)| seen.insert(((pa / cell).round() as i64, (pb / cell).round() as i64)))
            .collect();
        let style = color.filled();
        chart
            .draw_series(points.into_iter().map(|p| Circle::new(p, 2, style)))?
            .label(name)
            .legend(move |(x, y)| Circle::new((x + LEGEND_LENGTH / 2, y), 3, style));
    }
    draw_legend(&mut chart)
}

/// Width and height of a run's plot in the report ([`run_svg`]) [px].
const RUN_SIZE: (u32, u32) = (900, 1150);
/// Width and height of a scenario's overlay of every controller ([`overlay_svg`]) [px].
const OVERLAY_SIZE: (u32, u32) = (900, 420);
/// Buckets of [`decimate`] in the report's plots: one per four pixels of the time axis, each
/// drawn as its lowest and highest point.
pub const DECIMATION_BUCKETS: usize = 200;
/// Line colours of the overlay, in the order of the controllers (then again, dashed).
pub const OVERLAY_COLORS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Points of a time series thinned for a plot without losing its peaks: the points are cut into
/// `buckets` runs of equal length and each run is replaced by its lowest and its highest point,
/// in time order (one point if they coincide). The drawn line then reaches every extreme of
/// the series; what goes is the order of the wiggles within a bucket, finer than the plot's
/// pixels. A series of at most 2 · `buckets` points is returned as it is.
pub fn decimate(points: &[(f64, f64)], buckets: usize) -> Vec<(f64, f64)> {
    if buckets == 0 || points.len() <= 2 * buckets {
        return points.to_vec();
    }
    let size = points.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(2 * buckets);
    for chunk in points.chunks(size) {
        let lowest = (0..chunk.len()).min_by(|&a, &b| chunk[a].1.total_cmp(&chunk[b].1));
        let highest = (0..chunk.len()).max_by(|&a, &b| chunk[a].1.total_cmp(&chunk[b].1));
        if let (Some(lo), Some(hi)) = (lowest, highest) {
            let (first, second) = (lo.min(hi), lo.max(hi));
            out.push(chunk[first]);
            if second != first {
                out.push(chunk[second]);
            }
        }
    }
    out
}

/// A band (t, low, high) thinned as [`decimate`] thins a line: each bucket becomes its first and
/// last time with the bucket's lowest low and highest high, so the band still covers every peak.
fn decimate_band(band: &[(f64, f64, f64)], buckets: usize) -> Vec<(f64, f64, f64)> {
    if buckets == 0 || band.len() <= 2 * buckets {
        return band.to_vec();
    }
    let size = band.len().div_ceil(buckets);
    band.chunks(size)
        .flat_map(|chunk| {
            let lo = chunk.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
            let hi = chunk.iter().map(|p| p.2).fold(f64::NEG_INFINITY, f64::max);
            let (first, last) = (chunk[0].0, chunk[chunk.len() - 1].0);
            [(first, lo, hi), (last, lo, hi)]
        })
        .collect()
}

/// The finite runs of `points`, each [decimated](decimate) to its share of
/// [`DECIMATION_BUCKETS`] over `total` points.
fn thinned_runs(points: impl Iterator<Item = (f64, f64)>, total: usize) -> Vec<Vec<(f64, f64)>> {
    finite_runs(points)
        .into_iter()
        .map(|run| {
            let buckets = (DECIMATION_BUCKETS * run.len()).div_ceil(total.max(1));
            decimate(&run, buckets.max(1))
        })
        .collect()
}

/// A run's plot for the report as SVG text: five panels sharing the time axis t [s], each
/// series [decimated](decimate) to about [`DECIMATION_BUCKETS`] buckets: (a) the reference x_d
/// (wide, grey) and the position x [mm]; (b) the tracking error x_d − x [mm] (the one the metrics
/// measure, at the end of each period); (c) the pump current [mA]; (d) the pressures p_a and
/// p_b [MPa], each as the band of its lowest to highest value within the periods, with the
/// charge pressure P0 dashed; (e) the openings of valves 4a (wide) and 4b (thin). Lines are
/// solid (a dashed series is one SVG element per dash) and the grid has no minor lines.
pub fn run_svg(trace: &Trace, title: &str) -> io::Result<String> {
    render(Path::new(title), RUN_SIZE, |root| draw_run(root, trace, title))
}

fn draw_run(root: &DrawingArea<SVGBackend<'_>, Shift>, trace: &Trace, title: &str) -> DrawResult {
    let rows = &trace.rows;
    let n = rows.len();
    let time = time_range(rows);
    let panels = root.split_evenly((5, 1));
    let panel = |i: usize, caption: &str, y: std::ops::Range<f64>, y_desc: &str| {
        let mut chart = ChartBuilder::on(&panels[i])
            .caption(format!("{title}: {caption}"), DESC_FONT)
            .margin(MARGIN)
            .x_label_area_size(if i == 4 { X_LABEL_AREA } else { 25 })
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(time.clone(), y)?;
        configure_light_mesh(&mut chart, (i == 4).then_some("t [s]"), y_desc)?;
        Ok::<_, DrawingAreaErrorKind<io::Error>>(chart)
    };

    let mut chart = panel(
        0,
        "position",
        padded_range(
            rows.iter()
                .flat_map(|r| [r.reference_end_m, r.position_m])
                .map(|x| x * MM_PER_M),
        ),
        "x [mm]",
    )?;
    // Solid lines throughout: a dashed series is one SVG element per dash.
    let reference = BLACK.mix(0.55).stroke_width(3);
    for (i, run) in thinned_runs(rows.iter().map(|r| (r.time_s, r.reference_end_m * MM_PER_M)), n)
        .into_iter()
        .enumerate()
    {
        let series = chart.draw_series(LineSeries::new(run, reference))?;
        if i == 0 {
            series.label("reference x_d").legend(legend_line(reference));
        }
    }
    let position = COLOR_B.stroke_width(2);
    for (i, run) in thinned_runs(rows.iter().map(|r| (r.time_s, r.position_m * MM_PER_M)), n)
        .into_iter()
        .enumerate()
    {
        let series = chart.draw_series(LineSeries::new(run, position))?;
        if i == 0 {
            series.label("position x").legend(legend_line(position));
        }
    }
    draw_legend(&mut chart)?;

    let error = |r: &TraceRow| (r.reference_end_m - r.position_m) * MM_PER_M;
    let mut chart = panel(
        1,
        "tracking error",
        padded_range(rows.iter().map(error).chain([0.0])),
        "x_d − x [mm]",
    )?;
    for run in thinned_runs(rows.iter().map(|r| (r.time_s, error(r))), n) {
        chart.draw_series(LineSeries::new(run, COLOR_A.stroke_width(1)))?;
    }

    let mut chart = panel(
        2,
        "pump command",
        padded_range(rows.iter().map(|r| r.pump_current_ma).chain([0.0])),
        "pump current [mA]",
    )?;
    for run in thinned_runs(rows.iter().map(|r| (r.time_s, r.pump_current_ma)), n) {
        chart.draw_series(LineSeries::new(run, COLOR_PUMP.stroke_width(1)))?;
    }

    let mut chart = panel(3, "pressures", pressure_range_mpa(trace), "p [MPa]")?;
    for port in [Port::A, Port::B] {
        let band = port.color().mix(0.45).filled();
        let bands = finite_runs_by(rows.iter().map(|r| {
            let [lo, hi] = port.pressure_range_pa(r).map(|p| p * MPA_PER_PA);
            [r.time_s, lo, hi]
                .iter()
                .all(|v| v.is_finite())
                .then_some((r.time_s, lo, hi))
        }));
        for (i, run) in bands.into_iter().enumerate() {
            let buckets = (DECIMATION_BUCKETS * run.len()).div_ceil(n.max(1));
            let run = decimate_band(&run, buckets.max(1));
            let outline: Vec<(f64, f64)> = run
                .iter()
                .map(|&(t, lo, _)| (t, lo))
                .chain(run.iter().rev().map(|&(t, _, hi)| (t, hi)))
                .collect();
            let series = chart.draw_series([Polygon::new(outline, band)])?;
            if i == 0 {
                series
                    .label(format!("{} min..max in period", port.pressure_name()))
                    .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + LEGEND_LENGTH, y + 5)], band));
            }
        }
    }
    draw_charge_pressure(&mut chart, trace, &time)?;
    draw_legend(&mut chart)?;

    let mut chart = panel(4, "valves", -0.05..1.05, "opening [0..1]")?;
    for port in [Port::A, Port::B] {
        // 4a wider, so that it stays visible where both valves are closed.
        let style = match port {
            Port::A => port.color().mix(0.6).stroke_width(4),
            Port::B => port.color().stroke_width(1),
        };
        for (i, run) in thinned_runs(rows.iter().map(|r| (r.time_s, port.valve_opening(r))), n)
            .into_iter()
            .enumerate()
        {
            let series = chart.draw_series(LineSeries::new(run, style))?;
            if i == 0 {
                series
                    .label(port.valve_name().trim_end_matches(" (right axis)"))
                    .legend(legend_line(style));
            }
        }
    }
    draw_legend(&mut chart)
}

/// The positions of several runs of one scenario over their common reference, as SVG text: the
/// reference x_d wide and grey, run k in [`OVERLAY_COLORS`]`[k % 10]` (thinner from the 11th on),
/// every series [decimated](decimate); the legend is the caller's (the report's table).
pub fn overlay_svg(reference: &[(f64, f64)], runs: &[Vec<(f64, f64)>], title: &str) -> io::Result<String> {
    render(Path::new(title), OVERLAY_SIZE, |root| {
        let all = || runs.iter().flatten().chain(reference);
        let (t0, t1) = finite_min_max(all().map(|p| p.0)).unwrap_or((0.0, 1.0));
        let time = if t1 > t0 { t0..t1 } else { t0..t0 + 1.0 };
        let y = padded_range(all().map(|p| p.1 * MM_PER_M));
        let mut chart = ChartBuilder::on(root)
            .caption(title, DESC_FONT)
            .margin(MARGIN)
            .x_label_area_size(X_LABEL_AREA)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(time, y)?;
        configure_light_mesh(&mut chart, Some("t [s]"), "x [mm]")?;
        let mm = |points: &[(f64, f64)]| points.iter().map(|&(t, x)| (t, x * MM_PER_M)).collect::<Vec<_>>();
        // The reference under the runs, wide and grey; from the 11th run on the colours repeat
        // thinner.
        for part in thinned_runs(mm(reference).into_iter(), reference.len()) {
            chart.draw_series(LineSeries::new(part, BLACK.mix(0.35).stroke_width(5)))?;
        }
        for (k, run) in runs.iter().enumerate() {
            let width = if k < OVERLAY_COLORS.len() { 2 } else { 1 };
            let style = OVERLAY_COLORS[k % OVERLAY_COLORS.len()].stroke_width(width);
            for part in thinned_runs(mm(run).into_iter(), run.len()) {
                chart.draw_series(LineSeries::new(part, style))?;
            }
        }
        Ok(())
    })
}

/// Draws the grid and the axes of `chart` with the descriptions `x_desc` (none on the upper
/// panels of a shared time axis) and `y_desc`.
fn configure_mesh<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    x_desc: Option<&str>,
    y_desc: &str,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let mut mesh = chart.configure_mesh();
    mesh.light_line_style(BLACK.mix(0.05))
        .y_desc(y_desc)
        .axis_desc_style(DESC_FONT);
    if let Some(x_desc) = x_desc {
        mesh.x_desc(x_desc);
    }
    mesh.draw()
}

/// The charge pressure P0 as a dashed horizontal line over `time` (if it is finite).
fn draw_charge_pressure<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    trace: &Trace,
    time: &std::ops::Range<f64>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let charge_mpa = trace.charge_pressure_pa * MPA_PER_PA;
    if charge_mpa.is_finite() {
        let style = BLACK.stroke_width(1);
        chart
            .draw_series(DashedLineSeries::new(
                [(time.start, charge_mpa), (time.end, charge_mpa)],
                6,
                4,
                style,
            ))?
            .label("charge pressure P0")
            .legend(legend_dashed(style));
    }
    Ok(())
}

/// [`configure_mesh`] without the minor grid lines (each one is an SVG element), for the
/// report's many small plots.
fn configure_light_mesh<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    x_desc: Option<&str>,
    y_desc: &str,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let mut mesh = chart.configure_mesh();
    mesh.max_light_lines(0)
        .x_labels(8)
        .y_labels(4)
        .y_desc(y_desc)
        .axis_desc_style(DESC_FONT);
    if let Some(x_desc) = x_desc {
        mesh.x_desc(x_desc);
    }
    mesh.draw()
}

/// Draws the legend of `chart` in its upper right corner.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .label_font(LEGEND_FONT)
        .draw()
}

/// A legend entry: a solid line in `style`.
fn legend_line(style: ShapeStyle) -> impl Fn(Pixel) -> PathElement<Pixel> {
    move |(x, y)| PathElement::new([(x, y), (x + LEGEND_LENGTH, y)], style)
}

/// A legend entry: a dashed line in `style`.
fn legend_dashed(style: ShapeStyle) -> impl Fn(Pixel) -> DashedPathElement<std::array::IntoIter<Pixel, 2>, i32> {
    move |(x, y)| DashedPathElement::new([(x, y), (x + LEGEND_LENGTH, y)], 6, 4, style)
}

/// The pressure axis [MPa]: all end-of-period and range values and the charge pressure.
fn pressure_range_mpa(trace: &Trace) -> std::ops::Range<f64> {
    padded_range(
        trace
            .rows
            .iter()
            .flat_map(|r| {
                [r.pressure_a_pa, r.pressure_b_pa]
                    .into_iter()
                    .chain(r.pressure_a_range_pa)
                    .chain(r.pressure_b_range_pa)
            })
            .chain([trace.charge_pressure_pa])
            .map(|p| p * MPA_PER_PA),
    )
}

/// Cylinder port A (p_a, valve 4a) or B (p_b, valve 4b), as the trace names them.
#[derive(Clone, Copy)]
enum Port {
    A,
    B,
}

impl Port {
    fn color(self) -> RGBColor {
        match self {
            Port::A => COLOR_A,
            Port::B => COLOR_B,
        }
    }

    fn pressure_name(self) -> &'static str {
        match self {
            Port::A => "p_a",
            Port::B => "p_b",
        }
    }

    fn valve_name(self) -> &'static str {
        match self {
            Port::A => "valve 4a (right axis)",
            Port::B => "valve 4b (right axis)",
        }
    }

    fn pressure_pa(self, row: &TraceRow) -> f64 {
        match self {
            Port::A => row.pressure_a_pa,
            Port::B => row.pressure_b_pa,
        }
    }

    fn pressure_range_pa(self, row: &TraceRow) -> [f64; 2] {
        match self {
            Port::A => row.pressure_a_range_pa,
            Port::B => row.pressure_b_range_pa,
        }
    }

    fn valve_opening(self, row: &TraceRow) -> f64 {
        match self {
            Port::A => row.valve_a,
            Port::B => row.valve_b,
        }
    }
}

/// The time axis [s]: first to last row; one second from zero if the rows give no span.
fn time_range(rows: &[TraceRow]) -> std::ops::Range<f64> {
    let (lo, hi) = finite_min_max(rows.iter().map(|r| r.time_s)).unwrap_or((0.0, 1.0));
    if hi > lo { lo..hi } else { lo..lo + 1.0 }
}

/// The finite min..max of `values` widened by 5 % on each side; a single value is widened to at
/// least ±0.5 (in the plotted unit) and no value at all gives 0..1.
fn padded_range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let Some((lo, hi)) = finite_min_max(values) else {
        return 0.0..1.0;
    };
    let (lo, hi) = if hi - lo > 1e-9 * lo.abs().max(hi.abs()).max(1.0) {
        (lo, hi)
    } else {
        let half = (lo.abs() * 0.05).max(0.5);
        (lo - half, hi + half)
    };
    let pad = 0.05 * (hi - lo);
    (lo - pad)..(hi + pad)
}

/// The finite min and max of `values`, if any is finite.
fn finite_min_max(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.filter(|v| v.is_finite()).fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// Splits `points` into runs of consecutive points whose both coordinates are finite.
fn finite_runs(points: impl Iterator<Item = (f64, f64)>) -> Vec<Vec<(f64, f64)>> {
    finite_runs_by(points.map(|(x, y)| (x.is_finite() && y.is_finite()).then_some((x, y))))
}

/// Splits `items` into runs of consecutive `Some`s; a `None` ends a run.
fn finite_runs_by<T>(items: impl Iterator<Item = Option<T>>) -> Vec<Vec<T>> {
    let mut runs = Vec::new();
    let mut run = Vec::new();
    for item in items {
        match item {
            Some(item) => run.push(item),
            None if !run.is_empty() => runs.push(std::mem::take(&mut run)),
            None => {}
        }
    }
    if !run.is_empty() {
        runs.push(run);
    }
    runs
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Charge pressure of the synthetic traces, 150 psi [Pa].
    const CHARGE_PA: f64 = 1.034e6;

    /// 200 rows at 50 Hz of sines: a 1 Hz position; p_a high while extending and p_b high while
    /// retracting, the other port at charge pressure (thesis Fig. 4.8); a per-period ripple that
    /// grows into a limit cycle swinging both ports near the crossings.
    fn synthetic_trace() -> Trace {
        let period_s = 0.02;
        let rows = (1..=200)
            .map(|k| {
                let t = k as f64 * period_s;
                let w = 2.0 * std::f64::consts::PI * t;
                let p_a = CHARGE_PA + 3e6 * w.sin().max(0.0);
                let p_b = CHARGE_PA + 2e6 * (-w.sin()).max(0.0);
                let ripple = 0.4e6 * w.cos().abs() * (1.0 + t);
                TraceRow {
                    time_s: t,
                    reference_m: 0.1 * w.sin(),
                    measured_position_m: 0.1 * w.sin(),
                    position_m: 0.1 * (w - 0.2).sin(),
                    reference_end_m: 0.1 * w.sin(),
                    velocity_m_per_s: 0.1 * w.cos(),
                    pressure_a_pa: p_a,
                    pressure_b_pa: p_b,
                    pressure_a_range_pa: [p_a - 0.3 * ripple, p_a + ripple],
                    pressure_b_range_pa: [p_b - 0.3 * ripple, p_b + ripple],
                    pressure_crossings: 0,
                    displacement_fraction: 0.5 * w.cos(),
                    pump_current_ma: 100.0 * w.cos(),
                    valve_a: (0.5 + 0.5 * w.sin()).clamp(0.0, 1.0),
                    valve_b: (0.5 - 0.5 * w.sin()).clamp(0.0, 1.0),
                }
            })
            .collect();
        Trace {
            period_s,
            charge_pressure_pa: CHARGE_PA,
            rows,
            ..Trace::default()
        }
    }

    /// A directory under the system temp dir, unique per process and test, not yet created and
    /// removed again when the guard drops (also when the test fails).
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(test: &str) -> Self {
            let dir = std::env::temp_dir().join(format!("valveless-plot-{test}-{}", std::process::id()));
            let _ = fs::remove_dir_all(&dir);
            TempDir(dir)
        }

        fn tmp_files(&self) -> Vec<PathBuf> {
            fs::read_dir(&self.0)
                .unwrap()
                .map(|e| e.unwrap().path())
                .filter(|p| p.extension().is_some_and(|e| e == "tmp"))
                .collect()
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    /// Reads `path`, checking that it is a complete SVG document.
    fn read_svg(path: &Path) -> String {
        let svg = fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let head = svg.trim_start();
        assert!(
            head.starts_with("<svg") || head.starts_with("<?xml"),
            "{} is not SVG",
            path.display()
        );
        assert!(svg.trim_end().ends_with("</svg>"), "{} is truncated", path.display());
        svg
    }

    #[test]
    fn writes_both_svgs_with_titles_and_axis_labels() {
        let dir = TempDir::new("labels");
        // `dir` does not exist yet and must be created; a dotted stem as the CLI writes them.
        let paths = write_episode_svgs(&synthetic_trace(), &dir.0, "table-5.2-61.2kg", "Table 5.2").unwrap();
        assert_eq!(
            paths,
            [
                dir.0.join("table-5.2-61.2kg-time.svg"),
                dir.0.join("table-5.2-61.2kg-pressure-plane.svg")
            ]
        );

        let time = read_svg(&paths[0]);
        for text in [
            "Table 5.2: position",
            "Table 5.2: pressures",
            "Table 5.2: commands",
            "t [s]",
            "x [mm]",
            "p [MPa]",
            "pump current [mA]",
            "valve opening [0..1]",
            "reference x_d",
            "p_a min..max in period",
            "p_b end of period",
            "charge pressure P0",
            "valve 4a",
            "valve 4b",
        ] {
            assert!(
                time.contains(&format!(">\n{text}")),
                "time plot lacks the text {text:?}"
            );
        }
        assert_eq!(time.matches("<polygon").count(), 2, "one range band per port");

        let plane = read_svg(&paths[1]);
        for text in ["Table 5.2: pressure plane", "p_a [MPa]", "p_b [MPa]", "p_a = p_b"] {
            assert!(
                plane.contains(&format!(">\n{text}")),
                "pressure plane lacks the text {text:?}"
            );
        }
        // Range corners of 200 periods (fewer where two share a grid cell) and 2 legend marks.
        let circles = plane.matches("<circle").count();
        assert!(
            (200..=402).contains(&circles),
            "{circles} circles in the pressure plane"
        );

        assert_eq!(dir.tmp_files(), Vec::<PathBuf>::new());
    }

    #[test]
    fn a_long_periodic_episode_keeps_the_pressure_plane_small() {
        let dir = TempDir::new("long");
        let mut trace = synthetic_trace();
        let one_cycle: Vec<TraceRow> = trace.rows[..50].to_vec();
        trace.rows = (0..400)
            .flat_map(|cycle| {
                one_cycle.iter().map(move |r| TraceRow {
                    time_s: r.time_s + cycle as f64,
                    ..*r
                })
            })
            .collect();
        let paths = write_episode_svgs(&trace, &dir.0, "long", "long").unwrap();
        // 20 000 rows of one repeated cycle: the corners collapse to about one cycle's worth.
        let circles = read_svg(&paths[1]).matches("<circle").count();
        assert!(circles <= 2 * 50 + 2, "{circles} circles for 50 distinct periods");
    }

    #[test]
    fn diverged_rows_break_the_lines_and_degenerate_episodes_still_plot() {
        let dir = TempDir::new("degenerate");
        let mut diverged = synthetic_trace();
        for row in &mut diverged.rows[120..160] {
            row.position_m = f64::NAN;
            row.pressure_a_pa = f64::INFINITY;
            row.pressure_a_range_pa = [f64::NAN, f64::INFINITY];
        }
        let empty = Trace {
            period_s: 0.02,
            charge_pressure_pa: CHARGE_PA,
            rows: Vec::new(),
            ..Trace::default()
        };
        let constant = Trace {
            rows: vec![TraceRow::default(); 3],
            ..Trace::default()
        };
        for (stem, trace) in [
            ("finite", &synthetic_trace()),
            ("diverged", &diverged),
            ("empty", &empty),
            ("constant", &constant),
        ] {
            for path in write_episode_svgs(trace, &dir.0, stem, stem).unwrap() {
                read_svg(&path);
            }
        }
        // Non-finite rows are left out instead of being clamped to the plot's edge: x and the
        // end-of-period p_a become two lines each, p_a's band two polygons.
        let finite = read_svg(&dir.0.join("finite-time.svg"));
        let time = read_svg(&dir.0.join("diverged-time.svg"));
        assert_eq!(
            time.matches("<polyline").count(),
            finite.matches("<polyline").count() + 2
        );
        assert_eq!(time.matches("<polygon").count(), 3);
        let plane = read_svg(&dir.0.join("diverged-pressure-plane.svg"));
        let finite_plane = read_svg(&dir.0.join("finite-pressure-plane.svg"));
        assert_eq!(
            plane.matches("<polyline").count(),
            finite_plane.matches("<polyline").count() + 1
        );
        assert_eq!(dir.tmp_files(), Vec::<PathBuf>::new());
    }

    #[test]
    fn decimation_keeps_every_peak_and_the_report_plot_stays_small() {
        // 12 500 points (a 250 s run at 50 Hz) with one spike each way.
        let mut points: Vec<(f64, f64)> = (0..12_500).map(|k| (k as f64 * 0.02, (k as f64 * 0.3).sin())).collect();
        points[4321].1 = 7.0;
        points[9876].1 = -5.0;
        let thin = decimate(&points, 200);
        assert!(thin.len() <= 400, "{}", thin.len());
        assert!(thin.contains(&points[4321]) && thin.contains(&points[9876]));
        assert!(thin.windows(2).all(|w| w[0].0 < w[1].0), "in time order");
        let short = &points[..300];
        assert_eq!(decimate(short, 200), short, "short series stay as they are");

        let mut trace = synthetic_trace();
        let rows = trace.rows.clone();
        trace.rows = (0..63)
            .flat_map(|cycle| {
                rows.iter().map(move |r| TraceRow {
                    time_s: r.time_s + 4.0 * cycle as f64,
                    ..*r
                })
            })
            .collect();
        let svg = run_svg(&trace, "long").unwrap();
        assert!(svg.len() < 80_000, "{} bytes for {} rows", svg.len(), trace.rows.len());
        for text in [
            "long: position",
            "long: tracking error",
            "long: pump command",
            "long: pressures",
            "long: valves",
        ] {
            assert!(svg.contains(text), "{text}");
        }
    }

    #[test]
    fn rejects_a_stem_with_a_path_separator() {
        let dir = TempDir::new("stem");
        let err = write_episode_svgs(&synthetic_trace(), &dir.0, "../escape", "t").unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
        assert!(err.to_string().contains("../escape"), "{err}");
        assert!(!dir.0.exists(), "nothing is created for a rejected stem");
    }
}
