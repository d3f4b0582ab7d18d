//! The calibration sweep of the `testbed` preset (docs/calibration.md): Tables 5.2 and 5.3 and
//! Figs. 5.15–5.16 over a grid of parameters the thesis does not give for the rig (DESIGN §2.3).
//!
//! ```text
//! cargo run --release -p valveless-bench --example calibration_sweep -- \
//!     [--seed N] [--axis section.name=v1,v2,…]…
//! ```
//! Each `--axis` names a numeric preset field and its values in the field's stored SI unit
//! (`friction.static_friction=400,450,500`); without one, the friction grid around the preset.
//! Prints one Markdown row per parameter set: the axes, the rows of each table that differ from
//! the thesis (by added mass), the pump modes at 61.2 kg added with compensation (Fig. 5.15:
//! pumping while retracting, "around 10 psi" across) and the regenerated over delivered pump
//! energy while the pump lowers 142.8 kg added open loop (Fig. 5.16: motoring), and the
//! adaptive controller's claims of §7.2 on the thesis-v1 two-sine scenarios: its RMS error over
//! PD's at 142.8 kg (Figs. 7.9 vs 7.15), and the spread of `adaptive+vl`'s RMS error over 20.4,
//! 81.6 and 142.8 kg ("the varying mass has little effect").

use valveless_bench::criteria::pump_modes;
use valveless_bench::reproduce::{Reproduction, reproduce_with};
use valveless_bench::runner::run_episode;
use valveless_bench::suite::Suite;
use valveless_env::config::{self, FieldInfo};
use valveless_env::params::PlantParams;
use valveless_env::plant::{Command, Plant};

/// The friction grid swept without `--axis`.
const DEFAULT_AXES: [(&str, &[f64]); 5] = [
    ("friction.static_friction", &[400.0, 450.0, 550.0]),
    ("friction.coulomb_friction", &[150.0, 200.0, 250.0]),
    ("friction.viscous_friction", &[80.0, 120.0, 160.0]),
    ("friction.stribeck_velocity", &[0.01, 0.02]),
    ("friction.retraction_scale", &[1.0, 1.25, 1.5]),
];

fn main() {
    if let Err(e) = run() {
        eprintln!("calibration_sweep: {e}");
        std::process::exit(2);
    }
}

fn run() -> Result<(), String> {
    let (seed, axes) = parse(std::env::args().skip(1))?;
    let suite = Suite::load("thesis-v1").map_err(|e| e.to_string())?;
    let header: Vec<String> = axes
        .iter()
        .map(|(f, _)| format!("{} [{}]", f.path(), f.base_unit()))
        .collect();
    println!(
        "| {} | Table 5.2 | 5.2 misses [kg] | Table 5.3 | 5.3 misses [kg] | Fig. 5.15 retracting pumping | median Δp [kPa] | Fig. 5.16 regenerated / delivered | adaptive / pd 142.8 kg | adaptive+vl spread |",
        header.join(" | ")
    );
    println!("|{}", "---:|".repeat(axes.len() + 9));
    let mut values = vec![0usize; axes.len()];
    loop {
        let set: Vec<(&FieldInfo, f64)> = axes.iter().zip(&values).map(|((f, v), &k)| (*f, v[k])).collect();
        let adjust = |p: &mut PlantParams| {
            for (field, value) in &set {
                field.set(p, *value);
            }
        };
        let t52 = reproduce_with("table-5.2", seed, &adjust).map_err(|e| e.to_string())?;
        let t53 = reproduce_with("table-5.3", seed, &adjust).map_err(|e| e.to_string())?;
        let at_61 = t53
            .rows
            .iter()
            .find(|r| r.added_mass_kg == 61.2)
            .ok_or("no 61.2 kg row")?;
        let modes = pump_modes(&at_61.trace);
        let shown: Vec<String> = set.iter().map(|(_, v)| format!("{v}")).collect();
        println!(
            "| {} | {}/{} | {} | {}/{} | {} | {}/{} | {:.0} | {:.1} | {:.2} | {:.2} |",
            shown.join(" | "),
            t52.matched(),
            t52.rows.len(),
            misses(&t52),
            t53.matched(),
            t53.rows.len(),
            misses(&t53),
            modes.retracting_pumping,
            modes.retracting,
            modes.median_retracting_difference_pa / 1e3,
            lowering_regeneration(&adjust)?,
            tracking_error(&suite, "adaptive", "two-sine-143kg", seed, &adjust)?
                / tracking_error(&suite, "pd", "two-sine-143kg", seed, &adjust)?,
            mass_spread(&suite, seed, &adjust)?
        );
        // The next parameter set, the last axis fastest.
        let mut k = axes.len();
        loop {
            if k == 0 {
                return Ok(());
            }
            k -= 1;
            values[k] += 1;
            if values[k] < axes[k].1.len() {
                break;
            }
            values[k] = 0;
        }
    }
}

/// A swept preset field and its values.
type Axis = (&'static FieldInfo, Vec<f64>);

/// `--seed N` and the `--axis` list.
fn parse(args: impl Iterator<Item = String>) -> Result<(u64, Vec<Axis>), String> {
    let (mut seed, mut axes) = (1, Vec::new());
    let mut args = args.peekable();
    while let Some(arg) = args.next() {
        let value = args.next().ok_or_else(|| format!("{arg} needs a value"))?;
        match arg.as_str() {
            "--seed" => {
                seed = value
                    .parse()
                    .map_err(|_| format!("--seed {value}: not a whole number"))?
            }
            "--axis" => axes.push(axis(&value)?),
            other => return Err(format!("unknown argument `{other}` (known: --seed, --axis)")),
        }
    }
    if axes.is_empty() {
        for (path, values) in DEFAULT_AXES {
            axes.push((field(path)?, values.to_vec()));
        }
    }
    Ok((seed, axes))
}

/// One `section.name=v1,v2,…` axis.
fn axis(text: &str) -> Result<Axis, String> {
    let (path, list) = text
        .split_once('=')
        .ok_or_else(|| format!("--axis {text}: expected section.name=v1,v2,…"))?;
    let field = field(path)?;
    let mut values = Vec::new();
    for v in list.split(',') {
        let x: f64 = v
            .trim()
            .parse()
            .map_err(|_| format!("--axis {path}: `{v}` is not a number"))?;
        if !field.set(&mut config::preset("testbed").map_err(|e| e.to_string())?, x) {
            return Err(format!(
                "--axis {path}: {x} {} is outside {}",
                field.base_unit(),
                field.range.describe(field.base_unit())
            ));
        }
        values.push(x);
    }
    Ok((field, values))
}

/// The numeric preset field at `section.name`.
fn field(path: &str) -> Result<&'static FieldInfo, String> {
    config::schema()
        .iter()
        .find(|f| {
            f.has_path(path)
                && f.get(&config::preset("testbed").unwrap_or_else(|_| unreachable!()))
                    .is_some()
        })
        .ok_or_else(|| format!("`{path}` is not a numeric preset field (e.g. friction.static_friction)"))
}

/// The added masses [kg] of the rows that differ from the thesis, or "–".
fn misses(r: &Reproduction) -> String {
    let rows: Vec<String> = r
        .rows
        .iter()
        .filter(|row| !row.matches())
        .map(|row| format!("{}", row.added_mass_kg))
        .collect();
    if rows.is_empty() {
        "–".to_owned()
    } else {
        rows.join(", ")
    }
}

/// Regenerated over delivered pump energy while the pump lowers 142.8 kg added from 0.45 m at
/// −1100 mA for 0.8 s (the open-loop check of `env/tests/physics.rs`).
fn lowering_regeneration(adjust: &dyn Fn(&mut PlantParams)) -> Result<f64, String> {
    let mut p = config::preset("testbed").map_err(|e| e.to_string())?;
    p.load.added_mass_kg = 142.8;
    adjust(&mut p);
    let mut plant = Plant::new(p, 0.45);
    let command = Command {
        pump_current_ma: -1100.0,
        ..Command::default()
    };
    for _ in 0..40 {
        plant.advance(&command, 0.02);
    }
    Ok(plant.energy().pump_regenerated_j / plant.energy().pump_delivered_j)
}

/// RMS tracking error [m] of `controller` on the suite's `scenario` at `seed` on the adjusted
/// plant (true and nominal alike).
fn tracking_error(
    suite: &Suite,
    controller: &str,
    scenario: &str,
    seed: u64,
    adjust: &dyn Fn(&mut PlantParams),
) -> Result<f64, String> {
    let entry = suite
        .scenario(scenario)
        .ok_or_else(|| format!("no scenario {scenario}"))?;
    let mut episode = entry.scenario.sample(seed).map_err(|e| e.to_string())?;
    adjust(&mut episode.params);
    adjust(&mut episode.nominal);
    let mut c = valveless_controllers::make(controller, &episode.nominal, &serde_json::Value::Null)
        .map_err(|e| e.to_string())?;
    let run = run_episode(episode, c.as_mut());
    let e: Vec<f64> = run
        .trace
        .rows
        .iter()
        .map(|r| r.reference_end_m - r.position_m)
        .collect();
    Ok((e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt())
}

/// Largest over smallest RMS error of `adaptive+vl` on the two-sine scenarios at 20.4, 81.6 and
/// 142.8 kg added.
fn mass_spread(suite: &Suite, seed: u64, adjust: &dyn Fn(&mut PlantParams)) -> Result<f64, String> {
    let mut errors = Vec::new();
    for scenario in ["two-sine-20kg", "two-sine-82kg", "two-sine-143kg"] {
        errors.push(tracking_error(suite, "adaptive+vl", scenario, seed, adjust)?);
    }
    let (lo, hi) = errors
        .iter()
        .fold((f64::MAX, 0.0f64), |(lo, hi), &e| (lo.min(e), hi.max(e)));
    Ok(hi / lo)
}
