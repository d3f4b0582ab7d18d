//! Reference trajectories x_d, ẋ_d, ẍ_d for the rod position.
//!
//! A [`ReferenceSpec`] is data (scenario files); [`ReferenceTrajectory::generate`] turns it into
//! samples at the control rate once per episode, so the step reads a precomputed slice (and an
//! RL observation can carry a preview) without allocating.
//!
//! Step-like references are smoothed by the trajectory-shaping filter of Eq. 3.13,
//! `x_d(s) = ω_n³ / ((s + ω_n)(s² + 2ξω_n s + ω_n²)) · x̃_d(s)`, which gives continuous
//! velocity and acceleration ("smooth acceleration to prevent pressure jerks", §3.3). With
//! ξ = 1 it is `1/(s/ω_n + 1)³`, whose step response is monotone: a shaped step never passes
//! its set-point.
//!
//! # Kinds
//!
//! - `hold`, `steps` (raw or shaped), `two-sine`, `sweep`: the fixed trajectories of the thesis
//!   experiments.
//! - `segments` ([`ReferenceSpec::Segments`]): a chain of [`Segment`]s — a hold, a shaped step
//!   to a target, a sine, a linear chirp — each starting where the last ended, so the position
//!   is continuous across boundaries (velocity and acceleration may jump there: a sine starts at
//!   phase 0 on its full slope). Segment k spans the samples from the one nearest its start time
//!   (the sum of the durations before it) to the one nearest its end; past the last segment the
//!   reference holds its last position.
//! - `random-segments` ([`ReferenceSpec::RandomSegments`]): a distribution of such chains, to
//!   train learned policies on what the benchmark suites use (shaped steps, holds, sines,
//!   sweeps) without training on the suites' own scenarios. [`crate::scenario::Scenario::sample`]
//!   draws it into `segments` with [`RandomSegments::resolve`] (draw order there), from a stream
//!   of its own; it is not a trajectory itself, so [`ReferenceTrajectory::try_generate`] refuses
//!   it.
//!
//! ```toml
//! [reference]
//! kind = "random-segments"
//! position_range_m = [0.1, 0.4]                    # every position of the trajectory stays inside
//! segment_duration_s = [2.0, 8.0]                  # each segment's length, drawn uniformly
//! step_natural_frequency_rad_per_s = [2.0, 8.0]    # ω_n of a shaped step (Eq. 3.13, ξ = 1)
//! sine_frequency_hz = [0.05, 0.4]                  # a sine's frequency, a sweep's start
//! sine_amplitude_m = [0.02, 0.1]                   # sines and sweeps, cut to stay in range
//! sweep_end_hz = [0.2, 1.0]                        # a sweep's end frequency
//! ```

use serde::{Deserialize, Serialize};

use crate::error::{EnvError, Result};
use crate::scenario::Distribution;

/// The desired rod motion at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    /// Desired position x_d [m].
    pub position_m: f64,
    /// Desired velocity ẋ_d [m/s].
    pub velocity_m_per_s: f64,
    /// Desired acceleration ẍ_d [m/s²].
    pub acceleration_m_per_s2: f64,
}

/// Parameters of the shaping filter of Eq. 3.13.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shaping {
    /// Natural frequency ω_n [rad/s].
    pub natural_frequency_rad_per_s: f64,
    /// Damping ratio ξ [-].
    pub damping_ratio: f64,
}

/// One set-point change of a [`ReferenceSpec::Steps`] reference.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetPoint {
    /// When the raw set-point x̃_d jumps [s].
    pub time_s: f64,
    /// The new raw set-point [m].
    pub position_m: f64,
}

/// A reference trajectory as scenario data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ReferenceSpec {
    /// Hold a constant position.
    Hold {
        /// The position [m].
        position_m: f64,
    },
    /// Piecewise-constant set-points, optionally smoothed by Eq. 3.13: a shaped step
    /// (Figs. 3.3, 7.8, 7.14) or the extend/retract cycle of Ch. 5.
    Steps {
        /// Raw set-point before the first change [m].
        initial_m: f64,
        /// Set-point changes in time order.
        set_points: Vec<SetPoint>,
        /// Shaping filter; `None` passes the raw steps.
        shaping: Option<Shaping>,
    },
    /// Sinusoid around `center_m` whose frequency switches at `switch_s` without keeping the
    /// phase continuous (Figs. 7.9–7.11: f1 = 1/(4π) Hz, f2 = 3/(4π) Hz; Fig. 7.19).
    TwoSine {
        /// Center position [m].
        center_m: f64,
        /// Amplitude [m].
        amplitude_m: f64,
        /// Frequency before the switch [Hz].
        first_frequency_hz: f64,
        /// Frequency after the switch [Hz].
        second_frequency_hz: f64,
        /// Switch time [s].
        switch_s: f64,
    },
    /// Linear chirp from `start_hz` to `end_hz` over `sweep_s` (identification, Fig. 7.5).
    Sweep {
        /// Center position [m].
        center_m: f64,
        /// Amplitude [m].
        amplitude_m: f64,
        /// Start frequency [Hz].
        start_hz: f64,
        /// End frequency [Hz].
        end_hz: f64,
        /// Duration of the sweep [s].
        sweep_s: f64,
    },
    /// Segments one after another, each starting where the last ended (module doc): the drawn
    /// form of [`ReferenceSpec::RandomSegments`].
    Segments {
        /// Position at t = 0, where the first segment starts [m].
        initial_m: f64,
        /// The segments in time order.
        segments: Vec<Segment>,
    },
    /// A distribution of [`ReferenceSpec::Segments`], drawn per episode by
    /// [`RandomSegments::resolve`]; not a trajectory itself.
    RandomSegments(RandomSegments),
}

/// One piece of a [`ReferenceSpec::Segments`] reference; it starts at the position x₀ where the
/// previous one ended (the first at `initial_m`), τ is the time since its start.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Segment {
    /// Stay at x₀.
    Hold {
        /// Length [s].
        duration_s: f64,
    },
    /// Eq. 3.13 from rest at x₀ with the raw set-point at `target_m` for the whole segment (as
    /// [`ReferenceSpec::Steps`] with one set point at τ = 0); it may end before settling.
    Step {
        /// Length [s].
        duration_s: f64,
        /// The raw set-point [m].
        target_m: f64,
        /// The shaping filter.
        shaping: Shaping,
    },
    /// `x₀ + A·sin(2πf·τ)`, as one half of [`ReferenceSpec::TwoSine`].
    Sine {
        /// Length [s].
        duration_s: f64,
        /// Amplitude A [m].
        amplitude_m: f64,
        /// Frequency f [Hz].
        frequency_hz: f64,
    },
    /// Linear chirp around x₀ from `start_hz` to `end_hz` over the segment, as
    /// [`ReferenceSpec::Sweep`] with `sweep_s = duration_s`.
    Sweep {
        /// Length [s].
        duration_s: f64,
        /// Amplitude [m].
        amplitude_m: f64,
        /// Frequency at τ = 0 [Hz].
        start_hz: f64,
        /// Frequency at the end of the segment [Hz].
        end_hz: f64,
    },
}

impl Segment {
    /// Length of the segment [s].
    pub fn duration_s(&self) -> f64 {
        match *self {
            Segment::Hold { duration_s }
            | Segment::Step { duration_s, .. }
            | Segment::Sine { duration_s, .. }
            | Segment::Sweep { duration_s, .. } => duration_s,
        }
    }

    /// `periods + 1` samples at τ = j·`period_s`, starting at `start_m`.
    fn samples(&self, start_m: f64, period_s: f64, periods: usize) -> Vec<Reference> {
        let n = periods + 1;
        let time = |j: usize| j as f64 * period_s;
        match *self {
            Segment::Hold { .. } => vec![held(start_m); n],
            Segment::Step { target_m, shaping, .. } => shaped(shaping, start_m, |_| target_m, period_s, n),
            Segment::Sine {
                amplitude_m,
                frequency_hz,
                ..
            } => (0..n)
                .map(|j| sine(start_m, amplitude_m, frequency_hz, time(j)))
                .collect(),
            Segment::Sweep {
                duration_s,
                amplitude_m,
                start_hz,
                end_hz,
            } => (0..n)
                .map(|j| chirp(start_m, amplitude_m, start_hz, end_hz, duration_s, time(j)))
                .collect(),
        }
    }
}

/// The `random-segments` reference: ranges `[min, max]` that each segment's parameters are
/// drawn from uniformly (module doc for an example, [`RandomSegments::resolve`] for the draws).
/// Scenario files are checked to have finite ranges with min ≤ max, positions inside the
/// stroke, positive durations and natural frequencies, and non-negative frequencies and
/// amplitudes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomSegments {
    /// Every position of the trajectory stays in `[low, high]`; step targets are drawn from it
    /// [m].
    pub position_range_m: [f64; 2],
    /// Length of a segment before rounding to whole control periods [s].
    pub segment_duration_s: [f64; 2],
    /// Natural frequency ω_n of a shaped step (Eq. 3.13 with ξ = 1) [rad/s].
    pub step_natural_frequency_rad_per_s: [f64; 2],
    /// Frequency of a sine, and the start frequency of a sweep [Hz].
    pub sine_frequency_hz: [f64; 2],
    /// Amplitude of a sine or a sweep before it is cut to stay in range [m].
    pub sine_amplitude_m: [f64; 2],
    /// End frequency of a sweep [Hz].
    pub sweep_end_hz: [f64; 2],
}

/// What a sine or sweep keeps from the end of the range beyond its amplitude [m]: more than the
/// rounding of `x₀ + A·sin φ`, so no sample lands a bit outside.
const ROUNDING_MARGIN_M: f64 = 1e-12;

impl RandomSegments {
    /// Draws a [`ReferenceSpec::Segments`] for an episode of `periods` control periods of
    /// `period_s`, starting at `start_m` (the rod's initial position) moved into
    /// `position_range_m`; `unit` gives uniform numbers in [0, 1).
    ///
    /// Segments are drawn until they cover the episode, each from these numbers in this order:
    /// 1. the kind, ⌊4u⌋ = 0, 1, 2, 3 for a hold, step, sine, sweep;
    /// 2. the duration from `segment_duration_s`, rounded to whole periods (at least one; the
    ///    last segment is cut at the end of the episode);
    /// 3. for a step: the target from `position_range_m`, then ω_n from
    ///    `step_natural_frequency_rad_per_s` (ξ = 1); for a sine: the frequency from
    ///    `sine_frequency_hz`, then the amplitude; for a sweep: the start frequency from
    ///    `sine_frequency_hz`, the end frequency from `sweep_end_hz`, then the amplitude.
    ///
    /// A number maps to `[min, max]` as a scenario's `{ uniform = [min, max] }` does. Amplitudes
    /// are cut to the room between the segment's start and the nearer end of the range, so
    /// sines and sweeps stay inside; a shaped step (ξ = 1) moves monotonically towards its
    /// target, so it does too. The start of each segment is the end of the previous one as
    /// [`ReferenceTrajectory::generate`] samples it at `period_s`, so the range holds exactly
    /// at that period (at another one, segment boundaries move to the nearest sample).
    pub fn resolve(&self, start_m: f64, period_s: f64, periods: usize, unit: &mut dyn FnMut() -> f64) -> ReferenceSpec {
        let uniform = |[low, high]: [f64; 2], u: f64| Distribution::Uniform { low, high }.at(u);
        let [low, high] = self.position_range_m;
        let initial_m = start_m.max(low).min(high);
        let mut chain = Chain::new(initial_m, period_s);
        let mut segments = Vec::new();
        let mut covered = 0;
        while covered < periods {
            let kind = unit();
            let drawn = (uniform(self.segment_duration_s, unit()) / period_s).round();
            let length = (drawn as usize).clamp(1, periods - covered);
            let duration_s = length as f64 * period_s;
            let start = chain.start_m;
            let room = ((start - low).min(high - start) - ROUNDING_MARGIN_M).max(0.0);
            let segment = match ((kind * 4.0) as usize).min(3) {
                0 => Segment::Hold { duration_s },
                1 => Segment::Step {
                    duration_s,
                    target_m: uniform(self.position_range_m, unit()),
                    shaping: Shaping {
                        natural_frequency_rad_per_s: uniform(self.step_natural_frequency_rad_per_s, unit()),
                        damping_ratio: 1.0,
                    },
                },
                2 => {
                    let frequency_hz = uniform(self.sine_frequency_hz, unit());
                    Segment::Sine {
                        duration_s,
                        amplitude_m: uniform(self.sine_amplitude_m, unit()).min(room),
                        frequency_hz,
                    }
                }
                _ => {
                    let start_hz = uniform(self.sine_frequency_hz, unit());
                    let end_hz = uniform(self.sweep_end_hz, unit());
                    Segment::Sweep {
                        duration_s,
                        amplitude_m: uniform(self.sine_amplitude_m, unit()).min(room),
                        start_hz,
                        end_hz,
                    }
                }
            };
            chain.place(&segment, periods);
            segments.push(segment);
            covered += length;
        }
        ReferenceSpec::Segments { initial_m, segments }
    }
}

/// Lays [`Segment`]s on the sample grid one after another (module doc): where the next one
/// starts, in sample index and position. [`ReferenceTrajectory::generate`] and
/// [`RandomSegments::resolve`] both walk a chain with it, so the draw sees the start positions
/// the trajectory will have.
struct Chain {
    period_s: f64,
    /// End time of the segments placed so far [s].
    end_s: f64,
    /// Sample index where the next segment starts.
    first: usize,
    /// Position where the next segment starts [m].
    start_m: f64,
}

impl Chain {
    fn new(start_m: f64, period_s: f64) -> Self {
        Self {
            period_s,
            end_s: 0.0,
            first: 0,
            start_m,
        }
    }

    /// The samples of `segment` from its first to its last (the next one's first), with the
    /// last at most `last_index`; the chain moves on to the end of `segment`.
    fn place(&mut self, segment: &Segment, last_index: usize) -> Vec<Reference> {
        self.end_s += segment.duration_s();
        // `as` takes a NaN or negative end to 0: the segment then adds no period.
        let last = ((self.end_s / self.period_s).round() as usize).clamp(self.first, last_index.max(self.first));
        let samples = segment.samples(self.start_m, self.period_s, last - self.first);
        self.first = last;
        self.start_m = samples[samples.len() - 1].position_m;
        samples
    }
}

/// Samples of a reference at the control rate: sample k is the reference at t = k·dt.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReferenceTrajectory {
    samples: Vec<Reference>,
}

impl ReferenceTrajectory {
    /// Samples `spec` at `period_s` for `count` periods (plus one, for t = count·dt).
    ///
    /// A [`ReferenceSpec::RandomSegments`] is a distribution, not a trajectory
    /// ([`crate::scenario::Scenario::sample`] draws it, so no episode holds one): given one,
    /// this holds the middle of its range; [`ReferenceTrajectory::try_generate`] refuses it.
    pub fn generate(spec: &ReferenceSpec, period_s: f64, count: usize) -> Self {
        let samples = samples_of(spec, period_s, count).unwrap_or_else(|random| {
            let [low, high] = random.position_range_m;
            vec![held(0.5 * (low + high)); count + 1]
        });
        Self { samples }
    }

    /// [`ReferenceTrajectory::generate`], or an error naming `reference.kind` for a
    /// [`ReferenceSpec::RandomSegments`], which must be drawn first ([`RandomSegments::resolve`]).
    pub fn try_generate(spec: &ReferenceSpec, period_s: f64, count: usize) -> Result<Self> {
        match samples_of(spec, period_s, count) {
            Ok(samples) => Ok(Self { samples }),
            Err(_) => Err(EnvError::InvalidValue {
                origin: "reference".to_owned(),
                field: "reference.kind".to_owned(),
                value: "\"random-segments\"".to_owned(),
                reason: "a distribution of references, not a trajectory: draw it with Scenario::sample \
                         (or RandomSegments::resolve) first"
                    .to_owned(),
            }),
        }
    }

    /// The reference at control period `k` (the last sample past the end).
    pub fn at(&self, k: usize) -> Reference {
        self.samples[k.min(self.samples.len() - 1)]
    }

    /// All samples.
    pub fn samples(&self) -> &[Reference] {
        &self.samples
    }
}

/// The `count + 1` samples of `spec` at `period_s`, or the distribution it is instead of a
/// trajectory.
fn samples_of(
    spec: &ReferenceSpec,
    period_s: f64,
    count: usize,
) -> std::result::Result<Vec<Reference>, &RandomSegments> {
    let n = count + 1;
    let time = |k: usize| k as f64 * period_s;
    let samples = match spec {
        ReferenceSpec::Hold { position_m } => vec![held(*position_m); n],
        ReferenceSpec::Steps {
            initial_m,
            set_points,
            shaping,
        } => {
            let raw = |t: f64| {
                set_points
                    .iter()
                    .take_while(|s| s.time_s <= t)
                    .last()
                    .map_or(*initial_m, |s| s.position_m)
            };
            match shaping {
                None => (0..n).map(|k| held(raw(time(k)))).collect(),
                Some(shaping) => shaped(*shaping, *initial_m, raw, period_s, n),
            }
        }
        ReferenceSpec::TwoSine {
            center_m,
            amplitude_m,
            first_frequency_hz,
            second_frequency_hz,
            switch_s,
        } => (0..n)
            .map(|k| {
                let t = time(k);
                let f = if t < *switch_s {
                    *first_frequency_hz
                } else {
                    *second_frequency_hz
                };
                sine(*center_m, *amplitude_m, f, t)
            })
            .collect(),
        ReferenceSpec::Sweep {
            center_m,
            amplitude_m,
            start_hz,
            end_hz,
            sweep_s,
        } => (0..n)
            .map(|k| chirp(*center_m, *amplitude_m, *start_hz, *end_hz, *sweep_s, time(k)))
            .collect(),
        ReferenceSpec::Segments { initial_m, segments } => {
            let mut chain = Chain::new(*initial_m, period_s);
            let mut samples = Vec::with_capacity(n);
            for segment in segments {
                if chain.first >= count {
                    break;
                }
                let placed = chain.place(segment, count);
                // The last is the next segment's first, or the hold after the last segment.
                samples.extend_from_slice(&placed[..placed.len() - 1]);
            }
            samples.resize(n, held(chain.start_m));
            samples
        }
        ReferenceSpec::RandomSegments(random) => return Err(random),
    };
    Ok(samples)
}

/// At rest at `position_m`.
fn held(position_m: f64) -> Reference {
    Reference {
        position_m,
        ..Reference::default()
    }
}

/// `center + A·sin(2πf·t)` and its derivatives.
fn sine(center_m: f64, amplitude_m: f64, frequency_hz: f64, t: f64) -> Reference {
    let w = std::f64::consts::TAU * frequency_hz;
    Reference {
        position_m: center_m + amplitude_m * (w * t).sin(),
        velocity_m_per_s: amplitude_m * w * (w * t).cos(),
        acceleration_m_per_s2: -amplitude_m * w * w * (w * t).sin(),
    }
}

/// Linear chirp `center + A·sin φ(t)` from `start_hz` to `end_hz` over `sweep_s`; after
/// `sweep_s` it repeats its last sample (velocity included).
fn chirp(center_m: f64, amplitude_m: f64, start_hz: f64, end_hz: f64, sweep_s: f64, t: f64) -> Reference {
    let t = t.min(sweep_s);
    let rate = (end_hz - start_hz) / sweep_s;
    // phase φ(t) = 2π(f0·t + rate·t²/2); ẋ and ẍ from its derivatives.
    let phase = std::f64::consts::TAU * (start_hz * t + 0.5 * rate * t * t);
    let w = std::f64::consts::TAU * (start_hz + rate * t);
    let dw = std::f64::consts::TAU * rate;
    Reference {
        position_m: center_m + amplitude_m * phase.sin(),
        velocity_m_per_s: amplitude_m * w * phase.cos(),
        acceleration_m_per_s2: amplitude_m * (dw * phase.cos() - w * w * phase.sin()),
    }
}

/// Integrates the shaping filter (Eq. 3.13) driven by the raw set-point `raw(t)`.
///
/// Expanded, the filter is `x''' = ω³(x̃ − x) − (2ξ+1)ω·x'' − (2ξ+1)ω²·x'`; it is integrated by
/// RK4 with the raw input held over each of ten sub-intervals of the control period.
fn shaped(shaping: Shaping, initial_m: f64, raw: impl Fn(f64) -> f64, period_s: f64, n: usize) -> Vec<Reference> {
    const SUBSTEPS: usize = 10;
    let w = shaping.natural_frequency_rad_per_s;
    let c2 = (2.0 * shaping.damping_ratio + 1.0) * w;
    let c1 = (2.0 * shaping.damping_ratio + 1.0) * w * w;
    let c0 = w * w * w;
    let deriv = |s: [f64; 3], u: f64| [s[1], s[2], c0 * (u - s[0]) - c1 * s[1] - c2 * s[2]];
    let h = period_s / SUBSTEPS as f64;
    let mut state = [initial_m, 0.0, 0.0];
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        out.push(Reference {
            position_m: state[0],
            velocity_m_per_s: state[1],
            acceleration_m_per_s2: state[2],
        });
        for j in 0..SUBSTEPS {
            let u = raw(k as f64 * period_s + j as f64 * h);
            let add = |s: [f64; 3], d: [f64; 3], f: f64| [s[0] + f * d[0], s[1] + f * d[1], s[2] + f * d[2]];
            let k1 = deriv(state, u);
            let k2 = deriv(add(state, k1, h / 2.0), u);
            let k3 = deriv(add(state, k2, h / 2.0), u);
            let k4 = deriv(add(state, k3, h), u);
            for i in 0..3 {
                state[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shaped_step_settles_without_jump_in_position_or_velocity() {
        let spec = ReferenceSpec::Steps {
            initial_m: 0.1,
            set_points: vec![SetPoint {
                time_s: 1.0,
                position_m: 0.3,
            }],
            shaping: Some(Shaping {
                natural_frequency_rad_per_s: 4.0,
                damping_ratio: 1.0,
            }),
        };
        let traj = ReferenceTrajectory::generate(&spec, 0.02, 500);
        let s = traj.samples();
        assert_eq!(s[0].position_m, 0.1);
        assert_eq!(s[50].position_m, 0.1, "nothing moves before the step");
        assert!(
            (s[500].position_m - 0.3).abs() < 1e-4,
            "settles at the set-point: {}",
            s[500].position_m
        );
        let max_jump = s
            .windows(2)
            .map(|w| (w[1].position_m - w[0].position_m).abs())
            .fold(0.0, f64::max);
        assert!(max_jump < 0.2 * 0.02 * 4.0, "no position jump: {max_jump}");
        // Velocity is the derivative of position (finite difference, second order).
        for k in 60..400 {
            let fd = (s[k + 1].position_m - s[k - 1].position_m) / 0.04;
            assert!(
                (fd - s[k].velocity_m_per_s).abs() < 2e-3,
                "k={k}: {fd} vs {}",
                s[k].velocity_m_per_s
            );
        }
    }

    #[test]
    fn a_chain_holds_after_its_last_segment_and_survives_bad_durations() {
        let step = Segment::Step {
            duration_s: 1.0,
            target_m: 0.3,
            shaping: Shaping {
                natural_frequency_rad_per_s: 8.0,
                damping_ratio: 1.0,
            },
        };
        let spec = ReferenceSpec::Segments {
            initial_m: 0.2,
            segments: vec![step],
        };
        let s = ReferenceTrajectory::generate(&spec, 0.02, 100).samples().to_vec();
        assert_eq!(s.len(), 101);
        assert!(
            s[50].position_m > 0.29 && s[49].velocity_m_per_s > 0.0,
            "moving until 1 s"
        );
        assert!(s[50..].iter().all(|r| *r == held(s[50].position_m)), "then held");
        // Durations no file can give: samples for every period, none of them NaN, no panic.
        for duration_s in [f64::NAN, -1.0, 0.0, 1e300] {
            let spec = ReferenceSpec::Segments {
                initial_m: 0.2,
                segments: vec![Segment::Hold { duration_s }, step],
            };
            let traj = ReferenceTrajectory::generate(&spec, 0.02, 100);
            assert_eq!(traj.samples().len(), 101);
            assert!(traj.samples().iter().all(|r| r.position_m.is_finite()), "{duration_s}");
        }
    }

    #[test]
    fn two_sine_switches_frequency() {
        let spec = ReferenceSpec::TwoSine {
            center_m: 0.25,
            amplitude_m: 0.1,
            first_frequency_hz: 1.0 / (4.0 * std::f64::consts::PI),
            second_frequency_hz: 3.0 / (4.0 * std::f64::consts::PI),
            switch_s: 20.0,
        };
        let traj = ReferenceTrajectory::generate(&spec, 0.02, 2000);
        let peak_velocity =
            |range: std::ops::Range<usize>| range.map(|k| traj.at(k).velocity_m_per_s.abs()).fold(0.0, f64::max);
        // ẋ amplitude = A·2πf: 0.05 m/s before, 0.15 m/s after.
        assert!((peak_velocity(0..1000) - 0.05).abs() < 1e-3);
        assert!((peak_velocity(1000..2000) - 0.15).abs() < 1e-3);
    }
}
