//! One `Controller::update` per controller (DESIGN §8 targets: PD < 0.1 µs,
//! adaptive < 2 µs, policy MLP 2×64 < 2 µs).
//!
//! Run: `cargo bench -p valveless-controllers --bench update` (only the policies:
//! `… -- policy`). The controllers see a slowly moving measurement and reference, so estimators
//! and filters do real work; the policies are 2×64 networks of random weights (written to a
//! temporary export), with the default observation (14 entries) and normalization.

#[path = "../tests/common/export.rs"]
mod export;

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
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
    for activation in ["relu", "tanh"] {
        let dir = export::TempDir::new("bench");
        export::Export::random(ObservationLayout::default(), &[64, 64], activation, 1).write(dir.path());
        let spec = format!("policy:{}", dir.str());
        let mut controller = make(&spec, &prior, &serde_json::Value::Null).unwrap();
        let mut k = 0u64;
        group.bench_function(format!("policy-2x64-{activation}"), |b| {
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

criterion_group!(benches, update);
criterion_main!(benches);
