//! Helpers shared by the integration tests of `valveless-env`.

use valveless_env::config;
use valveless_env::params::PlantParams;
use valveless_env::plant::{Command, Plant};

/// Frequency of the velocity oscillation after a small kick (1 cm/s) with the pump at zero, from
/// the zero crossings of the velocity sampled at 2 kHz over 1 s [Hz].
pub fn ringing_frequency_hz(p: PlantParams, position_m: f64) -> f64 {
    let mut plant = Plant::new(p, position_m);
    let mut state = *plant.state();
    state.velocity_m_per_s = 1e-2;
    plant.set_state(state);
    let dt = 5e-4;
    let mut crossings = Vec::new();
    let mut last = state.velocity_m_per_s;
    for k in 0..2000 {
        plant.advance(&Command::default(), dt);
        let v = plant.state().velocity_m_per_s;
        if last > 0.0 && v <= 0.0 {
            crossings.push(k as f64 * dt);
        }
        last = v;
    }
    assert!(crossings.len() >= 6, "it rings: {} crossings", crossings.len());
    (crossings.len() - 1) as f64 / (crossings[crossings.len() - 1] - crossings[0])
}

/// The `testbed` preset with `added_mass_kg` on the platform.
pub fn testbed(added_mass_kg: f64) -> PlantParams {
    let mut p = config::preset("testbed").unwrap();
    p.load.added_mass_kg = added_mass_kg;
    p
}

/// A command of pump current only (valves closed).
pub fn pump(current_ma: f64) -> Command {
    Command {
        pump_current_ma: current_ma,
        ..Command::default()
    }
}
