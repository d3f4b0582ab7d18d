//! The `random-segments` reference: a training distribution of holds, shaped steps, sines and
//! sweeps. Each episode draws a chain of segments that stays in its range, is continuous in
//! position, has the velocity its position implies, and is reproducible from the seed without
//! changing any other draw of the episode.

use valveless_env::reference::{ReferenceSpec, ReferenceTrajectory, Segment};
use valveless_env::scenario::{Episode, Scenario};

const ORIGIN: &str = "training.toml";

/// Range of the test scenario's positions [m].
const RANGE_M: [f64; 2] = [0.1, 0.4];

const TRAINING: &str = r#"
name = "training"
description = "random segments"
thesis = "none: a training distribution"
preset = "testbed"
control_rate_hz = 50.0
duration_s = 60.0
initial_position_m = { uniform = [0.05, 0.45] }
[reference]
kind = "random-segments"
position_range_m = [0.1, 0.4]
segment_duration_s = [1.0, 6.0]
step_natural_frequency_rad_per_s = [2.0, 8.0]
sine_frequency_hz = [0.05, 0.4]
sine_amplitude_m = [0.02, 0.1]
sweep_end_hz = [0.2, 1.0]
"#;

fn training() -> Scenario {
    Scenario::from_toml_str(TRAINING, ORIGIN).unwrap()
}

fn segments(e: &Episode) -> (f64, &[Segment]) {
    match &e.reference {
        ReferenceSpec::Segments { initial_m, segments } => (*initial_m, segments),
        other => panic!("seed {}: not drawn: {other:?}", e.seed),
    }
}

fn trajectory(e: &Episode) -> ReferenceTrajectory {
    ReferenceTrajectory::try_generate(&e.reference, e.control_period_s(), e.period_count()).unwrap()
}

/// Sample index where each segment starts, and the end of the last.
fn boundaries(e: &Episode) -> Vec<usize> {
    let mut end_s = 0.0;
    let mut at = vec![0];
    for s in segments(e).1 {
        end_s += s.duration_s();
        at.push((end_s / e.control_period_s()).round() as usize);
    }
    at
}

fn kind(s: &Segment) -> usize {
    match s {
        Segment::Hold { .. } => 0,
        Segment::Step { .. } => 1,
        Segment::Sine { .. } => 2,
        Segment::Sweep { .. } => 3,
    }
}

#[test]
fn every_sample_stays_in_the_range_and_the_segments_cover_the_episode() {
    let s = training();
    let [low, high] = RANGE_M;
    for seed in 0..60 {
        let e = s.sample(seed).unwrap();
        let (initial_m, chain) = segments(&e);
        assert_eq!(initial_m, e.initial_position_m.clamp(low, high), "seed {seed}");
        let at = boundaries(&e);
        assert_eq!(
            at[at.len() - 1],
            e.period_count(),
            "seed {seed}: the segments end with the episode"
        );
        assert!(
            at.windows(2).all(|w| w[1] > w[0]),
            "seed {seed}: every segment lasts a period"
        );
        for (k, segment) in chain[..chain.len() - 1].iter().enumerate() {
            let d = segment.duration_s();
            assert!(
                (1.0 - 0.01..=6.0 + 0.01).contains(&d),
                "seed {seed}, segment {k}: {d} s"
            );
        }
        for (k, r) in trajectory(&e).samples().iter().enumerate() {
            assert!(
                (low..=high).contains(&r.position_m),
                "seed {seed}, sample {k}: {} m outside [{low}, {high}]",
                r.position_m
            );
        }
    }
}

#[test]
fn each_segment_starts_where_the_last_ended() {
    let s = training();
    let dt = 0.02;
    for seed in 0..30 {
        let e = s.sample(seed).unwrap();
        let samples = trajectory(&e).samples().to_vec();
        let at = boundaries(&e);
        for (j, segment) in segments(&e).1.iter().enumerate() {
            // The segment alone, started at the sample where it begins, is that stretch of the chain.
            let (first, last) = (at[j], at[j + 1]);
            let alone = ReferenceSpec::Segments {
                initial_m: samples[first].position_m,
                segments: vec![*segment],
            };
            let alone = ReferenceTrajectory::try_generate(&alone, dt, last - first).unwrap();
            let alone = alone.samples();
            assert!(
                alone[..alone.len() - 1] == samples[first..last],
                "seed {seed}, segment {j}"
            );
            // Its end is the next one's start (velocity and acceleration may jump there).
            assert_eq!(
                alone[alone.len() - 1].position_m,
                samples[last].position_m,
                "seed {seed}, segment {j}"
            );
        }
        // No jump: each sample is where the motion of the one before leads, to the Taylor
        // remainder x'''·dt³/6 ≤ ω_n³Δ·dt³/6 = 0.2 mm of the fastest step here.
        for k in 1..samples.len() {
            let (a, b) = (samples[k - 1], samples[k]);
            let predicted = a.position_m + a.velocity_m_per_s * dt + 0.5 * a.acceleration_m_per_s2 * dt * dt;
            assert!(
                (b.position_m - predicted).abs() < 3e-4,
                "seed {seed}, sample {k}: {} m, {predicted} m from the sample before",
                b.position_m
            );
        }
    }
}

#[test]
fn velocity_and_acceleration_are_the_derivatives_inside_segments() {
    let s = training();
    let dt = 0.02;
    // Fourth-order central difference of f at k, from samples k − 2 … k + 2 of one segment. Its
    // error dt⁴/30·f⁽⁵⁾ is largest just after a shaped step starts (x⁽⁵⁾ = 6ω_n⁵Δ, x⁽⁶⁾ =
    // −10ω_n⁶Δ): at most 0.3 mm/s and 4 mm/s² here, against velocities of dm/s; a second-order
    // difference would err by ω_n³Δ·dt²/6, up to 1 cm/s.
    let derivative =
        |f: &dyn Fn(usize) -> f64, k: usize| (f(k - 2) - 8.0 * f(k - 1) + 8.0 * f(k + 1) - f(k + 2)) / (12.0 * dt);
    for seed in 0..30 {
        let e = s.sample(seed).unwrap();
        let x = trajectory(&e).samples().to_vec();
        let at = boundaries(&e);
        for (j, segment) in segments(&e).1.iter().enumerate() {
            // Velocity and acceleration of the boundary sample are the next segment's.
            for k in at[j] + 2..at[j + 1].saturating_sub(2) {
                let fd_v = derivative(&|i| x[i].position_m, k);
                let fd_a = derivative(&|i| x[i].velocity_m_per_s, k);
                assert!(
                    (fd_v - x[k].velocity_m_per_s).abs() < 5e-4,
                    "seed {seed}, {segment:?}, sample {k}: {fd_v} vs {} m/s",
                    x[k].velocity_m_per_s
                );
                assert!(
                    (fd_a - x[k].acceleration_m_per_s2).abs() < 5e-3,
                    "seed {seed}, {segment:?}, sample {k}: {fd_a} vs {} m/s²",
                    x[k].acceleration_m_per_s2
                );
            }
        }
    }
}

#[test]
fn all_segment_kinds_occur_with_their_parameters_in_range() {
    let s = training();
    let mut count = [0usize; 4];
    for seed in 0..40 {
        for segment in segments(&s.sample(seed).unwrap()).1 {
            count[kind(segment)] += 1;
            match *segment {
                Segment::Hold { .. } => {}
                Segment::Step { target_m, shaping, .. } => {
                    assert!((0.1..=0.4).contains(&target_m));
                    assert!((2.0..=8.0).contains(&shaping.natural_frequency_rad_per_s));
                    assert_eq!(shaping.damping_ratio, 1.0, "critically damped, as Steps");
                }
                Segment::Sine {
                    amplitude_m,
                    frequency_hz,
                    ..
                } => {
                    assert!((0.0..=0.1).contains(&amplitude_m), "cut, never grown");
                    assert!((0.05..=0.4).contains(&frequency_hz));
                }
                Segment::Sweep {
                    amplitude_m,
                    start_hz,
                    end_hz,
                    ..
                } => {
                    assert!((0.0..=0.1).contains(&amplitude_m));
                    assert!((0.05..=0.4).contains(&start_hz) && (0.2..=1.0).contains(&end_hz));
                }
            }
        }
    }
    let total: usize = count.iter().sum();
    assert!(
        count.iter().all(|&c| 4 * c > total / 2),
        "each kind about a quarter of the {total} segments: {count:?}"
    );
}

#[test]
fn the_seed_fixes_the_reference_and_another_seed_changes_it() {
    let s = training();
    let a = s.sample(42).unwrap();
    assert_eq!(a, s.sample(42).unwrap());
    assert_eq!(a, training().sample(42).unwrap(), "a fresh parse too");
    assert_eq!(trajectory(&a), trajectory(&s.sample(42).unwrap()));
    for other in [0, 1, 43, u64::MAX] {
        assert_ne!(a.reference, s.sample(other).unwrap().reference, "seed {other}");
    }
    // The drawn reference is data: it survives a round trip through a file.
    let text = toml::to_string(&a.reference).unwrap();
    assert_eq!(toml::from_str::<ReferenceSpec>(&text).unwrap(), a.reference, "{text}");
}

#[test]
fn the_reference_draws_leave_the_other_draws_alone() {
    // The reference has a stream of its own: the same scenario with a fixed reference draws the
    // same initial position, parameters and noise seed.
    let head = &TRAINING[..TRAINING.find("[reference]").unwrap()];
    let fixed = format!("{head}[reference]\nkind = \"hold\"\nposition_m = 0.2\n");
    let fixed = Scenario::from_toml_str(&fixed, ORIGIN).unwrap();
    let random = training();
    for seed in [0, 7, 42] {
        let (a, b) = (random.sample(seed).unwrap(), fixed.sample(seed).unwrap());
        assert_eq!(
            (a.initial_position_m, a.params, a.noise_seed),
            (b.initial_position_m, b.params, b.noise_seed),
            "seed {seed}"
        );
        assert_ne!(a.reference, b.reference);
    }
}

#[test]
fn the_reference_stream_is_pinned() {
    // Seed 42 starts with a sine (amplitude cut by the range: the rod starts at 0.1033 m) and a
    // hold: plain arithmetic on the stream of the scenario module doc (jumped by ⌊2¹²⁸/φ⌋), so
    // these bits change only with the stream, the draw order of `RandomSegments::resolve` or the
    // mapping. Regenerate by printing `training().sample(42)?.reference` and review why they
    // moved; other seeds differ (`the_seed_fixes_the_reference_and_another_seed_changes_it`).
    let e = training().sample(42).unwrap();
    let (initial_m, chain) = segments(&e);
    assert_eq!(initial_m, e.initial_position_m);
    let [
        Segment::Sine {
            duration_s,
            amplitude_m,
            frequency_hz,
        },
        Segment::Hold { duration_s: hold_s },
        ..,
    ] = chain[..]
    else {
        panic!("{chain:?}")
    };
    assert_eq!(duration_s, 115.0 * e.control_period_s(), "whole periods");
    assert!((amplitude_m - (initial_m - 0.1)).abs() < 2e-12, "{amplitude_m}");
    assert_eq!(
        [amplitude_m.to_bits(), frequency_hz.to_bits(), hold_s.to_bits()],
        [4569807938720152685, 4599841310072864613, 4613757674255978332],
    );
}

#[test]
fn random_segments_is_drawn_never_sampled() {
    let random = training().reference;
    let err = ReferenceTrajectory::try_generate(&random, 0.02, 100)
        .unwrap_err()
        .to_string();
    assert!(err.contains("`reference.kind` = \"random-segments\""), "{err}");
    assert!(err.contains("Scenario::sample"), "{err}");
    // The infallible form does not panic; it holds the middle of the range.
    let held = ReferenceTrajectory::generate(&random, 0.02, 100);
    assert!(
        held.samples()
            .iter()
            .all(|r| r.position_m == 0.25 && r.velocity_m_per_s == 0.0)
    );
    // An episode cannot carry the distribution in from a file either.
    let mut json: serde_json::Value = serde_json::to_value(training().sample(1).unwrap()).unwrap();
    json["reference"] = serde_json::to_value(&random).unwrap();
    let err = serde_json::from_value::<Episode>(json).unwrap_err().to_string();
    assert!(err.contains("random-segments"), "{err}");
}

#[test]
fn bad_ranges_name_the_file_the_field_and_the_value() {
    let with = |from: &str, to: &str| {
        assert!(TRAINING.contains(from), "{from}");
        TRAINING.replace(from, to)
    };
    let cases = [
        (
            with("segment_duration_s = [1.0, 6.0]", "segment_duration_s = [6.0, 1.0]"),
            vec!["`reference.segment_duration_s` = [6, 1]", "min > max"],
        ),
        (
            with("position_range_m = [0.1, 0.4]", "position_range_m = [0.1, 0.6]"),
            vec!["`reference.position_range_m[1]` = 0.6", "[0, 0.508] m"],
        ),
        (
            with("position_range_m = [0.1, 0.4]", "position_range_m = [-0.1, 0.4]"),
            vec!["`reference.position_range_m[0]` = -0.1", "stroke"],
        ),
        (
            with("segment_duration_s = [1.0, 6.0]", "segment_duration_s = [0.0, 6.0]"),
            vec!["`reference.segment_duration_s[0]` = 0", "> 0"],
        ),
        (
            with(
                "step_natural_frequency_rad_per_s = [2.0, 8.0]",
                "step_natural_frequency_rad_per_s = [-2.0, 8.0]",
            ),
            vec!["`reference.step_natural_frequency_rad_per_s[0]` = -2", "> 0"],
        ),
        (
            with("sine_amplitude_m = [0.02, 0.1]", "sine_amplitude_m = [-0.02, 0.1]"),
            vec!["`reference.sine_amplitude_m[0]` = -0.02", "≥ 0"],
        ),
        (
            with("sweep_end_hz = [0.2, 1.0]", "sweep_end_hz = [0.2, inf]"),
            vec!["`reference.sweep_end_hz[1]` = inf", "finite"],
        ),
        (
            with("sine_frequency_hz = [0.05, 0.4]", "sine_frequency_hz = [0.05]"),
            vec!["`reference.sine_frequency_hz` = [0.05]", "[min, max]"],
        ),
        (
            with("sine_frequency_hz = [0.05, 0.4]", "sine_frequency_hz = 0.1"),
            vec!["`reference.sine_frequency_hz` = 0.1", "expected an array [min, max]"],
        ),
        (
            with(
                "sine_frequency_hz = [0.05, 0.4]",
                "sine_frequency_hz = [0.05, \"fast\"]",
            ),
            vec!["`reference.sine_frequency_hz[1]`", "a number"],
        ),
        (
            with("sweep_end_hz = [0.2, 1.0]\n", ""),
            vec!["missing field `reference.sweep_end_hz`"],
        ),
        (
            with("sweep_end_hz", "sweep_stop_hz"),
            vec![
                "unknown field `reference.sweep_stop_hz`",
                "did you mean `sweep_end_hz`?",
            ],
        ),
        (
            with("kind = \"random-segments\"", "kind = \"random-segment\""),
            vec![
                "`reference.kind` = \"random-segment\"",
                "did you mean `random-segments`?",
            ],
        ),
        (
            // A chain written out (`segments`) has none of the distribution's ranges.
            with("kind = \"random-segments\"", "kind = \"segments\""),
            vec!["unknown field `reference.position_range_m`"],
        ),
    ];
    for (text, parts) in cases {
        let msg = Scenario::from_toml_str(&text, ORIGIN).expect_err(&text).to_string();
        for part in std::iter::once(&ORIGIN).chain(&parts) {
            assert!(msg.contains(part), "`{part}` not in: {msg}");
        }
    }
}
