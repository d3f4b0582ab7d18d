//! A policy update allocates nothing (DESIGN §2.6's rule for the step, kept by the controller so
//! the deployed loop's tick has a fixed cost). Its own test binary: it counts every allocation
//! of the process through a global allocator.

mod common;

use common::export::{Export, TempDir};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use valveless_controllers::{Measurement, Reference, make};
use valveless_env::config;
use valveless_env::observation::ObservationLayout;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract is passed on.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract is passed on.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_policy_update_allocates_nothing() {
    let dir = TempDir::new("allocations");
    Export::random(ObservationLayout::default(), &[64, 64], "tanh", 1).write(dir.path());
    let prior = config::preset("testbed").unwrap();
    let mut controller = make(&format!("policy:{}+vl", dir.str()), &prior, &serde_json::Value::Null).unwrap();
    let preview: Vec<Reference> = (0..controller.preview_periods())
        .map(|k| Reference {
            position_m: 0.25 + 0.001 * k as f64,
            ..Default::default()
        })
        .collect();
    let m = Measurement {
        position_m: 0.2,
        pressure_a_pa: 2e6,
        pressure_b_pa: 1e6,
        shaft_speed_rpm: 1000.0,
        ..Default::default()
    };
    let r = Reference {
        position_m: 0.25,
        ..Default::default()
    };
    // The first update after a reset builds the observer; the count starts after it.
    controller.update_with_preview(&m, &r, &preview, 0.02);
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let mut sum = 0.0;
    for k in 0..100 {
        sum += controller
            .update_with_preview(&m, &r, &preview[..k % 26], 0.02)
            .pump_current_ma;
    }
    let during = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert!(sum.is_finite());
    assert_eq!(during, 0, "allocations in 100 updates");
}
