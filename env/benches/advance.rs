//! `Plant::advance` over one 50 Hz control period on the `testbed` preset with the default
//! integrator (DESIGN §8 target: ≥ 300 000 control steps/s on one core).
//!
//! Run: `cargo bench -p valveless-env --bench advance`. Throughput is reported in elements/s,
//! one element = one control period.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use valveless_env::config;
use valveless_env::plant::{Command, Plant};

fn advance(c: &mut Criterion) {
    let mut group = c.benchmark_group("advance");
    group.throughput(Throughput::Elements(1));
    for (name, added_mass_kg) in [("testbed-50Hz-20kg", 20.4), ("testbed-50Hz-61kg-limit-cycle", 61.2)] {
        let mut params = config::preset("testbed").unwrap();
        params.load.added_mass_kg = added_mass_kg;
        let mut plant = Plant::new(params, 0.25);
        let mut k = 0u64;
        group.bench_function(name, |b| {
            b.iter(|| {
                // Track a slow sine (0.15 m at 0.08 Hz) with a proportional loop and the
                // dead-zone inverse, like the Ch. 5 outer loop: the rod keeps moving, reverses
                // through stiction, and at 61 kg the lines run into the limit cycle.
                k += 1;
                let reference_m = 0.25 + 0.15 * (k as f64 * 0.02 * 0.5).sin();
                let demand = (3.0 * (reference_m - plant.state().position_m)).clamp(-1.0, 1.0);
                let command = Command {
                    pump_current_ma: demand.signum() * (630.0 + demand.abs() * 1020.0),
                    ..Command::default()
                };
                black_box(plant.advance(black_box(&command), 0.02))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, advance);
criterion_main!(benches);
