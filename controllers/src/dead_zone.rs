//! Compensation of the pump's input dead zone (§7.1, Fig. 7.2).
//!
//! The pump's displacement responds to the solenoid current only outside ±i_a and saturates at
//! ±i_b (Fig. 7.2: i_a = 630 mA, i_b = 1650 mA). A controller that computes a displacement
//! fraction δ ∈ [−1, 1] inverts the map: `i = sign(δ)·(i_a + |δ|·(i_b − i_a))`, and commands zero
//! current for |δ| below a small threshold so that sensor noise does not chatter the pump across
//! the dead zone.

use serde::{Deserialize, Serialize};
use valveless_env::params::PlantParams;

/// The inverse of the nominal dead zone.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DeadZoneInverse {
    /// i_a of the prior [mA].
    pub start_ma: f64,
    /// i_b of the prior [mA].
    pub full_ma: f64,
    /// |δ| below which the current is zero [-].
    pub threshold: f64,
}

impl DeadZoneInverse {
    /// The inverse of the prior's dead zone with activation threshold `threshold`.
    pub fn from_prior(prior: &PlantParams, threshold: f64) -> Self {
        Self {
            start_ma: prior.pump.dead_zone_start_ma,
            full_ma: prior.pump.full_displacement_current_ma,
            threshold,
        }
    }

    /// Current [mA] that asks for displacement fraction `fraction` (clamped to [−1, 1]).
    pub fn current_ma(&self, fraction: f64) -> f64 {
        let f = fraction.clamp(-1.0, 1.0);
        if f.abs() < self.threshold {
            0.0
        } else {
            f.signum() * (self.start_ma + f.abs() * (self.full_ma - self.start_ma))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use valveless_env::config;

    #[test]
    fn inverse_composed_with_plant_dead_zone_is_identity() {
        let prior = config::preset("testbed").unwrap();
        let inv = DeadZoneInverse::from_prior(&prior, 0.01);
        for f in [-1.0, -0.5, -0.02, 0.02, 0.3, 0.99] {
            let back = prior.pump_dead_zone(inv.current_ma(f));
            assert!((back - f).abs() < 1e-12, "{f} -> {back}");
        }
        assert_eq!(inv.current_ma(0.005), 0.0);
    }
}
