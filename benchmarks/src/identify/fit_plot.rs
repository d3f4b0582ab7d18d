//! `valveless identify --plot DIR`: `{stem}-fit.svg`, three stacked panels over time t [s] —
//! position [mm], p_a and p_b [MPa] — each with the record (black), the identified plant's
//! replay (red) and the preset's replay (blue), segment by segment as the fit compared
//! them (`replay`). Written atomically.

use super::Identification;
use plotters::prelude::*;
use std::io;
use std::path::{Path, PathBuf};

/// Writes `{stem}-fit.svg` of `id` into `dir` and returns its path.
pub fn write_fit_svg(id: &Identification, dir: &Path, stem: &str) -> io::Result<PathBuf> {
    let path = dir.join(format!("{stem}-fit.svg"));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 1000)).into_drawing_area();
        draw(&root, id).map_err(|e| io::Error::other(format!("cannot plot {}: {e}", path.display())))?;
    }
    crate::output::write_atomically(&path, &svg)?;
    Ok(path)
}

fn draw(
    root: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    id: &Identification,
) -> Result<(), Box<dyn std::error::Error>> {
    root.fill(&WHITE)?;
    let panels = root.split_evenly((3, 1));
    let r = &id.replay;
    let p = &id.preset_replay;
    let t = &r.time_s;
    let signals: [(&str, f64, [&Vec<f64>; 3]); 3] = [
        (
            "position [mm]",
            1e3,
            [&r.position_m[0], &r.position_m[1], &p.position_m[1]],
        ),
        (
            "p_a [MPa]",
            1e-6,
            [&r.pressure_a_pa[0], &r.pressure_a_pa[1], &p.pressure_a_pa[1]],
        ),
        (
            "p_b [MPa]",
            1e-6,
            [&r.pressure_b_pa[0], &r.pressure_b_pa[1], &p.pressure_b_pa[1]],
        ),
    ];
    let t_max = t.last().copied().unwrap_or(1.0).max(1e-3);
    for (panel, (label, scale, [recorded, identified, preset])) in panels.iter().zip(signals) {
        let finite = recorded
            .iter()
            .chain(identified.iter())
            .map(|v| v * scale)
            .filter(|v| v.is_finite());
        let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
        let (lo, hi) = if lo < hi { (lo, hi) } else { (lo - 1.0, lo + 1.0) };
        let pad = 0.05 * (hi - lo);
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{} on `{}`: {label}", id.origin, id.preset), ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_max, (lo - pad)..(hi + pad))?;
        chart.configure_mesh().x_desc("t [s]").y_desc(label).draw()?;
        let line = |values: &Vec<f64>| -> Vec<(f64, f64)> {
            t.iter()
                .zip(values)
                .map(|(t, v)| (*t, v * scale))
                .filter(|(_, v)| v.is_finite())
                .collect()
        };
        chart
            .draw_series(LineSeries::new(line(preset), BLUE.mix(0.5).stroke_width(1)))?
            .label("preset")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.mix(0.5)));
        chart
            .draw_series(LineSeries::new(line(recorded), BLACK.stroke_width(1)))?
            .label("record")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        chart
            .draw_series(LineSeries::new(line(identified), RED.stroke_width(1)))?
            .label("identified")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}
