//! Sensors and their signal chain (DESIGN §2.4).
//!
//! - Position (MTS RPRH, §5.1): true position plus Gaussian noise, quantized to the resolution.
//! - Pressures (Hydac EDS-3478): the analog π-filter of §5.1 is a plant state (it acts on the
//!   continuous signal, see [`crate::plant::PlantState::filtered_pressure_a_pa`]); this module
//!   samples its output, adds the noise left at the ADC and quantizes to the ADC step.
//! - Shaft speed from the motor drive, with Gaussian noise.
//! - A transport delay of whole control periods: the controller sees the sample taken `delay`
//!   periods earlier (a fixed ring buffer: no allocation in the step).
//!
//! Noise comes from a seeded PCG stream owned by the sensors, so a seed fixes the episode.

use crate::params::SensorParams;
use crate::plant::Plant;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

/// Largest supported transport delay [control periods].
pub const MAX_DELAY_PERIODS: u32 = 16;

/// What the controller sees at one sampling instant.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// Sampling time of this measurement [s] (before the transport delay).
    pub time_s: f64,
    /// Rod position [m].
    pub position_m: f64,
    /// Line A (cap side) pressure [Pa].
    pub pressure_a_pa: f64,
    /// Line B (rod side) pressure [Pa].
    pub pressure_b_pa: f64,
    /// Pump shaft speed [rpm].
    pub shaft_speed_rpm: f64,
}

/// Samples a [`Plant`] like the testbed's instruments.
#[derive(Clone, Debug)]
pub struct Sensors {
    params: SensorParams,
    rng: Pcg64Mcg,
    buffer: [Measurement; MAX_DELAY_PERIODS as usize + 1],
    head: usize,
}

impl Sensors {
    /// Sensors with `params` and the noise stream of `seed`. Preset and scenario files refuse a
    /// delay above [`MAX_DELAY_PERIODS`]; parameters built in code are capped to it.
    pub fn new(params: SensorParams, seed: u64) -> Self {
        Self {
            params: SensorParams {
                delay_periods: params.delay_periods.min(MAX_DELAY_PERIODS),
                ..params
            },
            rng: Pcg64Mcg::seed_from_u64(seed),
            buffer: [Measurement::default(); MAX_DELAY_PERIODS as usize + 1],
            head: 0,
        }
    }

    /// Restarts the noise stream with `seed` and fills the delay line with a sample of `plant`.
    pub fn reset(&mut self, plant: &Plant, seed: u64) -> Measurement {
        self.rng = Pcg64Mcg::seed_from_u64(seed);
        let m = self.sample_now(plant);
        self.buffer = [m; MAX_DELAY_PERIODS as usize + 1];
        self.head = 0;
        m
    }

    /// Samples `plant` now and returns the measurement the controller sees (delayed).
    pub fn sample(&mut self, plant: &Plant) -> Measurement {
        let m = self.sample_now(plant);
        self.head = (self.head + 1) % self.buffer.len();
        self.buffer[self.head] = m;
        let delayed = (self.head + self.buffer.len() - self.params.delay_periods as usize) % self.buffer.len();
        self.buffer[delayed]
    }

    fn sample_now(&mut self, plant: &Plant) -> Measurement {
        let s = plant.state();
        let p = self.params;
        let position = quantize(s.position_m + self.noise(p.position_noise_m), p.position_resolution_m);
        let pa = quantize(
            s.filtered_pressure_a_pa + self.noise(p.pressure_noise_pa),
            p.pressure_resolution_pa,
        );
        let pb = quantize(
            s.filtered_pressure_b_pa + self.noise(p.pressure_noise_pa),
            p.pressure_resolution_pa,
        );
        Measurement {
            time_s: plant.time_s(),
            position_m: position,
            pressure_a_pa: pa,
            pressure_b_pa: pb,
            shaft_speed_rpm: plant.shaft_speed_rpm() + self.noise(p.shaft_speed_noise_rpm),
        }
    }

    /// A Gaussian draw of standard deviation `std` (always drawn, so the stream does not depend
    /// on which noise levels are zero).
    fn noise(&mut self, std: f64) -> f64 {
        let z: f64 = StandardNormal.sample(&mut self.rng);
        std * z
    }
}

/// Rounds `x` to the nearest multiple of `step` (no quantization for step ≤ 0).
fn quantize(x: f64, step: f64) -> f64 {
    if step > 0.0 { (x / step).round() * step } else { x }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantize_rounds_to_step() {
        assert_eq!(quantize(1.26e-6, 1e-6), 1e-6);
        assert_eq!(quantize(1.6e-6, 1e-6), 2e-6);
        assert_eq!(quantize(0.123, 0.0), 0.123);
    }
}
