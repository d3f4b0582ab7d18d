//! From a recorded run back to the simulation (`valveless identify`): the uncertain parameters of
//! a preset fitted to a rig's record, written as a preset file whose every identified value says
//! where it came from and how sure it is.
//!
//! Two stages, as in the thesis' parameter estimation (§2.4, Ch. 6):
//!
//! 1. [`force_balance`]: the rod's force balance (Eq. 4.1) is linear in the mass and the friction
//!    parameters; recursive least squares on the measured pressures and the smoothed position
//!    gives m, b, F_c, F_s and the Stribeck velocity.
//! 2. [`replay`]: the recorded commands replayed through the simulated plant, segment by segment;
//!    the Nelder–Mead simplex of `argmin` moves the mass, the bulk modulus scale, a common
//!    friction factor, the pump time constant, the dead-zone scale and the leakage scale until
//!    the simulated position and pressures match the record, for each transport delay; the best
//!    delay wins.
//!
//! What the record cannot tell (an uncertainty above [`UNIDENTIFIED_RELATIVE_SIGMA`] of the
//! value, or two parameters whose estimates are correlated beyond [`CONFOUNDED_CORRELATION`])
//! is said in [`Identification::warnings`]; a parameter left unidentified keeps the preset's
//! value. The recording comes from a `valveless show --csv` trace ([`recording`]) or a candump
//! log of the deployed loop ([`bus_log`]); docs/identification.md shows the whole loop.

pub mod bus_log;
pub mod fit_plot;
pub mod force_balance;
pub mod preset_file;
pub mod recording;
pub mod replay;

use crate::error::{BenchError, Result};
use force_balance::{Estimate, ForceBalance};
use recording::Recording;
use replay::{Candidate, MAX_DELAY_PERIODS, Replay};
use serde::Serialize;
use valveless_env::config;
use valveless_env::params::PlantParams;

/// A refined parameter whose 1σ exceeds this fraction of its value is not identified.
pub const UNIDENTIFIED_RELATIVE_SIGMA: f64 = 0.3;

/// The force balance's Stribeck velocity is taken only when its 1σ is below this fraction (the
/// grid's points are 30–60% apart).
pub const STRIBECK_RELATIVE_SIGMA: f64 = 0.2;

/// Two refined parameters whose estimates correlate beyond this cannot be told apart.
pub const CONFOUNDED_CORRELATION: f64 = 0.97;

/// Nelder–Mead iterations of the final fit.
const FINAL_ITERATIONS: u64 = 300;

/// One identified parameter, as `--json` prints it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IdentifiedValue {
    /// The name: a scenario `[randomize]` key where there is one (`moving_mass_kg`,
    /// `bulk_modulus_scale`, …), else the quantity with its unit (`coulomb_friction_n`).
    pub name: &'static str,
    /// The value, in `unit`.
    pub value: f64,
    /// Its unit (`1` for a factor on the preset's value).
    pub unit: &'static str,
    /// Standard uncertainty (1σ), in `unit`.
    pub uncertainty: f64,
    /// Whether the record determined it (else the preset's value is kept).
    pub identified: bool,
    /// How it was found: `force balance`, `replay`, or `preset` when not identified.
    pub method: &'static str,
}

/// The fit's errors: the identified plant's replay against the record, beside the preset's.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FitErrors {
    /// RMS position error of the identified plant [m].
    pub rms_position_m: f64,
    /// RMS p_a error [Pa].
    pub rms_pressure_a_pa: f64,
    /// RMS p_b error [Pa].
    pub rms_pressure_b_pa: f64,
    /// The same three for the preset as it was [m, Pa, Pa].
    pub preset_rms_position_m: f64,
    /// RMS p_a error of the preset [Pa].
    pub preset_rms_pressure_a_pa: f64,
    /// RMS p_b error of the preset [Pa].
    pub preset_rms_pressure_b_pa: f64,
    /// RMS residual of the force balance [N].
    pub force_balance_rms_n: f64,
    /// The replay cost at each delay tried (index = periods) after the screening fit.
    pub cost_by_delay: Vec<f64>,
}

/// The result of identifying a recording.
#[derive(Clone, Debug)]
pub struct Identification {
    /// The recording's name (a file name).
    pub origin: String,
    /// The preset it started from.
    pub preset: String,
    /// The identified parameters: the preset with the identified values.
    pub params: PlantParams,
    /// Every identified parameter.
    pub values: Vec<IdentifiedValue>,
    /// The fit's errors.
    pub fit: FitErrors,
    /// The force-balance stage.
    pub force_balance: ForceBalance,
    /// What could not be identified, and why.
    pub warnings: Vec<String>,
    /// The identified plant's replay (for the plots).
    pub replay: Replay,
    /// The preset's replay.
    pub preset_replay: Replay,
}

/// Identifies `recording` starting from the preset `preset` named `preset_name` (module doc).
pub fn identify(recording: &Recording, preset: &PlantParams, preset_name: &str) -> Result<Identification> {
    recording.check()?;
    let fb = force_balance::estimate(recording, preset, None)?;
    let v_str = fb.stribeck_velocity_m_per_s;
    let v_str_identified = v_str.sigma <= STRIBECK_RELATIVE_SIGMA * v_str.value;
    let mut warnings = Vec::new();
    let nominal_mass = preset.load.moving_mass_kg();
    let mass = if fb.moving_mass_kg.value > 0.05 * nominal_mass {
        fb.moving_mass_kg.value
    } else {
        warnings.push(format!(
            "the force balance gave a moving mass of {:.1} kg: not physical, the fit starts from the preset's \
             {nominal_mass:.1} kg",
            fb.moving_mass_kg.value
        ));
        nominal_mass
    };
    // The base of the replay: the preset with the force balance's friction; the breakaway
    // ratio starts at the preset's and the replay refines it (stick-slip shows the breakaway
    // far better than the sliding samples do).
    let mut base = *preset;
    base.friction.coulomb_friction_n = fb.coulomb_friction_n.value.max(1.0);
    let b = fb.viscous_friction_n_s_per_m;
    base.friction.viscous_friction_n_s_per_m = if b.sigma <= UNIDENTIFIED_RELATIVE_SIGMA * b.value {
        b.value
    } else {
        // The speeds of the record leave b·v inside the noise of the force balance: b keeps
        // the preset's ratio to F_c, and the replay's common friction factor scales both.
        warnings.push(format!(
            "the force balance does not identify the viscous friction ({} ± {} N·s/m): it keeps the preset's \
             ratio to the Coulomb friction (record faster motion to identify it)",
            fmt(b.value),
            fmt(b.sigma)
        ));
        base.friction.coulomb_friction_n * preset.friction.viscous_friction_n_s_per_m
            / preset.friction.coulomb_friction_n.max(f64::MIN_POSITIVE)
    };
    if v_str_identified {
        base.friction.stribeck_velocity_m_per_s = v_str.value;
    } else {
        warnings.push(format!(
            "stribeck_velocity_m_per_s is not identified: the force balance gives {} ± {} m/s; the preset's {} m/s \
             is kept (too few sliding samples near the Stribeck velocity)",
            fmt(v_str.value),
            fmt(v_str.sigma),
            fmt(preset.friction.stribeck_velocity_m_per_s)
        ));
    }
    let preset_ratio = preset.friction.static_friction_n / preset.friction.coulomb_friction_n.max(f64::MIN_POSITIVE);
    let start = Candidate {
        values: [
            mass,
            1.0,
            1.0,
            preset_ratio.max(1.0),
            preset.pump.time_constant_s,
            1.0,
            1.0,
        ],
    };
    // Each delay gets the scans of the pump and the bulk modulus; the best goes on to full
    // scans and the simplex.
    let screened: Vec<replay::Refinement> = (0..=MAX_DELAY_PERIODS)
        .map(|delay| replay::scan(recording, &base, &start, delay, 1, 3))
        .collect();
    let cost_by_delay: Vec<f64> = screened.iter().map(|r| r.cost).collect();
    let best = screened
        .iter()
        .min_by(|a, b| a.cost.total_cmp(&b.cost))
        .cloned()
        .ok_or_else(|| BenchError::Identify {
            origin: recording.origin.clone(),
            reason: "no delay could be fitted".to_owned(),
        })?;
    let scanned = replay::scan(recording, &base, &best.candidate, best.delay_periods, 2, replay::N);
    let refined = replay::refine(
        recording,
        &base,
        &scanned.candidate,
        best.delay_periods,
        FINAL_ITERATIONS,
        None,
    )?;
    let mut cov = replay::covariance(recording, &base, &refined);
    // The uncertainty is the larger of the two estimates: the curvature of the cost at the
    // optimum, and how far the fit moves when a fifth of the record is left out.
    let spread = replay::jackknife(recording, &base, &refined)?;
    for (s, j) in cov.sigma.iter_mut().zip(spread) {
        *s = s.max(j);
    }

    // Unidentified parameters keep the preset's value; confounded pairs are named.
    let mut candidate = refined.candidate;
    let mut identified = [true; replay::N];
    let keep = [
        nominal_mass,
        1.0,
        1.0,
        preset_ratio.max(1.0),
        preset.pump.time_constant_s,
        1.0,
        1.0,
    ];
    for (i, name) in replay::REFINED.iter().enumerate() {
        let e = replay::estimate_of(&refined.candidate, &cov, i);
        if !(e.sigma.is_finite() && e.sigma <= UNIDENTIFIED_RELATIVE_SIGMA * e.value.abs()) {
            identified[i] = false;
            candidate.values[i] = keep[i];
            warnings.push(format!(
                "{name} is not identified: {} ± {} (1σ) is more than {:.0}% uncertain; the preset's value is kept \
                 (the excitation does not move it enough)",
                fmt(e.value),
                fmt(e.sigma),
                100.0 * UNIDENTIFIED_RELATIVE_SIGMA
            ));
        }
        for j in i + 1..replay::N {
            let r = cov.correlation[i][j];
            if r.abs() > CONFOUNDED_CORRELATION {
                warnings.push(format!(
                    "{name} and {} cannot be told apart by this record (estimates correlated {r:+.3}): their \
                     values trade off against each other",
                    replay::REFINED[j]
                ));
            }
        }
    }
    let mut friction_base = base;
    if !identified[2] {
        friction_base.friction = preset.friction;
    }
    let mut params = replay::apply(&friction_base, &candidate, refined.delay_periods);
    if !identified[3] {
        params.friction.static_friction_n = preset
            .friction
            .static_friction_n
            .max(params.friction.coulomb_friction_n);
    }
    if params.pump.full_displacement_current_ma > params.pump.max_current_ma {
        warnings.push(format!(
            "the identified full-displacement current {:.0} mA lies above the driver's saturation {:.0} mA of the \
             preset: the preset file's max_current is raised to it (a preset needs i_b ≤ i_max; the \
             saturation itself is not identified)",
            params.pump.full_displacement_current_ma, params.pump.max_current_ma
        ));
        params.pump.max_current_ma = params.pump.full_displacement_current_ma;
    }
    config::validate(&params, &recording.origin)?;

    let replay_identified = replay::replay_with(recording, &params);
    let preset_replay = replay::replay_with(recording, preset);
    let fit = FitErrors {
        rms_position_m: replay_identified.rms_position_m(),
        rms_pressure_a_pa: replay_identified.rms_pressure_a_pa(),
        rms_pressure_b_pa: replay_identified.rms_pressure_b_pa(),
        preset_rms_position_m: preset_replay.rms_position_m(),
        preset_rms_pressure_a_pa: preset_replay.rms_pressure_a_pa(),
        preset_rms_pressure_b_pa: preset_replay.rms_pressure_b_pa(),
        force_balance_rms_n: fb.rms_residual_n,
        cost_by_delay,
    };
    let values = values(
        preset,
        &params,
        &refined.candidate,
        &cov,
        identified,
        (v_str, v_str_identified),
        refined.delay_periods,
    );
    Ok(Identification {
        origin: recording.origin.clone(),
        preset: preset_name.to_owned(),
        params,
        values,
        fit,
        force_balance: fb,
        warnings,
        replay: replay_identified,
        preset_replay,
    })
}

/// The list `--json` prints (names: [`IdentifiedValue::name`]).
fn values(
    preset: &PlantParams,
    params: &PlantParams,
    refined: &Candidate,
    cov: &replay::Covariance,
    identified: [bool; replay::N],
    v_str: (Estimate, bool),
    delay_periods: u32,
) -> Vec<IdentifiedValue> {
    let entry = |name: &'static str, unit: &'static str, value: f64, sigma: f64, ok: bool, method: &'static str| {
        IdentifiedValue {
            name,
            value,
            unit,
            uncertainty: if ok { sigma } else { f64::NAN },
            identified: ok,
            method: if ok { method } else { "preset" },
        }
    };
    // Relative 1σ of a refined parameter.
    let relative = |i: usize| cov.sigma[i] / refined.values[i].abs().max(f64::MIN_POSITIVE);
    let f = &params.friction;
    let f0 = &preset.friction;
    let friction_ok = identified[2];
    let breakaway_rel = relative(2).hypot(relative(3));
    let ratios = [
        f.static_friction_n / f0.static_friction_n,
        f.coulomb_friction_n / f0.coulomb_friction_n,
        f.viscous_friction_n_s_per_m / f0.viscous_friction_n_s_per_m,
    ];
    let friction_scale = ratios.iter().sum::<f64>() / 3.0;
    let friction_scale_sigma = (ratios[0] * breakaway_rel).hypot(2.0 * ratios[1] * relative(2)) / 3.0;
    let replay = "replay";
    vec![
        entry(
            "moving_mass_kg",
            "kg",
            params.load.moving_mass_kg(),
            cov.sigma[0],
            identified[0],
            replay,
        ),
        entry(
            "bulk_modulus_scale",
            "1",
            params.fluid.bulk_modulus_pa / preset.fluid.bulk_modulus_pa,
            cov.sigma[1],
            identified[1],
            replay,
        ),
        entry(
            "friction_scale",
            "1",
            friction_scale,
            friction_scale_sigma,
            friction_ok,
            "force balance + replay",
        ),
        entry(
            "static_friction_n",
            "N",
            f.static_friction_n,
            f.static_friction_n * breakaway_rel,
            friction_ok && identified[3],
            "replay",
        ),
        entry(
            "coulomb_friction_n",
            "N",
            f.coulomb_friction_n,
            f.coulomb_friction_n * relative(2),
            friction_ok,
            "force balance + replay",
        ),
        entry(
            "viscous_friction_n_s_per_m",
            "N*s/m",
            f.viscous_friction_n_s_per_m,
            f.viscous_friction_n_s_per_m * relative(2),
            friction_ok,
            "force balance + replay",
        ),
        entry(
            "stribeck_velocity_m_per_s",
            "m/s",
            f.stribeck_velocity_m_per_s,
            v_str.0.sigma,
            v_str.1,
            "force balance",
        ),
        entry(
            "pump_time_constant_s",
            "s",
            params.pump.time_constant_s,
            cov.sigma[4],
            identified[4],
            replay,
        ),
        entry(
            "dead_zone_scale",
            "1",
            params.pump.dead_zone_start_ma / preset.pump.dead_zone_start_ma,
            cov.sigma[5],
            identified[5],
            replay,
        ),
        entry(
            "leakage_scale",
            "1",
            params.pump.cross_port_leakage_m3_per_s_pa / preset.pump.cross_port_leakage_m3_per_s_pa,
            cov.sigma[6],
            identified[6],
            replay,
        ),
        entry("delay_periods", "1", f64::from(delay_periods), 0.0, true, replay),
    ]
}

/// A number in four significant digits.
fn fmt(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let digits = (3 - x.abs().log10().floor() as i32).max(0) as usize;
    format!("{x:.digits$}")
}

impl Identification {
    /// The fit report: each identified value beside the preset's, the fit's errors and the
    /// warnings, as text for the terminal.
    pub fn report(&self, preset: &PlantParams) -> String {
        let mut out = format!(
            "identified from {} on preset `{}` ({} sliding samples in the force balance)\n\n",
            self.origin, self.preset, self.force_balance.samples
        );
        out.push_str(&format!(
            "{:<28} {:>14} {:>12} {:>14}  method\n",
            "parameter", "value", "± 1σ", "preset"
        ));
        for v in &self.values {
            let nominal = preset_value(preset, v.name);
            out.push_str(&format!(
                "{:<28} {:>14} {:>12} {:>14}  {}\n",
                format!("{} [{}]", v.name, v.unit),
                fmt(v.value),
                if v.identified {
                    fmt(v.uncertainty)
                } else {
                    "—".to_owned()
                },
                nominal.map_or(String::new(), fmt),
                v.method
            ));
        }
        let f = &self.fit;
        out.push_str(&format!(
            "\nreplay error (identified / preset): position {:.3} / {:.3} mm, p_a {:.3} / {:.3} bar, p_b {:.3} / {:.3} bar\n",
            f.rms_position_m * 1e3,
            f.preset_rms_position_m * 1e3,
            f.rms_pressure_a_pa * 1e-5,
            f.preset_rms_pressure_a_pa * 1e-5,
            f.rms_pressure_b_pa * 1e-5,
            f.preset_rms_pressure_b_pa * 1e-5
        ));
        out.push_str(&format!(
            "force balance RMS residual {:.1} N; replay cost by delay 0…{}: {}\n",
            f.force_balance_rms_n,
            f.cost_by_delay.len().saturating_sub(1),
            f.cost_by_delay.iter().map(|c| fmt(*c)).collect::<Vec<_>>().join(", ")
        ));
        for w in &self.warnings {
            out.push_str(&format!("warning: {w}\n"));
        }
        out
    }
}

/// The preset's value of an identified quantity (factors are 1 there).
fn preset_value(preset: &PlantParams, name: &str) -> Option<f64> {
    let f = &preset.friction;
    Some(match name {
        "moving_mass_kg" => preset.load.moving_mass_kg(),
        "static_friction_n" => f.static_friction_n,
        "coulomb_friction_n" => f.coulomb_friction_n,
        "viscous_friction_n_s_per_m" => f.viscous_friction_n_s_per_m,
        "stribeck_velocity_m_per_s" => f.stribeck_velocity_m_per_s,
        "pump_time_constant_s" => preset.pump.time_constant_s,
        "delay_periods" => f64::from(preset.sensors.delay_periods),
        _ => 1.0,
    })
}

/// What `valveless identify` was asked (its flags).
#[derive(Clone, Debug, Default)]
pub struct Request {
    /// A candump log of the deployed loop.
    pub log: Option<std::path::PathBuf>,
    /// A `valveless show --csv` trace.
    pub trace: Option<std::path::PathBuf>,
    /// The preset to start from: a built-in name or a preset file.
    pub preset: String,
    /// Where to write the identified preset.
    pub out: Option<std::path::PathBuf>,
    /// Print JSON instead of the report.
    pub json: bool,
    /// Write the fit plot (`{recording}-fit.svg`) into this directory.
    pub plot: Option<std::path::PathBuf>,
}

/// The file name of `path` (messages and sources name it without the machine's folders).
fn file_name(path: &std::path::Path) -> String {
    path.file_name()
        .map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// Runs `valveless identify`: reads the recording and the preset, identifies, writes the preset
/// file (whole or not at all) and returns what to print.
pub fn run(request: &Request) -> Result<String> {
    let recording = match (&request.log, &request.trace) {
        (Some(_), Some(_)) | (None, None) => {
            return Err(BenchError::Identify {
                origin: "valveless identify".to_owned(),
                reason: "give the recording as --log FILE (a candump log) or --trace FILE (a show --csv trace), \
                         one of the two"
                    .to_owned(),
            });
        }
        (Some(path), None) => {
            let text = std::fs::read_to_string(path).map_err(|e| BenchError::io(path, "read", e))?;
            bus_log::recording_from_candump(&text, &file_name(path))?
        }
        (None, Some(path)) => {
            let text = std::fs::read_to_string(path).map_err(|e| BenchError::io(path, "read", e))?;
            Recording::from_trace_csv(&text, &file_name(path))?
        }
    };
    let (base_text, base_origin, params) = if config::preset_names().contains(&request.preset.as_str()) {
        let text = config::preset_text(&request.preset)?.to_owned();
        let params = config::preset(&request.preset)?;
        (text, request.preset.clone(), params)
    } else {
        let path = std::path::Path::new(&request.preset);
        let text = std::fs::read_to_string(path).map_err(|e| BenchError::Identify {
            origin: format!("--preset {}", request.preset),
            reason: format!(
                "neither a built-in preset ({}) nor a readable file: {e}",
                config::preset_names().join(", ")
            ),
        })?;
        let params = config::parse_preset(&text, &request.preset)?;
        (text, file_name(path), params)
    };
    if let Some(out) = &request.out {
        crate::output::prepare(out).map_err(|e| BenchError::io(out, "create the directory of", e))?;
    }
    let id = identify(&recording, &params, &base_origin)?;
    if let Some(out) = &request.out {
        let text = preset_file::preset_text(&id, &base_text, &base_origin)?;
        crate::output::write_atomically(out, &text).map_err(|e| BenchError::io(out, "write", e))?;
    }
    let plotted = match &request.plot {
        Some(dir) => {
            let stem = crate::report::html::slug(&id.origin);
            let path = fit_plot::write_fit_svg(&id, dir, &stem).map_err(|e| BenchError::io(dir, "write plots", e))?;
            Some(path)
        }
        None => None,
    };
    Ok(if request.json {
        serde_json::to_string_pretty(&serde_json::json!({
            "recording": id.origin,
            "preset": id.preset,
            "parameters": id.values,
            "fit": id.fit,
            "warnings": id.warnings,
        }))
        .unwrap_or_default()
            + "\n"
    } else {
        let mut text = id.report(&params);
        if let Some(out) = &request.out {
            text.push_str(&format!("preset written to {}\n", out.display()));
        }
        if let Some(path) = plotted {
            text.push_str(&format!("fit plot written to {}\n", path.display()));
        }
        text
    })
}
