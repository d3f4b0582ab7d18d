//! Sensors and their signal chain (DESIGN §2.4).
//!
//! - Position (MTS RPRH, §5.1): true position plus Gaussian noise, quantized to the resolution.
//! - Pressures (Hydac EDS-3478): the analog π-filter of §5.1 is a plant state (it acts on the
//!   continuous signal, see [`crate::plant::PlantState::filtered_pressure_a_pa`]); this module
//!   samples its output, adds the noise left at the ADC and quantizes to the ADC step.
//! - Shaft speed from the motor drive, with Gaussian noise.
//! - A transport delay of whole control periods: the controller sees the sample taken `delay`
//!   periods earlier (a ring buffer of `delay + 1` samples, sized once at construction: no
//!   allocation in the step, and any delay is exact).
//!
//! Noise comes from a seeded PCG stream owned by the sensors, so a seed fixes the episode.

use crate::params::SensorParams;
use crate::plant::Plant;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

/// Largest transport delay a preset or scenario file may give [control periods]: 0.32 s at
/// 50 Hz, far beyond the rig's 0–1 periods (DESIGN §2.5). Files refuse more, naming the field;
/// [`Sensors`] delay exactly by whatever their parameters say.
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
    /// The last `delay_periods + 1` samples, `head` the newest.
    buffer: Vec<Measurement>,
    head: usize,
}

impl Sensors {
    /// Sensors with `params` and the noise stream of `seed`, delaying by exactly
    /// `params.delay_periods` (files hold it to [`MAX_DELAY_PERIODS`]; parameters built in code
    /// are taken as they are).
    pub fn new(params: SensorParams, seed: u64) -> Self {
        Self {
            params,
            rng: Pcg64Mcg::seed_from_u64(seed),
            buffer: vec![Measurement::default(); params.delay_periods as usize + 1],
            head: 0,
        }
    }

    /// Restarts the noise stream with `seed` and fills the delay line with a sample of `plant`.
    pub fn reset(&mut self, plant: &Plant, seed: u64) -> Measurement {
        self.rng = Pcg64Mcg::seed_from_u64(seed);
        let m = self.sample_now(plant);
        self.buffer.fill(m);
        self.head = 0;
        m
    }

    /// Samples `plant` now and returns the measurement the controller sees (delayed).
    pub fn sample(&mut self, plant: &Plant) -> Measurement {
        let m = self.sample_now(plant);
        // The buffer holds delay + 1 samples: the slot after the newest is the oldest, taken
        // `delay_periods` samples ago.
        let n = self.buffer.len();
        self.head = (self.head + 1) % n;
        self.buffer[self.head] = m;
        self.buffer[(self.head + 1) % n]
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
    fn a_delay_beyond_the_file_limit_is_exact_not_capped() {
        let mut params = crate::config::preset("testbed").unwrap();
        params.sensors.position_noise_m = 1e-3;
        params.sensors.position_resolution_m = 0.0;
        let plant = Plant::new(params, 0.25);
        let delay = MAX_DELAY_PERIODS as usize + 4;
        let mut now = Sensors::new(params.sensors, 7);
        let mut late = Sensors::new(
            SensorParams {
                delay_periods: delay as u32,
                ..params.sensors
            },
            7,
        );
        let first = now.reset(&plant, 7);
        assert_eq!(late.reset(&plant, 7), first);
        let seen_now: Vec<Measurement> = (0..3 * delay).map(|_| now.sample(&plant)).collect();
        let seen_late: Vec<Measurement> = (0..3 * delay).map(|_| late.sample(&plant)).collect();
        assert!(
            seen_late[..delay].iter().all(|m| *m == first),
            "the reset sample fills the line"
        );
        assert_eq!(
            seen_late[delay..],
            seen_now[..2 * delay],
            "{delay} periods late, exactly"
        );
    }

    #[test]
    fn quantize_rounds_to_step() {
        assert_eq!(quantize(1.26e-6, 1e-6), 1e-6);
        assert_eq!(quantize(1.6e-6, 1e-6), 2e-6);
        assert_eq!(quantize(0.123, 0.0), 0.123);
    }
}
