//! Reference trajectories x_d, ẋ_d, ẍ_d for the rod position.
//!
//! A [`ReferenceSpec`] is data (scenario files); [`ReferenceTrajectory::generate`] turns it into
//! samples at the control rate once per episode, so the step reads a precomputed slice (and an
//! RL observation can carry a preview) without allocating.
//!
//! Step-like references are smoothed by the trajectory-shaping filter of Eq. 3.13,
//! `x_d(s) = ω_n³ / ((s + ω_n)(s² + 2ξω_n s + ω_n²)) · x̃_d(s)`, which gives continuous
//! velocity and acceleration ("smooth acceleration to prevent pressure jerks", §3.3).

use serde::{Deserialize, Serialize};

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
}

/// Samples of a reference at the control rate: sample k is the reference at t = k·dt.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReferenceTrajectory {
    samples: Vec<Reference>,
}

impl ReferenceTrajectory {
    /// Samples `spec` at `period_s` for `count` periods (plus one, for t = count·dt).
    pub fn generate(spec: &ReferenceSpec, period_s: f64, count: usize) -> Self {
        let n = count + 1;
        let time = |k: usize| k as f64 * period_s;
        let samples = match spec {
            ReferenceSpec::Hold { position_m } => vec![
                Reference {
                    position_m: *position_m,
                    ..Reference::default()
                };
                n
            ],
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
                    None => (0..n)
                        .map(|k| Reference {
                            position_m: raw(time(k)),
                            ..Reference::default()
                        })
                        .collect(),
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
                    let w = std::f64::consts::TAU * f;
                    Reference {
                        position_m: center_m + amplitude_m * (w * t).sin(),
                        velocity_m_per_s: amplitude_m * w * (w * t).cos(),
                        acceleration_m_per_s2: -amplitude_m * w * w * (w * t).sin(),
                    }
                })
                .collect(),
            ReferenceSpec::Sweep {
                center_m,
                amplitude_m,
                start_hz,
                end_hz,
                sweep_s,
            } => (0..n)
                .map(|k| {
                    let t = time(k).min(*sweep_s);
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
                })
                .collect(),
        };
        Self { samples }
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
