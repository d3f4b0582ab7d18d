//! Scenarios: what one episode runs (plant preset, control rate, duration, reference, schedules)
//! and how its true parameters are randomized around the preset (DESIGN §2.5).
//!
//! The thesis varies the load (0…142.8 kg added, Table 5.2 and Figs. 7.9–7.11), the motor speed
//! (800 → 1200 rpm steps, Figs. 7.12–7.13 and 7.20), and the bulk modulus (−50%, Fig. 3.11); the
//! rig's friction, pump time constant, dead zone (Fig. 7.2), sensor noise and delay are uncertain
//! (DESIGN §2.3). A scenario file gives a distribution for each, and [`Scenario::sample`] draws
//! one [`Episode`]: the **true** parameters for the plant and the **nominal** ones (preset plus
//! overrides, undrawn) that controllers may use as their prior.
//!
//! # File format
//!
//! ```toml
//! name = "randomized"                      # required, as are description and thesis
//! description = "…"
//! thesis = "Figs. 7.9–7.13"                # the experiment or figure it reproduces
//! preset = "testbed"                       # or preset_file = "../presets/mine.toml" (relative
//!                                          # to the scenario file); exactly one of the two
//! control_rate_hz = 50.0
//! duration_s = 40.0
//! initial_position_m = 0.25                # a distribution (below)
//!
//! [overrides.load]                         # optional: changes the preset, nominal and true
//! added_mass = { value = 142.8, unit = "kg", source = "Fig. 7.9: 7 weights of 20.4 kg" }
//!
//! [reference]                              # a ReferenceSpec: kind = hold|steps|two-sine|sweep|
//! kind = "two-sine"                        #   segments|random-segments
//! center_m = 0.25
//! amplitude_m = 0.1
//! first_frequency_hz = 0.0795774715459477
//! second_frequency_hz = 0.238732414637843
//! switch_s = 20.0
//!
//! [randomize]                              # optional; each key optional (absent: preset value)
//! moving_mass_kg = { uniform = [15.0, 157.8] }   # total; or added_mass_kg, not both
//! bulk_modulus_scale = { uniform = [0.5, 1.0] }  # × β (Fig. 3.11)
//! delay_periods = { choice = [0, 1] }            # whole numbers
//!
//! [[shaft_speed_steps]]                    # optional, in time order
//! time_s = 20.0
//! speed_rpm = { uniform = [800.0, 1200.0] }
//!
//! [[force_pulses]]                         # optional: F_ext, positive pushes the rod in
//! start_s = 5.0
//! duration_s = 0.2
//! force_n = 300.0
//! ```
//!
//! For training, `kind = "random-segments"` draws a new reference per episode: a chain of holds,
//! shaped steps, sines and sweeps, each starting where the last ended, within
//! `position_range_m` (inside the stroke). Every key is a range `[min, max]` (finite,
//! min ≤ max), all required; durations and natural frequencies are > 0, frequencies and
//! amplitudes ≥ 0 (details: [`crate::reference`]):
//!
//! ```toml
//! [reference]
//! kind = "random-segments"
//! position_range_m = [0.1, 0.4]
//! segment_duration_s = [2.0, 8.0]
//! step_natural_frequency_rad_per_s = [2.0, 8.0]    # Eq. 3.13 with ξ = 1
//! sine_frequency_hz = [0.05, 0.4]                  # also a sweep's start frequency
//! sine_amplitude_m = [0.02, 0.1]
//! sweep_end_hz = [0.2, 1.0]
//! ```
//!
//! The [`Episode`] holds the drawn chain ([`ReferenceSpec::Segments`]), never the distribution.
//! A file may give such a chain itself (`identify-excitation` does), each segment's parameters
//! checked and its samples at the scenario's rate inside the stroke:
//!
//! ```toml
//! [reference]
//! kind = "segments"
//! initial_m = 0.1
//! segments = [
//!     { kind = "hold", duration_s = 4.0 },
//!     { kind = "step", duration_s = 8.0, target_m = 0.4, shaping = { natural_frequency_rad_per_s = 1.2, damping_ratio = 1.0 } },
//!     { kind = "sweep", duration_s = 16.0, amplitude_m = 0.05, start_hz = 0.1, end_hz = 2.0 },
//! ]
//! ```
//!
//! A distribution is a number (fixed), `{ uniform = [low, high] }` or `{ choice = [a, b, …] }`.
//! Keys of `[randomize]`: `added_mass_kg` or `moving_mass_kg` (total, at least the platform
//! mass), `shaft_speed_rpm`, `bulk_modulus_scale` (× β), `friction_scale` (× F_s, F_c and b),
//! `pump_time_constant_s`, `dead_zone_scale` (× i_a and i_b), `pressure_noise_pa`,
//! `position_noise_m`, `delay_periods`. They change the true parameters only; use
//! `[overrides]` to change the nominal ones too.
//!
//! # Draws
//!
//! One seed gives a bitwise identical [`Episode`] on every platform and thread count: the draws
//! come from `rand_pcg::Pcg64Mcg::seed_from_u64(seed)` in this fixed order, and never from
//! anything else:
//!
//! 1. `noise_seed` = the first `u64` (the seed of the sensor-noise stream);
//! 2. one uniform `u ∈ [0, 1)` per slot, **drawn whether or not the slot is randomized**, so
//!    adding a distribution to a scenario does not shift the others' draws: initial position,
//!    load mass, shaft speed, bulk modulus scale, friction scale, pump time constant, dead zone
//!    scale, pressure noise, position noise, delay;
//! 3. one `u` per shaft speed step, in file order;
//! 4. three `u` per force pulse, in file order: start, duration, force.
//!
//! A `random-segments` reference draws from a stream of its own, the same generator jumped ahead
//! by ⌊2¹²⁸/φ⌋ = `0x9e37_79b9_7f4a_7c15_f39c_c060_5ced_c834` draws (`Pcg64Mcg::advance`), far
//! beyond the draws above: it adds none to them, so every other scenario draws as before. Its
//! order is that of [`crate::reference::RandomSegments::resolve`], starting at the drawn initial
//! position, with each `u` taken as below.
//!
//! `u = (next_u64 >> 11)·2⁻⁵³` (53 random bits, as `rand`'s standard `f64`), and a distribution
//! maps it by plain arithmetic so no library version can change a draw: uniform
//! `low + u·(high − low)`, choice `values[⌊u·n⌋]`, a whole-number uniform
//! `low + ⌊u·(high − low + 1)⌋`.
//!
//! Ranges are checked when the file is read (a mass range reaching below zero is an error
//! naming the file and the key), and the drawn parameters are checked again like a preset.
//! One relation is not enforced on draws: a dead zone scaled above 1 may end above the driver's
//! saturation (`i_b > i_max`), a pump that never reaches full displacement.
//!
//! # Resolving a spec
//!
//! Every front end (the Python environments, `valveless show`, the deployment's binaries) reads
//! a user's scenario through [`Scenario::resolve`]: a built-in name or a file path
//! ([`ScenarioSource::from_spec`]), optionally with a preset and a control rate replacing the
//! scenario's own, checked as a file would be. Suite scenarios by name are resolved on top of it
//! by `valveless_bench::suite::Suite::resolve_scenario`.

use std::path::{Path, PathBuf};

use rand::{RngCore, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::config::{self, check_keys, fmt_num, join, number, require, show, string, table, wrong_type};
use crate::error::{EnvError, Result};
use crate::params::PlantParams;
use crate::reference::{RandomSegments, ReferenceSpec, Segment, SetPoint, Shaping};

/// Highest control rate a scenario may ask for [Hz]: a period of at least one plant substep
/// (0.575 ms at the default integrator) and some margin for finer substeps.
pub const MAX_CONTROL_RATE_HZ: f64 = 10_000.0;

/// Lowest control rate a scenario may ask for [Hz]: one step integrates the whole period
/// (1 739 substeps at 1 Hz), so a vanishing rate would hang a single step.
pub const MIN_CONTROL_RATE_HZ: f64 = 1.0;

/// Most control periods one episode may have (duration × rate): its reference samples are
/// held in memory (10⁶ periods are 5.6 h at 50 Hz).
pub const MAX_EPISODE_PERIODS: f64 = 1e6;

/// Built-in scenarios: (name, path in the repository, text).
const SCENARIOS: &[(&str, &str, &str)] = &[
    (
        "extend-retract",
        "env/scenarios/extend-retract.toml",
        include_str!("../scenarios/extend-retract.toml"),
    ),
    (
        "randomized",
        "env/scenarios/randomized.toml",
        include_str!("../scenarios/randomized.toml"),
    ),
    (
        "motor-speed-step",
        "env/scenarios/motor-speed-step.toml",
        include_str!("../scenarios/motor-speed-step.toml"),
    ),
    (
        "step-143kg",
        "env/scenarios/step-143kg.toml",
        include_str!("../scenarios/step-143kg.toml"),
    ),
    (
        "ch3-step",
        "env/scenarios/ch3-step.toml",
        include_str!("../scenarios/ch3-step.toml"),
    ),
    (
        "ch3-step-half-bulk",
        "env/scenarios/ch3-step-half-bulk.toml",
        include_str!("../scenarios/ch3-step-half-bulk.toml"),
    ),
    (
        "identify-excitation",
        "env/scenarios/identify-excitation.toml",
        include_str!("../scenarios/identify-excitation.toml"),
    ),
];

/// A distribution of one scalar in a scenario file.
#[derive(Clone, Debug, PartialEq)]
pub enum Distribution {
    /// Always this value (`x = 1.0` in the file).
    Fixed(f64),
    /// Uniform on [low, high) (`x = { uniform = [low, high] }`).
    Uniform {
        /// Lower end.
        low: f64,
        /// Upper end.
        high: f64,
    },
    /// One of the values, each equally likely (`x = { choice = [a, b, …] }`).
    Choice(Vec<f64>),
}

impl Distribution {
    /// The value for the uniform number `u ∈ [0, 1)` (see the module doc for the mapping).
    pub fn at(&self, u: f64) -> f64 {
        match self {
            Distribution::Fixed(x) => *x,
            Distribution::Uniform { low, high } => (low + u * (high - low)).min(*high),
            Distribution::Choice(values) => values[((u * values.len() as f64) as usize).min(values.len() - 1)],
        }
    }

    /// The whole number for `u` (bounds and values are whole, checked on reading): a uniform
    /// draws each of low, low + 1, …, high with equal chance.
    pub fn whole_at(&self, u: f64) -> f64 {
        match self {
            Distribution::Uniform { low, high } => (low + (u * (high - low + 1.0)).floor()).min(*high),
            other => other.at(u),
        }
    }

    /// Smallest and largest value the distribution can give.
    pub fn support(&self) -> (f64, f64) {
        match self {
            Distribution::Fixed(x) => (*x, *x),
            Distribution::Uniform { low, high } => (*low, *high),
            Distribution::Choice(values) => values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(*v), hi.max(*v))
            }),
        }
    }

    /// Whether it always gives the same value.
    pub fn is_fixed(&self) -> bool {
        let (lo, hi) = self.support();
        lo == hi
    }
}

/// The load mass to draw: added weights, or the total moving mass (platform + added).
#[derive(Clone, Debug, PartialEq)]
pub enum MassDraw {
    /// `added_mass_kg`: the thesis' "mass", weights on the platform [kg].
    Added(Distribution),
    /// `moving_mass_kg`: total moving mass [kg], at least the platform mass.
    Total(Distribution),
}

/// The `[randomize]` section: every key optional, absent = the nominal value.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Randomization {
    /// Load mass.
    pub load_mass: Option<MassDraw>,
    /// Initial shaft speed [rpm] (later changes: [`Scenario::shaft_speed_steps`]).
    pub shaft_speed_rpm: Option<Distribution>,
    /// Factor on the bulk modulus β [-] (Fig. 3.11: 0.5).
    pub bulk_modulus_scale: Option<Distribution>,
    /// Factor on static, Coulomb and viscous friction [-].
    pub friction_scale: Option<Distribution>,
    /// Pump time constant τ_p [s].
    pub pump_time_constant_s: Option<Distribution>,
    /// Factor on the dead-zone currents i_a and i_b [-] (Fig. 7.2).
    pub dead_zone_scale: Option<Distribution>,
    /// Pressure noise standard deviation [Pa].
    pub pressure_noise_pa: Option<Distribution>,
    /// Position noise standard deviation [m].
    pub position_noise_m: Option<Distribution>,
    /// Transport delay [control periods], whole numbers.
    pub delay_periods: Option<Distribution>,
}

/// A scheduled shaft speed change (Fig. 7.12: 800 → 1200 rpm at about 40 s).
#[derive(Clone, Debug, PartialEq)]
pub struct SpeedStepSpec {
    /// When the speed changes [s].
    pub time_s: f64,
    /// The new speed [rpm].
    pub speed_rpm: Distribution,
}

/// A scheduled external force pulse, each part a distribution.
#[derive(Clone, Debug, PartialEq)]
pub struct ForcePulseSpec {
    /// Start [s].
    pub start_s: Distribution,
    /// Duration [s].
    pub duration_s: Distribution,
    /// Force F_ext [N], positive pushes the rod in.
    pub force_n: Distribution,
}

/// Drawn shaft speed change of an episode.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpeedStep {
    /// When the speed changes [s].
    pub time_s: f64,
    /// The new speed [rpm].
    pub speed_rpm: f64,
}

/// Drawn external force pulse of an episode: F_ext(t) = `force_n` on [start, start + duration).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ForcePulse {
    /// Start [s].
    pub start_s: f64,
    /// Duration [s].
    pub duration_s: f64,
    /// Force F_ext [N], positive pushes the rod in (DESIGN §2.2).
    pub force_n: f64,
}

/// Where a scenario's plant parameters come from.
#[derive(Clone, Debug, PartialEq)]
pub enum PlantSource {
    /// A built-in preset ([`config::preset_names`]).
    Preset(String),
    /// A preset file, resolved against the scenario file's folder.
    File(PathBuf),
}

/// A scenario file, parsed and checked.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// Short name (for built-ins, the name [`Scenario::builtin`] takes).
    pub name: String,
    /// What it is for.
    pub description: String,
    /// The thesis experiment or figure it reproduces.
    pub thesis: String,
    /// The file (or other origin) it was read from, for messages.
    pub origin: String,
    /// The preset it starts from.
    pub plant: PlantSource,
    /// The `[overrides]` table as written (preset format, partial).
    pub overrides: toml::Table,
    /// Preset plus overrides: the nominal parameters, before any draw.
    pub nominal: PlantParams,
    /// Controller rate [Hz] (§7.2: 50 Hz, at most 100 Hz).
    pub control_rate_hz: f64,
    /// Episode length [s].
    pub duration_s: f64,
    /// Initial rod position [m].
    pub initial_position_m: Distribution,
    /// Desired trajectory.
    pub reference: ReferenceSpec,
    /// Distributions of the true parameters.
    pub randomize: Randomization,
    /// Shaft speed changes during the episode, in time order.
    pub shaft_speed_steps: Vec<SpeedStepSpec>,
    /// External force pulses.
    pub force_pulses: Vec<ForcePulseSpec>,
}

/// One drawn episode: everything a run needs, and nothing random left.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// The seed it was drawn with.
    pub seed: u64,
    /// True parameters for the plant (drawn).
    pub params: PlantParams,
    /// Nominal parameters (preset + overrides, undrawn): the controllers' prior.
    pub nominal: PlantParams,
    /// Controller rate [Hz].
    pub control_rate_hz: f64,
    /// Episode length [s].
    pub duration_s: f64,
    /// Initial rod position [m].
    pub initial_position_m: f64,
    /// Desired trajectory: the scenario's, or drawn from it for `random-segments` (never a
    /// [`ReferenceSpec::RandomSegments`]; deserializing one is an error).
    #[serde(deserialize_with = "drawn_reference")]
    pub reference: ReferenceSpec,
    /// Shaft speed changes, in time order (before the first: `params.pump.shaft_speed_rpm`).
    pub shaft_speed_steps: Vec<SpeedStep>,
    /// External force pulses.
    pub force_pulses: Vec<ForcePulse>,
    /// Seed for the sensor-noise stream, derived from `seed`.
    pub noise_seed: u64,
}

impl Episode {
    /// Control period [s].
    pub fn control_period_s(&self) -> f64 {
        1.0 / self.control_rate_hz
    }

    /// Number of control periods in the episode, `round(duration · rate)`.
    pub fn period_count(&self) -> usize {
        (self.duration_s * self.control_rate_hz).round() as usize
    }

    /// Scheduled shaft speed at time `t_s` [rpm]: the last step at or before `t_s`. A step at
    /// a period boundary takes effect in the period that starts there, even when k·T rounds to
    /// just below the step's time (1e-12 s of slack).
    pub fn shaft_speed_at(&self, t_s: f64) -> f64 {
        self.shaft_speed_steps
            .iter()
            .take_while(|s| s.time_s <= t_s + 1e-12)
            .last()
            .map_or(self.params.pump.shaft_speed_rpm, |s| s.speed_rpm)
    }

    /// External force at time `t_s` [N]: the sum of the pulses active then (`start_s` ≤ t <
    /// `start_s + duration_s`).
    pub fn external_force_at(&self, t_s: f64) -> f64 {
        self.force_pulses
            .iter()
            .filter(|p| t_s >= p.start_s && t_s < p.start_s + p.duration_s)
            .map(|p| p.force_n)
            .sum()
    }
}

/// A `[randomize]` key: its name, the values allowed and why, and whether it is a count.
struct Slot {
    key: &'static str,
    range: config::Range,
    why: &'static str,
    whole: bool,
}

const fn slot(key: &'static str, range: config::Range, why: &'static str) -> Slot {
    Slot {
        key,
        range,
        why,
        whole: false,
    }
}

const ADDED_MASS: Slot = slot(
    "added_mass_kg",
    config::schema::NON_NEGATIVE,
    "a mass cannot be negative",
);
const MOVING_MASS: Slot = slot(
    "moving_mass_kg",
    config::schema::POSITIVE,
    "the total moving mass must be positive",
);
const SHAFT_SPEED: Slot = slot(
    "shaft_speed_rpm",
    config::schema::NON_NEGATIVE,
    "the motor turns one way (0 = stopped)",
);
const BULK_SCALE: Slot = slot(
    "bulk_modulus_scale",
    config::schema::POSITIVE,
    "the fluid must resist compression",
);
const FRICTION_SCALE: Slot = slot(
    "friction_scale",
    config::schema::NON_NEGATIVE,
    "friction cannot create energy",
);
const PUMP_TAU: Slot = slot(
    "pump_time_constant_s",
    config::schema::POSITIVE,
    "a time constant must be positive",
);
const DEAD_ZONE_SCALE: Slot = slot(
    "dead_zone_scale",
    config::schema::POSITIVE,
    "the currents i_a < i_b keep their order",
);
const PRESSURE_NOISE: Slot = slot(
    "pressure_noise_pa",
    config::schema::NON_NEGATIVE,
    "a standard deviation cannot be negative",
);
const POSITION_NOISE: Slot = slot(
    "position_noise_m",
    config::schema::NON_NEGATIVE,
    "a standard deviation cannot be negative",
);
const DELAY: Slot = Slot {
    key: "delay_periods",
    range: config::Range {
        min: config::schema::Bound::Inclusive(0.0),
        max: config::schema::Bound::Inclusive(crate::sensors::MAX_DELAY_PERIODS as f64),
    },
    why: "a delay is a whole number of control periods, at most the files' limit (sensors::MAX_DELAY_PERIODS)",
    whole: true,
};
const RANDOMIZE_SLOTS: [&Slot; 10] = [
    &ADDED_MASS,
    &MOVING_MASS,
    &SHAFT_SPEED,
    &BULK_SCALE,
    &FRICTION_SCALE,
    &PUMP_TAU,
    &DEAD_ZONE_SCALE,
    &PRESSURE_NOISE,
    &POSITION_NOISE,
    &DELAY,
];

const TOP_KEYS: &[&str] = &[
    "name",
    "description",
    "thesis",
    "preset",
    "preset_file",
    "control_rate_hz",
    "duration_s",
    "initial_position_m",
    "overrides",
    "reference",
    "randomize",
    "shaft_speed_steps",
    "force_pulses",
];

const REFERENCE_KINDS: &[&str] = &["hold", "steps", "two-sine", "sweep", "segments", "random-segments"];

/// The ranges of a `random-segments` reference, each `[min, max]`.
const RANDOM_SEGMENTS_RANGES: [&str; 6] = [
    "position_range_m",
    "segment_duration_s",
    "step_natural_frequency_rad_per_s",
    "sine_frequency_hz",
    "sine_amplitude_m",
    "sweep_end_hz",
];

/// How far the stream of a `random-segments` reference is jumped ahead of the episode's draws:
/// ⌊2¹²⁸/φ⌋ (module doc).
const REFERENCE_STREAM_JUMP: u128 = 0x9e37_79b9_7f4a_7c15_f39c_c060_5ced_c834;

/// Where a scenario comes from, as [`Scenario::resolve_source`] reads it.
#[derive(Clone, Debug, PartialEq)]
pub enum ScenarioSource {
    /// A built-in scenario by name ([`Scenario::builtin_names`]).
    Builtin(String),
    /// A scenario file.
    File(PathBuf),
    /// Scenario content already parsed (a Python dict), named `origin` in messages.
    Table {
        /// The scenario in the file format.
        table: toml::Table,
        /// What messages call it (e.g. `scenario dict`).
        origin: String,
    },
}

impl ScenarioSource {
    /// A spec as users write it. A built-in name is that scenario; so is any spec that neither
    /// looks like a path (no `/` or `\`, no `.toml` ending) nor names an existing file, so a
    /// mistyped name is `UnknownName` listing the built-ins, not a missing file; anything else
    /// is a file.
    pub fn from_spec(spec: &str) -> Self {
        let looks_like_path = spec.ends_with(".toml") || spec.contains(['/', '\\']);
        if Scenario::builtin_names().contains(&spec) || !(looks_like_path || Path::new(spec).is_file()) {
            ScenarioSource::Builtin(spec.to_owned())
        } else {
            ScenarioSource::File(PathBuf::from(spec))
        }
    }
}

/// The entry of [`SCENARIOS`] named `name` (`UnknownName` lists them).
fn builtin_entry(name: &str) -> Result<&'static (&'static str, &'static str, &'static str)> {
    SCENARIOS
        .iter()
        .find(|(n, _, _)| *n == name)
        .ok_or_else(|| EnvError::UnknownName {
            kind: "scenario",
            name: name.to_owned(),
            available: Scenario::builtin_names().join(", "),
        })
}

impl Scenario {
    /// Names of the built-in scenarios.
    pub fn builtin_names() -> &'static [&'static str] {
        &[
            "extend-retract",
            "randomized",
            "motor-speed-step",
            "step-143kg",
            "ch3-step",
            "ch3-step-half-bulk",
            "identify-excitation",
        ]
    }

    /// A built-in scenario (`UnknownName` lists them).
    pub fn builtin(name: &str) -> Result<Self> {
        let (_, origin, text) = builtin_entry(name)?;
        Self::from_toml_str(text, origin)
    }

    /// The text of a built-in scenario file.
    pub fn builtin_text(name: &str) -> Result<&'static str> {
        builtin_entry(name).map(|(_, _, text)| *text)
    }

    /// Reads and checks a scenario file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| EnvError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The scenario `spec` names (a built-in name or a file path, [`ScenarioSource::from_spec`]),
    /// with `preset` (a built-in name, or a preset file's path) and `control_rate_hz`, when
    /// given, replacing the scenario's own.
    ///
    /// A replacement is written into the scenario's table and the whole scenario is checked
    /// again, so every range it checks against its plant (initial position inside the stroke, a
    /// total mass above the platform mass, …) holds for the new preset too; messages then name
    /// the origin as `<file> with preset = "<name>"` or `<file> with control_rate_hz = <rate>`.
    /// An unknown preset is `UnknownName` listing the presets; an unknown built-in name lists
    /// the built-in scenarios; a file that cannot be read is `Io` naming it.
    ///
    /// ```
    /// use valveless_env::scenario::Scenario;
    /// let s = Scenario::resolve("extend-retract", Some("ch3"), Some(100.0)).unwrap();
    /// assert_eq!((s.control_rate_hz, s.nominal), (100.0, valveless_env::config::preset("ch3").unwrap()));
    /// let e = Scenario::resolve("extend-retract", None, Some(0.0)).unwrap_err().to_string();
    /// assert!(e.contains("with control_rate_hz = 0: field `control_rate_hz` = 0: must be > 0"), "{e}");
    /// ```
    pub fn resolve(spec: &str, preset: Option<&str>, control_rate_hz: Option<f64>) -> Result<Self> {
        Self::resolve_source(&ScenarioSource::from_spec(spec), preset, control_rate_hz)
    }

    /// [`Scenario::resolve`] for a source already told apart (e.g. a Python dict as a table).
    pub fn resolve_source(source: &ScenarioSource, preset: Option<&str>, control_rate_hz: Option<f64>) -> Result<Self> {
        // A preset that is not a built-in name but a file (e.g. one `valveless identify` wrote)
        // becomes the scenario's `preset_file`.
        let preset_file = preset.filter(|p| !config::preset_names().contains(p) && Path::new(p).is_file());
        if let Some(path) = preset_file {
            config::load_preset_file(Path::new(path))?;
        } else if let Some(name) = preset {
            // An unknown name is an `UnknownName` listing the presets, not a scenario field error.
            config::preset(name)?;
        }
        let replaced = preset.is_some() || control_rate_hz.is_some();
        let (mut doc, mut origin) = match source {
            ScenarioSource::Builtin(name) if !replaced => return Self::builtin(name),
            ScenarioSource::File(path) if !replaced => return Self::from_file(path),
            ScenarioSource::Builtin(name) => {
                let (_, origin, text) = builtin_entry(name)?;
                (config::parse_toml(text, origin)?, (*origin).to_owned())
            }
            ScenarioSource::File(path) => {
                let origin = path.display().to_string();
                let text = std::fs::read_to_string(path).map_err(|source| EnvError::Io {
                    path: origin.clone(),
                    source,
                })?;
                (config::parse_toml(&text, &origin)?, origin)
            }
            ScenarioSource::Table { table, origin } => (table.clone(), origin.clone()),
        };
        if let Some(path) = preset_file {
            let absolute = std::path::absolute(path).unwrap_or_else(|_| PathBuf::from(path));
            doc.remove("preset");
            doc.insert(
                "preset_file".into(),
                toml::Value::String(absolute.display().to_string()),
            );
            origin = format!("{origin} with preset_file = \"{path}\"");
        } else if let Some(name) = preset {
            doc.remove("preset_file");
            doc.insert("preset".into(), toml::Value::String(name.to_owned()));
            origin = format!("{origin} with preset = \"{name}\"");
        }
        if let Some(rate) = control_rate_hz {
            doc.insert("control_rate_hz".into(), toml::Value::Float(rate));
            origin = format!("{origin} with control_rate_hz = {}", fmt_num(rate));
        }
        Self::from_table(&doc, &origin)
    }

    /// Parses and checks a scenario; `origin` names it in errors and, if it is a path, is where
    /// a relative `preset_file` is looked up.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self> {
        Self::from_table(&config::parse_toml(text, origin)?, origin)
    }

    /// Checks a scenario already parsed into a TOML table (a suite's inline definition, a
    /// Python dict), as [`Scenario::from_toml_str`] checks its text.
    pub fn from_table(doc: &toml::Table, origin: &str) -> Result<Self> {
        Self::from_table_at(doc, origin, Path::new(origin).parent().unwrap_or(Path::new("")))
    }

    /// [`Scenario::from_table`] with a relative `preset_file` looked up in `dir` (the folder of
    /// the file the table came from, when `origin` is not its path).
    pub fn from_table_at(doc: &toml::Table, origin: &str, dir: &Path) -> Result<Self> {
        check_keys(doc, TOP_KEYS, origin, "")?;
        let text_field = |key: &str| -> Result<String> {
            let s = string(require(doc, key, origin, "")?, origin, key)?;
            if s.trim().is_empty() {
                return Err(invalid(origin, key, "\"\"".to_owned(), "must not be empty"));
            }
            Ok(s.to_owned())
        };
        let name = text_field("name")?;
        let description = text_field("description")?;
        let thesis = text_field("thesis")?;

        let (plant, mut nominal) = match (doc.get("preset"), doc.get("preset_file")) {
            (Some(_), Some(_)) => {
                let both = "give `preset` (a built-in name) or `preset_file` (a path), not both";
                return Err(invalid(origin, "preset_file", show(&doc["preset_file"]), both));
            }
            (None, None) => {
                return Err(EnvError::MissingField {
                    origin: origin.to_owned(),
                    field: "preset".to_owned(),
                });
            }
            (Some(p), None) => {
                let p = string(p, origin, "preset")?;
                let params = config::preset(p).map_err(|e| match e {
                    EnvError::UnknownName { available, .. } => invalid(
                        origin,
                        "preset",
                        format!("\"{p}\""),
                        &format!("not a built-in preset (built in: {available})"),
                    ),
                    other => other,
                })?;
                (PlantSource::Preset(p.to_owned()), params)
            }
            (None, Some(f)) => {
                let f = string(f, origin, "preset_file")?;
                let path = dir.join(f);
                (PlantSource::File(path.clone()), config::load_preset_file(&path)?)
            }
        };
        let overrides = match doc.get("overrides") {
            Some(v) => table(v, origin, "overrides")?.clone(),
            None => toml::Table::new(),
        };
        config::apply_overrides_at(&mut nominal, &overrides, origin, "overrides")?;

        let control_rate_hz = positive(require(doc, "control_rate_hz", origin, "")?, origin, "control_rate_hz")?;
        if control_rate_hz > MAX_CONTROL_RATE_HZ {
            return Err(invalid(
                origin,
                "control_rate_hz",
                fmt_num(control_rate_hz),
                &format!(
                    "must be ≤ {} Hz (a control period is at least one plant substep)",
                    fmt_num(MAX_CONTROL_RATE_HZ)
                ),
            ));
        }
        if control_rate_hz < MIN_CONTROL_RATE_HZ {
            return Err(invalid(
                origin,
                "control_rate_hz",
                fmt_num(control_rate_hz),
                &format!(
                    "must be ≥ {} Hz (one step integrates the whole period)",
                    fmt_num(MIN_CONTROL_RATE_HZ)
                ),
            ));
        }
        let duration_s = positive(require(doc, "duration_s", origin, "")?, origin, "duration_s")?;
        if duration_s * control_rate_hz > MAX_EPISODE_PERIODS {
            return Err(invalid(
                origin,
                "duration_s",
                fmt_num(duration_s),
                &format!(
                    "× control_rate_hz = {} gives {} periods, more than the {} an episode's reference may hold",
                    fmt_num(control_rate_hz),
                    fmt_num((duration_s * control_rate_hz).round()),
                    fmt_num(MAX_EPISODE_PERIODS)
                ),
            ));
        }
        if (duration_s * control_rate_hz).round() < 1.0 {
            return Err(invalid(
                origin,
                "duration_s",
                fmt_num(duration_s),
                &format!(
                    "× control_rate_hz = {} gives no control period: an episode needs at least one",
                    fmt_num(control_rate_hz)
                ),
            ));
        }
        let initial_position_m = distribution(
            require(doc, "initial_position_m", origin, "")?,
            origin,
            "initial_position_m",
        )?;
        check_support(
            &initial_position_m,
            origin,
            "initial_position_m",
            0.0,
            nominal.cylinder.stroke_m,
            "the rod starts inside the stroke",
        )?;

        let reference = reference(require(doc, "reference", origin, "")?, origin, &nominal)?;
        check_segments_inside(
            &reference,
            origin,
            nominal.cylinder.stroke_m,
            1.0 / control_rate_hz,
            (duration_s * control_rate_hz).round() as usize,
        )?;
        let randomize = match doc.get("randomize") {
            Some(v) => randomization(table(v, origin, "randomize")?, origin, &nominal)?,
            None => Randomization::default(),
        };
        let shaft_speed_steps = speed_steps(doc.get("shaft_speed_steps"), origin, duration_s)?;
        let force_pulses = force_pulses(doc.get("force_pulses"), origin, duration_s)?;

        Ok(Scenario {
            name,
            description,
            thesis,
            origin: origin.to_owned(),
            plant,
            overrides,
            nominal,
            control_rate_hz,
            duration_s,
            initial_position_m,
            reference,
            randomize,
            shaft_speed_steps,
            force_pulses,
        })
    }

    /// Draws one episode from `seed` (order and mapping of the draws: module doc).
    pub fn sample(&self, seed: u64) -> Result<Episode> {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let noise_seed = rng.next_u64();
        let mut unit = || unit_draw(&mut rng);
        let drawn_origin = format!("{} (drawn with seed {seed})", self.origin);
        let r = &self.randomize;
        let nominal = &self.nominal;
        let mut params = self.nominal;

        let initial_position_m = self.initial_position_m.at(unit());

        let u = unit();
        match &r.load_mass {
            Some(MassDraw::Added(d)) => {
                params.load.added_mass_kg = checked(&ADDED_MASS, d.at(u), &drawn_origin)?;
            }
            Some(MassDraw::Total(d)) => {
                let total = checked(&MOVING_MASS, d.at(u), &drawn_origin)?;
                params.load.added_mass_kg = total - nominal.load.platform_mass_kg;
            }
            None => {}
        }
        let mut draw = |slot: &Slot, d: &Option<Distribution>| -> Result<Option<f64>> {
            let u = unit();
            match d {
                Some(d) => checked(slot, if slot.whole { d.whole_at(u) } else { d.at(u) }, &drawn_origin).map(Some),
                None => Ok(None),
            }
        };
        if let Some(n) = draw(&SHAFT_SPEED, &r.shaft_speed_rpm)? {
            params.pump.shaft_speed_rpm = n;
        }
        if let Some(s) = draw(&BULK_SCALE, &r.bulk_modulus_scale)? {
            params.fluid.bulk_modulus_pa = nominal.fluid.bulk_modulus_pa * s;
        }
        if let Some(s) = draw(&FRICTION_SCALE, &r.friction_scale)? {
            params.friction.static_friction_n = nominal.friction.static_friction_n * s;
            params.friction.coulomb_friction_n = nominal.friction.coulomb_friction_n * s;
            params.friction.viscous_friction_n_s_per_m = nominal.friction.viscous_friction_n_s_per_m * s;
        }
        if let Some(t) = draw(&PUMP_TAU, &r.pump_time_constant_s)? {
            params.pump.time_constant_s = t;
        }
        if let Some(s) = draw(&DEAD_ZONE_SCALE, &r.dead_zone_scale)? {
            params.pump.dead_zone_start_ma = nominal.pump.dead_zone_start_ma * s;
            params.pump.full_displacement_current_ma = nominal.pump.full_displacement_current_ma * s;
        }
        if let Some(x) = draw(&PRESSURE_NOISE, &r.pressure_noise_pa)? {
            params.sensors.pressure_noise_pa = x;
        }
        if let Some(x) = draw(&POSITION_NOISE, &r.position_noise_m)? {
            params.sensors.position_noise_m = x;
        }
        if let Some(k) = draw(&DELAY, &r.delay_periods)? {
            params.sensors.delay_periods = k as u32;
        }
        config::validate_with(&params, &drawn_origin, false)?;

        let shaft_speed_steps = self
            .shaft_speed_steps
            .iter()
            .map(|s| SpeedStep {
                time_s: s.time_s,
                speed_rpm: s.speed_rpm.at(unit()),
            })
            .collect();
        let force_pulses = self
            .force_pulses
            .iter()
            .map(|p| {
                let start_s = p.start_s.at(unit());
                let duration_s = p.duration_s.at(unit());
                ForcePulse {
                    start_s,
                    duration_s,
                    force_n: p.force_n.at(unit()),
                }
            })
            .collect();
        let mut episode = Episode {
            seed,
            params,
            nominal: self.nominal,
            control_rate_hz: self.control_rate_hz,
            duration_s: self.duration_s,
            initial_position_m,
            reference: self.reference.clone(),
            shaft_speed_steps,
            force_pulses,
            noise_seed,
        };
        if let ReferenceSpec::RandomSegments(random) = &self.reference {
            let mut stream = Pcg64Mcg::seed_from_u64(seed);
            stream.advance(REFERENCE_STREAM_JUMP);
            episode.reference = random.resolve(
                initial_position_m,
                episode.control_period_s(),
                episode.period_count(),
                &mut || unit_draw(&mut stream),
            );
        }
        Ok(episode)
    }
}

/// The next uniform number in [0, 1) of `rng`: `(next_u64 >> 11)·2⁻⁵³` (module doc).
fn unit_draw(rng: &mut Pcg64Mcg) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Deserializes an [`Episode`]'s reference, refusing the undrawn `random-segments`.
fn drawn_reference<'de, D: serde::Deserializer<'de>>(deserializer: D) -> std::result::Result<ReferenceSpec, D::Error> {
    match ReferenceSpec::deserialize(deserializer)? {
        ReferenceSpec::RandomSegments(_) => Err(serde::de::Error::custom(
            "an episode's reference is drawn: `random-segments` belongs in a scenario, its episodes hold \
             `segments`",
        )),
        drawn => Ok(drawn),
    }
}

fn invalid(origin: &str, field: &str, value: String, reason: &str) -> EnvError {
    EnvError::InvalidValue {
        origin: origin.to_owned(),
        field: field.to_owned(),
        value,
        reason: reason.to_owned(),
    }
}

/// A drawn value, checked against its slot (the support was checked on reading; this guards
/// the mapping).
fn checked(slot: &Slot, x: f64, origin: &str) -> Result<f64> {
    if slot.range.contains(x) {
        Ok(x)
    } else {
        Err(invalid(
            origin,
            &join("randomize", slot.key),
            fmt_num(x),
            &format!("must be {}: {}", slot.range.describe(""), slot.why),
        ))
    }
}

fn positive(value: &toml::Value, origin: &str, field: &str) -> Result<f64> {
    let x = number(value, origin, field)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(invalid(origin, field, show(value), "must be > 0"))
    }
}

/// Reads a distribution: a number, `{ uniform = [low, high] }` or `{ choice = [..] }`.
fn distribution(value: &toml::Value, origin: &str, field: &str) -> Result<Distribution> {
    let numbers = |v: &toml::Value, path: &str| -> Result<Vec<f64>> {
        let items = v
            .as_array()
            .ok_or_else(|| wrong_type(v, "an array of numbers", origin, path))?;
        items
            .iter()
            .enumerate()
            .map(|(k, x)| number(x, origin, &format!("{path}[{k}]")))
            .collect()
    };
    match value {
        toml::Value::Integer(_) | toml::Value::Float(_) => Ok(Distribution::Fixed(number(value, origin, field)?)),
        toml::Value::Table(t) => {
            check_keys(t, &["uniform", "choice"], origin, field)?;
            match (t.get("uniform"), t.get("choice")) {
                (Some(u), None) => {
                    let path = join(field, "uniform");
                    let bounds = numbers(u, &path)?;
                    let [low, high] = bounds[..] else {
                        return Err(invalid(origin, &path, show(u), "expected [low, high]"));
                    };
                    if low > high {
                        return Err(invalid(origin, &path, show(u), "low > high"));
                    }
                    Ok(Distribution::Uniform { low, high })
                }
                (None, Some(c)) => {
                    let path = join(field, "choice");
                    let values = numbers(c, &path)?;
                    if values.is_empty() {
                        return Err(invalid(origin, &path, show(c), "needs at least one value"));
                    }
                    Ok(Distribution::Choice(values))
                }
                _ => Err(invalid(
                    origin,
                    field,
                    show(value),
                    "expected a number, { uniform = [low, high] } or { choice = [a, b, …] }",
                )),
            }
        }
        other => Err(wrong_type(
            other,
            "a number, { uniform = [low, high] } or { choice = [a, b, …] }",
            origin,
            field,
        )),
    }
}

/// Checks that every value of `d` lies in [min, max].
fn check_support(d: &Distribution, origin: &str, field: &str, min: f64, max: f64, why: &str) -> Result<()> {
    let (lo, hi) = d.support();
    if lo < min || hi > max {
        let bad = if lo < min { lo } else { hi };
        return Err(invalid(
            origin,
            field,
            fmt_num(bad),
            &format!("must be in [{}, {}]: {why}", fmt_num(min), fmt_num(max)),
        ));
    }
    Ok(())
}

/// Reads a slot's distribution and checks it can only give allowed values.
fn slot_distribution(table: &toml::Table, slot: &Slot, origin: &str) -> Result<Option<Distribution>> {
    let Some(value) = table.get(slot.key) else {
        return Ok(None);
    };
    let field = join("randomize", slot.key);
    let d = distribution(value, origin, &field)?;
    let (lo, hi) = d.support();
    for x in [lo, hi] {
        if !slot.range.contains(x) {
            return Err(invalid(
                origin,
                &field,
                fmt_num(x),
                &format!(
                    "the distribution can give {}, must be {}: {}",
                    fmt_num(x),
                    slot.range.describe(""),
                    slot.why
                ),
            ));
        }
    }
    if slot.whole {
        let values = match &d {
            Distribution::Fixed(x) => vec![*x],
            Distribution::Uniform { low, high } => vec![*low, *high],
            Distribution::Choice(v) => v.clone(),
        };
        if let Some(x) = values.iter().find(|x| x.fract() != 0.0) {
            return Err(invalid(origin, &field, fmt_num(*x), "must be a whole number"));
        }
    }
    Ok(Some(d))
}

fn randomization(table: &toml::Table, origin: &str, nominal: &PlantParams) -> Result<Randomization> {
    let keys: Vec<&str> = RANDOMIZE_SLOTS.iter().map(|s| s.key).collect();
    check_keys(table, &keys, origin, "randomize")?;
    let added = slot_distribution(table, &ADDED_MASS, origin)?;
    let total = slot_distribution(table, &MOVING_MASS, origin)?;
    let load_mass = match (added, total) {
        (Some(_), Some(_)) => {
            return Err(invalid(
                origin,
                "randomize.moving_mass_kg",
                show(&table["moving_mass_kg"]),
                "give added_mass_kg or moving_mass_kg (total), not both",
            ));
        }
        (Some(a), None) => Some(MassDraw::Added(a)),
        (None, Some(t)) => {
            let platform = nominal.load.platform_mass_kg;
            check_support(
                &t,
                origin,
                "randomize.moving_mass_kg",
                platform,
                f64::INFINITY,
                &format!(
                    "the total moving mass includes the {} kg platform (load.platform_mass)",
                    fmt_num(platform)
                ),
            )?;
            Some(MassDraw::Total(t))
        }
        (None, None) => None,
    };
    Ok(Randomization {
        load_mass,
        shaft_speed_rpm: slot_distribution(table, &SHAFT_SPEED, origin)?,
        bulk_modulus_scale: slot_distribution(table, &BULK_SCALE, origin)?,
        friction_scale: slot_distribution(table, &FRICTION_SCALE, origin)?,
        pump_time_constant_s: slot_distribution(table, &PUMP_TAU, origin)?,
        dead_zone_scale: slot_distribution(table, &DEAD_ZONE_SCALE, origin)?,
        pressure_noise_pa: slot_distribution(table, &PRESSURE_NOISE, origin)?,
        position_noise_m: slot_distribution(table, &POSITION_NOISE, origin)?,
        delay_periods: slot_distribution(table, &DELAY, origin)?,
    })
}

/// The tables of an array of tables (`[[key]]`), each with its path `key[k]`.
fn table_array<'a>(value: Option<&'a toml::Value>, origin: &str, key: &str) -> Result<Vec<(String, &'a toml::Table)>> {
    let Some(value) = value else { return Ok(Vec::new()) };
    let items = value
        .as_array()
        .ok_or_else(|| wrong_type(value, &format!("an array of tables ([[{key}]])"), origin, key))?;
    items
        .iter()
        .enumerate()
        .map(|(k, v)| {
            let path = format!("{key}[{k}]");
            table(v, origin, &path).map(|t| (path, t))
        })
        .collect()
}

fn speed_steps(value: Option<&toml::Value>, origin: &str, duration_s: f64) -> Result<Vec<SpeedStepSpec>> {
    let mut steps: Vec<SpeedStepSpec> = Vec::new();
    for (path, t) in table_array(value, origin, "shaft_speed_steps")? {
        check_keys(t, &["time_s", "speed_rpm"], origin, &path)?;
        let time_path = join(&path, "time_s");
        let time_v = require(t, "time_s", origin, &path)?;
        let time_s = number(time_v, origin, &time_path)?;
        if !(0.0..=duration_s).contains(&time_s) {
            return Err(invalid(
                origin,
                &time_path,
                show(time_v),
                &format!("must be in [0, duration_s = {}]", fmt_num(duration_s)),
            ));
        }
        if let Some(prev) = steps.last() {
            if time_s <= prev.time_s {
                return Err(invalid(
                    origin,
                    &time_path,
                    show(time_v),
                    "steps must be in increasing time order",
                ));
            }
        }
        let speed_path = join(&path, "speed_rpm");
        let speed_rpm = distribution(require(t, "speed_rpm", origin, &path)?, origin, &speed_path)?;
        check_support(
            &speed_rpm,
            origin,
            &speed_path,
            0.0,
            f64::INFINITY,
            "the motor turns one way (0 = stopped)",
        )?;
        steps.push(SpeedStepSpec { time_s, speed_rpm });
    }
    Ok(steps)
}

fn force_pulses(value: Option<&toml::Value>, origin: &str, duration_s: f64) -> Result<Vec<ForcePulseSpec>> {
    let mut pulses = Vec::new();
    for (path, t) in table_array(value, origin, "force_pulses")? {
        check_keys(t, &["start_s", "duration_s", "force_n"], origin, &path)?;
        let read = |key: &str| distribution(require(t, key, origin, &path)?, origin, &join(&path, key));
        let start_s = read("start_s")?;
        check_support(
            &start_s,
            origin,
            &join(&path, "start_s"),
            0.0,
            duration_s,
            "the pulse starts within the episode",
        )?;
        let length = read("duration_s")?;
        let (shortest, _) = length.support();
        if shortest <= 0.0 {
            return Err(invalid(
                origin,
                &join(&path, "duration_s"),
                fmt_num(shortest),
                "must be > 0",
            ));
        }
        pulses.push(ForcePulseSpec {
            start_s,
            duration_s: length,
            force_n: read("force_n")?,
        });
    }
    Ok(pulses)
}

/// Reads `[reference]` into a [`ReferenceSpec`] (serde) and checks it against the stroke.
fn reference(value: &toml::Value, origin: &str, nominal: &PlantParams) -> Result<ReferenceSpec> {
    let t = table(value, origin, "reference")?;
    if let Some((path, x)) = config::first_non_finite(value, "reference") {
        return Err(invalid(origin, &path, fmt_num(x), "must be finite"));
    }
    let kind_v = require(t, "kind", origin, "reference")?;
    let kind = string(kind_v, origin, "reference.kind")?;
    if !REFERENCE_KINDS.contains(&kind) {
        let hint = config::did_you_mean(kind, REFERENCE_KINDS.iter().copied());
        return Err(invalid(
            origin,
            "reference.kind",
            format!("\"{kind}\""),
            &format!("expected one of: {}{hint}", REFERENCE_KINDS.join(", ")),
        ));
    }
    // Nested parts first, so an error inside one set point names it.
    if kind == "steps" {
        if let Some(points) = t.get("set_points").and_then(|v| v.as_array()) {
            for (k, point) in points.iter().enumerate() {
                deserialize::<SetPoint>(point, origin, &format!("reference.set_points[{k}]"))?;
            }
        }
        if let Some(shaping) = t.get("shaping") {
            deserialize::<Shaping>(shaping, origin, "reference.shaping")?;
        }
    }
    if kind == "random-segments" {
        for key in RANDOM_SEGMENTS_RANGES {
            if let Some(v) = t.get(key) {
                range_pair(v, origin, &join("reference", key))?;
            }
        }
    }
    let spec: ReferenceSpec = deserialize(value, origin, "reference")?;
    check_reference(&spec, origin, nominal.cylinder.stroke_m)?;
    Ok(spec)
}

/// Deserializes `value` (serde, via toml) and turns serde's message into an error naming
/// `path`: a missing or unknown key becomes `MissingField` / `UnknownField` at `path.key`.
fn deserialize<T: serde::de::DeserializeOwned>(value: &toml::Value, origin: &str, path: &str) -> Result<T> {
    value.clone().try_into().map_err(|e: toml::de::Error| {
        let message = e.message().trim().to_owned();
        let quoted: Vec<&str> = message.split('`').skip(1).step_by(2).collect();
        let has = |key: &str| value.as_table().is_some_and(|t| t.contains_key(key));
        match quoted.first() {
            Some(key) if message.starts_with("missing field") && !has(key) => EnvError::MissingField {
                origin: origin.to_owned(),
                field: join(path, key),
            },
            Some(key) if message.starts_with("unknown field") && has(key) => EnvError::UnknownField {
                origin: origin.to_owned(),
                field: join(path, key),
                hint: config::did_you_mean(key, quoted[1..].iter().copied()),
            },
            _ => invalid(origin, path, show(value), &message),
        }
    })
}

/// Checks that `value` is a `[min, max]` pair of numbers (their order is checked with the rest
/// of the reference).
fn range_pair(value: &toml::Value, origin: &str, field: &str) -> Result<()> {
    let items = value
        .as_array()
        .ok_or_else(|| wrong_type(value, "an array [min, max]", origin, field))?;
    let [min, max] = &items[..] else {
        return Err(invalid(origin, field, show(value), "expected [min, max], two numbers"));
    };
    number(min, origin, &format!("{field}[0]"))?;
    number(max, origin, &format!("{field}[1]"))?;
    Ok(())
}

/// Positions inside the stroke, times in order, positive rates.
fn check_reference(spec: &ReferenceSpec, origin: &str, stroke_m: f64) -> Result<()> {
    let inside = |field: &str, x: f64| -> Result<()> {
        if (0.0..=stroke_m).contains(&x) {
            Ok(())
        } else {
            Err(invalid(
                origin,
                field,
                fmt_num(x),
                &format!("must be in [0, {}] m, the stroke of the preset", fmt_num(stroke_m)),
            ))
        }
    };
    let at_least = |field: &str, x: f64, min: f64, strict: bool| -> Result<()> {
        if x > min || (!strict && x == min) {
            Ok(())
        } else {
            Err(invalid(
                origin,
                field,
                fmt_num(x),
                &format!("must be {} {}", if strict { ">" } else { "≥" }, fmt_num(min)),
            ))
        }
    };
    match spec {
        ReferenceSpec::Hold { position_m } => inside("reference.position_m", *position_m),
        ReferenceSpec::Steps {
            initial_m,
            set_points,
            shaping,
        } => {
            inside("reference.initial_m", *initial_m)?;
            let mut last = 0.0;
            for (k, s) in set_points.iter().enumerate() {
                at_least(&format!("reference.set_points[{k}].time_s"), s.time_s, last, false)?;
                inside(&format!("reference.set_points[{k}].position_m"), s.position_m)?;
                last = s.time_s;
            }
            if let Some(shaping) = shaping {
                at_least(
                    "reference.shaping.natural_frequency_rad_per_s",
                    shaping.natural_frequency_rad_per_s,
                    0.0,
                    true,
                )?;
                at_least("reference.shaping.damping_ratio", shaping.damping_ratio, 0.0, true)?;
            }
            Ok(())
        }
        ReferenceSpec::TwoSine {
            center_m,
            amplitude_m,
            first_frequency_hz,
            second_frequency_hz,
            switch_s,
        } => {
            at_least("reference.amplitude_m", *amplitude_m, 0.0, false)?;
            inside("reference.center_m", center_m - amplitude_m)?;
            inside("reference.center_m", center_m + amplitude_m)?;
            at_least("reference.first_frequency_hz", *first_frequency_hz, 0.0, false)?;
            at_least("reference.second_frequency_hz", *second_frequency_hz, 0.0, false)?;
            at_least("reference.switch_s", *switch_s, 0.0, false)
        }
        ReferenceSpec::Sweep {
            center_m,
            amplitude_m,
            start_hz,
            end_hz,
            sweep_s,
        } => {
            at_least("reference.amplitude_m", *amplitude_m, 0.0, false)?;
            inside("reference.center_m", center_m - amplitude_m)?;
            inside("reference.center_m", center_m + amplitude_m)?;
            at_least("reference.start_hz", *start_hz, 0.0, false)?;
            at_least("reference.end_hz", *end_hz, 0.0, false)?;
            at_least("reference.sweep_s", *sweep_s, 0.0, true)
        }
        ReferenceSpec::RandomSegments(RandomSegments {
            position_range_m,
            segment_duration_s,
            step_natural_frequency_rad_per_s,
            sine_frequency_hz,
            sine_amplitude_m,
            sweep_end_hz,
        }) => {
            let pairs = [
                ("position_range_m", position_range_m),
                ("segment_duration_s", segment_duration_s),
                ("step_natural_frequency_rad_per_s", step_natural_frequency_rad_per_s),
                ("sine_frequency_hz", sine_frequency_hz),
                ("sine_amplitude_m", sine_amplitude_m),
                ("sweep_end_hz", sweep_end_hz),
            ];
            for (key, [min, max]) in pairs {
                if min > max {
                    let shown = format!("[{}, {}]", fmt_num(*min), fmt_num(*max));
                    return Err(invalid(origin, &join("reference", key), shown, "min > max"));
                }
            }
            inside("reference.position_range_m[0]", position_range_m[0])?;
            inside("reference.position_range_m[1]", position_range_m[1])?;
            at_least("reference.segment_duration_s[0]", segment_duration_s[0], 0.0, true)?;
            at_least(
                "reference.step_natural_frequency_rad_per_s[0]",
                step_natural_frequency_rad_per_s[0],
                0.0,
                true,
            )?;
            at_least("reference.sine_frequency_hz[0]", sine_frequency_hz[0], 0.0, false)?;
            at_least("reference.sine_amplitude_m[0]", sine_amplitude_m[0], 0.0, false)?;
            at_least("reference.sweep_end_hz[0]", sweep_end_hz[0], 0.0, false)
        }
        ReferenceSpec::Segments { initial_m, segments } => {
            inside("reference.initial_m", *initial_m)?;
            for (k, segment) in segments.iter().enumerate() {
                let field = |key: &str| format!("reference.segments[{k}].{key}");
                at_least(&field("duration_s"), segment.duration_s(), 0.0, true)?;
                match *segment {
                    Segment::Hold { .. } => {}
                    Segment::Step { target_m, shaping, .. } => {
                        inside(&field("target_m"), target_m)?;
                        at_least(
                            &field("shaping.natural_frequency_rad_per_s"),
                            shaping.natural_frequency_rad_per_s,
                            0.0,
                            true,
                        )?;
                        at_least(&field("shaping.damping_ratio"), shaping.damping_ratio, 0.0, true)?;
                    }
                    Segment::Sine {
                        amplitude_m,
                        frequency_hz,
                        ..
                    } => {
                        at_least(&field("amplitude_m"), amplitude_m, 0.0, false)?;
                        at_least(&field("frequency_hz"), frequency_hz, 0.0, false)?;
                    }
                    Segment::Sweep {
                        amplitude_m,
                        start_hz,
                        end_hz,
                        ..
                    } => {
                        at_least(&field("amplitude_m"), amplitude_m, 0.0, false)?;
                        at_least(&field("start_hz"), start_hz, 0.0, false)?;
                        at_least(&field("end_hz"), end_hz, 0.0, false)?;
                    }
                }
            }
            Ok(())
        }
    }
}

/// A chain of segments starts each where the last ended, so whether it stays inside the stroke
/// shows only on its samples at the scenario's rate: the first sample outside names its time.
fn check_segments_inside(
    spec: &ReferenceSpec,
    origin: &str,
    stroke_m: f64,
    period_s: f64,
    periods: usize,
) -> Result<()> {
    if !matches!(spec, ReferenceSpec::Segments { .. }) {
        return Ok(());
    }
    let trajectory = crate::reference::ReferenceTrajectory::generate(spec, period_s, periods);
    match trajectory
        .samples()
        .iter()
        .enumerate()
        .find(|(_, r)| !(0.0..=stroke_m).contains(&r.position_m))
    {
        Some((k, r)) => Err(invalid(
            origin,
            "reference.segments",
            format!("{} m at t = {} s", fmt_num(r.position_m), fmt_num(k as f64 * period_s)),
            &format!(
                "the chain must stay in [0, {}] m, the stroke of the preset",
                fmt_num(stroke_m)
            ),
        )),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distributions_map_the_unit_draw_as_documented() {
        let u = Distribution::Uniform { low: 2.0, high: 4.0 };
        assert_eq!(u.at(0.0), 2.0);
        assert_eq!(u.at(0.5), 3.0);
        let c = Distribution::Choice(vec![1.0, 5.0, 9.0]);
        assert_eq!((c.at(0.0), c.at(0.34), c.at(0.999)), (1.0, 5.0, 9.0));
        let w = Distribution::Uniform { low: 0.0, high: 1.0 };
        assert_eq!((w.whole_at(0.49), w.whole_at(0.5), w.whole_at(0.9999)), (0.0, 1.0, 1.0));
        assert_eq!(c.support(), (1.0, 9.0));
        assert!(Distribution::Fixed(3.0).is_fixed() && !u.is_fixed());
    }

    #[test]
    fn every_builtin_scenario_parses_under_its_own_name() {
        for name in Scenario::builtin_names() {
            let s = Scenario::builtin(name).unwrap();
            assert_eq!(s.name, *name);
            s.sample(0).unwrap();
        }
        let err = Scenario::builtin("nope").unwrap_err().to_string();
        assert!(err.contains("extend-retract, randomized, motor-speed-step"), "{err}");
    }

    #[test]
    fn a_file_may_give_a_chain_of_segments_that_stays_inside_the_stroke() {
        let text = |segments: &str| {
            format!(
                "name = \"chain\"\ndescription = \"d\"\nthesis = \"t\"\npreset = \"testbed\"\n\
                 control_rate_hz = 50.0\nduration_s = 10.0\ninitial_position_m = 0.1\n[reference]\n\
                 kind = \"segments\"\ninitial_m = 0.1\nsegments = [{segments}]\n"
            )
        };
        let ok = Scenario::from_toml_str(
            &text(
                r#"{ kind = "hold", duration_s = 1.0 }, { kind = "sweep", duration_s = 4.0, amplitude_m = 0.05, start_hz = 0.1, end_hz = 1.0 }"#,
            ),
            "chain.toml",
        );
        assert!(ok.is_ok(), "{ok:?}");
        // A sweep from 0.1 m with 0.2 m amplitude leaves the stroke below 0.
        let e = Scenario::from_toml_str(
            &text(r#"{ kind = "sweep", duration_s = 4.0, amplitude_m = 0.2, start_hz = 0.1, end_hz = 1.0 }"#),
            "chain.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("reference.segments") && e.contains("must stay in [0, 0.508] m"),
            "{e}"
        );
        let e = Scenario::from_toml_str(&text(r#"{ kind = "hold", duration_s = 0.0 }"#), "chain.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("reference.segments[0].duration_s") && e.contains("must be > 0"),
            "{e}"
        );
        let e = Scenario::from_toml_str(
            &text(r#"{ kind = "step", duration_s = 1.0, target_m = 0.9, shaping = { natural_frequency_rad_per_s = 2.0, damping_ratio = 1.0 } }"#),
            "chain.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("reference.segments[0].target_m"), "{e}");
    }

    #[test]
    fn a_preset_file_replaces_the_scenarios_preset_like_a_name() {
        let dir = std::env::temp_dir().join(format!("valveless-preset-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("my-rig.toml");
        let text = config::preset_text("testbed")
            .unwrap()
            .replace("added_mass = { value = 0.0,", "added_mass = { value = 61.2,");
        std::fs::write(&path, &text).unwrap();
        let s = Scenario::resolve("extend-retract", Some(path.to_str().unwrap()), None).unwrap();
        assert_eq!(s.nominal, config::parse_preset(&text, "my-rig.toml").unwrap());
        assert!(matches!(&s.plant, PlantSource::File(p) if p.ends_with("my-rig.toml")));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn absent_slots_still_consume_their_draw() {
        // Adding a distribution for one slot must not change the draws of the others.
        let base = Scenario::builtin("randomized").unwrap();
        let mut fewer = base.clone();
        fewer.randomize.friction_scale = None;
        let (a, b) = (base.sample(11).unwrap(), fewer.sample(11).unwrap());
        assert_eq!(a.params.pump.time_constant_s, b.params.pump.time_constant_s);
        assert_eq!(a.params.load, b.params.load);
        assert_eq!(b.params.friction, base.nominal.friction);
        assert_ne!(a.params.friction, b.params.friction);
    }
}
