//! The rig the identification tests draw away from the testbed preset, as a scenario file's
//! `[randomize]` table (appended to a scenario's text, it draws the plant's truth per seed; the
//! draws do not depend on the reference, so two scenarios with it share the rig of a seed).

/// Mass 40–157.8 kg, β × 0.5–1, friction × 0.7–1.3, τ_p 0.15–0.35 s, dead zone × 0.9–1.1,
/// delay 0–2 periods.
pub const RANDOMIZE: &str = r#"
[randomize]
moving_mass_kg = { uniform = [40.0, 157.8] }
bulk_modulus_scale = { uniform = [0.5, 1.0] }
friction_scale = { uniform = [0.7, 1.3] }
pump_time_constant_s = { uniform = [0.15, 0.35] }
dead_zone_scale = { uniform = [0.9, 1.1] }
delay_periods = { uniform = [0, 2] }
"#;
