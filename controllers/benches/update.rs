//! One `Controller::update` per controller (DESIGN §8 targets: PD < 0.1 µs,
//! adaptive < 2 µs, policy MLP 2×64 < 2 µs).
//!
//! Run: `cargo bench -p valveless-controllers --bench update` (only the policies:
//! `… -- policy`; only the estimators: `… -- rls`). The controllers see a slowly moving
//! measurement and reference, so estimators and filters do real work; the policies are 2×64
//! networks of random weights (written to a temporary export), with the default observation (14
//! entries) and normalization. The `rls` group times one estimator update (N = 3, each form and
//! rotation) and one update of the hybrid's identifier whose period changes on every call, so
//! that each call discretizes its filter again (the matrix exponential).

#[path = "../tests/common/export.rs"]
mod export;

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use valveless_controllers::hybrid::{FilteredRegressorIdentifier, ModelEstimate, ModelOrder};
use valveless_controllers::rls::{Estimator, Rls, RlsConfig, RlsForm, Rotation};
use valveless_controllers::{Measurement, Reference, make};
use valveless_env::config;
use valveless_env::observation::ObservationLayout;

fn update(c: &mut Criterion) {
    let prior = config::preset("testbed").unwrap();
    // Inputs precomputed, so the timing is the update alone.
    let inputs: Vec<(Measurement, Reference)> = (0..1000u64)
        .map(|k| {
            let t = k as f64 * 0.02;
            let measurement = Measurement {
                time_s: t,
                position_m: 0.25 + 0.1 * (0.5 * t).sin() + 1e-5 * ((k % 7) as f64),
                pressure_a_pa: 2.0e6 + 1e4 * (3.0 * t).sin(),
                pressure_b_pa: 1.03e6,
                shaft_speed_rpm: 1000.0,
            };
            let reference = Reference {
                position_m: 0.25 + 0.1 * (0.5 * t + 0.1).sin(),
                velocity_m_per_s: 0.05 * (0.5 * t + 0.1).cos(),
                acceleration_m_per_s2: -0.025 * (0.5 * t + 0.1).sin(),
            };
            (measurement, reference)
        })
        .collect();
    // The reference ahead of each input, for controllers that preview it.
    let previews: Vec<Reference> = inputs.iter().chain(&inputs).map(|(_, r)| *r).collect();
    let mut group = c.benchmark_group("update");
    for spec in ["p", "pd", "sp", "adaptive", "hybrid", "vl", "adaptive+vl"] {
        let mut controller = make(spec, &prior, &serde_json::Value::Null).unwrap();
        let mut k = 0u64;
        group.bench_function(spec, |b| {
            b.iter(|| {
                k += 1;
                let (measurement, reference) = &inputs[(k % 1000) as usize];
                black_box(controller.update(black_box(measurement), black_box(reference), 0.02))
            })
        });
    }
    // The layout-2 network, then the delay-augmented layout of the committed policies (10
    // commands, 4 position changes) alone and as a residual on hybrid+vl (the base's update
    // included).
    let history = ObservationLayout {
        command_history: 10,
        position_history: 4,
        ..Default::default()
    };
    let based = ObservationLayout {
        base_command: true,
        ..history
    };
    for (name, layout, activation, base) in [
        ("policy-2x64-relu", ObservationLayout::default(), "relu", None),
        ("policy-2x64-tanh", ObservationLayout::default(), "tanh", None),
        ("policy-2x64-history", history, "tanh", None),
        ("policy-2x64-residual", based, "relu", Some("hybrid+vl")),
    ] {
        let dir = export::TempDir::new("bench");
        let mut export = export::Export::random(layout, &[64, 64], activation, 1);
        if let Some(base) = base {
            export.base = Some(base);
            export.pump_action = "correction";
            export.correction_limit_ma = Some(300.0);
        }
        export.write(dir.path());
        let spec = format!("policy:{}", dir.str());
        let mut controller = make(&spec, &prior, &serde_json::Value::Null).unwrap();
        let mut k = 0u64;
        group.bench_function(name, |b| {
            b.iter(|| {
                k += 1;
                let (measurement, reference) = &inputs[(k % 1000) as usize];
                let preview = &previews[(k % 1000) as usize..][..controller.preview_periods()];
                black_box(controller.update_with_preview(
                    black_box(measurement),
                    black_box(reference),
                    black_box(preview),
                    0.02,
                ))
            })
        });
    }
    group.finish();
}

fn rls(c: &mut Criterion) {
    // Model 7.11 under a ±1 square wave with a little noise, so every update does real work.
    let samples: Vec<([f64; 3], f64)> = {
        let (mut y1, mut y2, mut u1) = (0.0, 0.0, 0.0);
        (0..1000u64)
            .map(|n| {
                let y = 1.6 * y1 - 0.62 * y2 + 0.05 * u1 + 1e-4 * ((n % 7) as f64 - 3.0);
                let sample = ([-y1, -y2, u1], y);
                (y2, y1, u1) = (y1, y, if (n / 10) % 2 == 0 { 1.0 } else { -1.0 });
                sample
            })
            .collect()
    };
    let mut group = c.benchmark_group("rls");
    for (name, form, rotation) in [
        ("square-root-givens", RlsForm::SquareRoot, Rotation::Givens),
        ("square-root-householder", RlsForm::SquareRoot, Rotation::Householder),
        ("standard", RlsForm::Standard, Rotation::Givens),
    ] {
        let config = RlsConfig {
            form,
            rotation,
            ..RlsConfig::default()
        };
        let mut rls = Rls::<3>::from_config(&config, [0.0; 3]).unwrap();
        let mut k = 0usize;
        group.bench_function(name, |b| {
            b.iter(|| {
                k += 1;
                let (phi, y) = &samples[k % 1000];
                black_box(rls.update(black_box(phi), black_box(*y)))
            })
        });
    }
    let prior = config::preset("testbed").unwrap();
    for (name, order) in [
        ("discretize-n2", ModelOrder::Second),
        ("discretize-n3", ModelOrder::Third),
    ] {
        let nominal = ModelEstimate::nominal(&prior, order).unwrap();
        let mut id = FilteredRegressorIdentifier::new(order, 10.0, &RlsConfig::default(), &nominal).unwrap();
        id.update(0.25, 0.0, 0.02);
        let mut k = 0u64;
        group.bench_function(name, |b| {
            b.iter(|| {
                k += 1;
                // A new period on every call: the filter is discretized again.
                let dt = if k % 2 == 0 { 0.02 } else { 0.021 };
                black_box(id.update(black_box(0.25 + 1e-5 * (k % 7) as f64), black_box(0.01), dt))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, update, rls);
criterion_main!(benches);
