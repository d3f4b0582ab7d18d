//! Building controllers by name: `make("p+vl", &prior, &config)`.
//!
//! The configuration is a JSON object; for a composite it may hold one object per part under
//! the part's name (`{"p": {"gain_per_m": 4}, "vl": {...}}`), and for a single controller its
//! fields directly. Unknown fields are errors, and so are values out of range: every controller
//! checks its configuration when it is built (`InvalidConfig` naming the controller, the field
//! and the value), so a bad one fails before the first period, not in the middle of a run. A
//! composite names each part once (`adaptive+vl+vl` is refused).
//!
//! `policy:<dir>` loads the learned policy exported in `<dir>` ([`crate::policy`]); it takes no
//! configuration (its manifest is its configuration), and composes like any other part
//! (`policy:runs/sac+vl`). A directory whose path holds a `+` cannot be named this way.

use crate::composite::Composite;
use crate::pd::{Pd, PdConfig};
use crate::policy::PolicyController;
use crate::proportional::{Proportional, ProportionalConfig};
use crate::singular_perturbation::{SingularPerturbation, SingularPerturbationConfig};
use crate::virtual_leakage::{VirtualLeakage, VirtualLeakageConfig};
use crate::virtual_leakage_pump::{VirtualLeakagePump, VirtualLeakagePumpConfig};
use crate::{Controller, ControllerError, PlantParams};
use serde::de::DeserializeOwned;

/// Names of the controllers that [`make`] builds (composites join them with `+`), besides
/// `policy:<dir>`, which names an export directory.
pub fn controller_names() -> &'static [&'static str] {
    &["p", "pd", "sp", "adaptive", "hybrid", "vl", "vl-pump"]
}

/// Builds the controller `spec` (a name or names joined by `+`) for the nominal plant `prior`.
pub fn make(
    spec: &str,
    prior: &PlantParams,
    config: &serde_json::Value,
) -> Result<Box<dyn Controller>, ControllerError> {
    let names: Vec<&str> = spec.split('+').map(str::trim).collect();
    if names.len() == 1 {
        return make_one(names[0], prior, config);
    }
    if let Some((_, name)) = names.iter().enumerate().find(|(k, name)| names[..*k].contains(name)) {
        return Err(ControllerError::InvalidConfig {
            controller: spec.into(),
            message: format!("`{name}` appears twice: each part of a composite acts once"),
        });
    }
    let empty = serde_json::Value::Object(Default::default());
    let mut parts = Vec::with_capacity(names.len());
    for name in &names {
        let part_config = config.get(*name).unwrap_or(&empty);
        let Some(dir) = name.strip_prefix(POLICY_PREFIX) else {
            parts.push(make_one(name, prior, part_config)?);
            continue;
        };
        let policy = make_policy(name, dir, prior, part_config)?;
        // A policy runs its base itself: composing the base's parts again would act twice.
        let base_parts: Vec<&str> = policy
            .policy()
            .base()
            .map_or(Vec::new(), |b| b.split('+').map(str::trim).collect());
        if let Some(twice) = names.iter().find(|n| base_parts.contains(n)) {
            return Err(ControllerError::InvalidConfig {
                controller: spec.into(),
                message: format!(
                    "`{name}` runs `{twice}` already (its base is `{}`): each part of a composite acts once",
                    base_parts.join("+")
                ),
            });
        }
        parts.push(Box::new(policy));
    }
    if let Some(map) = config.as_object() {
        if let Some(stray) = map.keys().find(|k| !names.contains(&k.as_str())) {
            return Err(ControllerError::InvalidConfig {
                controller: spec.into(),
                message: format!("configuration for `{stray}`, which is not part of `{spec}`"),
            });
        }
    }
    Ok(Box::new(Composite::new(parts)))
}

fn make_one(
    name: &str,
    prior: &PlantParams,
    config: &serde_json::Value,
) -> Result<Box<dyn Controller>, ControllerError> {
    if let Some(dir) = name.strip_prefix(POLICY_PREFIX) {
        return Ok(Box::new(make_policy(name, dir, prior, config)?));
    }
    Ok(match name {
        "p" => Box::new(Proportional::new(parse::<ProportionalConfig>(name, config)?, prior)?),
        "pd" => Box::new(Pd::new(parse::<PdConfig>(name, config)?, prior)?),
        "adaptive" => Box::new(crate::adaptive::Adaptive::new(
            parse::<crate::adaptive::AdaptiveConfig>(name, config)?,
            prior,
        )?),
        "hybrid" => Box::new(crate::hybrid::Hybrid::new(
            parse::<crate::hybrid::HybridConfig>(name, config)?,
            prior,
        )?),
        "sp" => Box::new(SingularPerturbation::new(
            parse::<SingularPerturbationConfig>(name, config)?,
            prior,
        )?),
        "vl" => Box::new(VirtualLeakage::new(
            parse::<VirtualLeakageConfig>(name, config)?,
            prior,
        )?),
        "vl-pump" => Box::new(VirtualLeakagePump::new(
            parse::<VirtualLeakagePumpConfig>(name, config)?,
            prior,
        )?),
        _ => {
            return Err(ControllerError::UnknownController {
                name: name.into(),
                known: format!("{}, {POLICY_PREFIX}<dir>", controller_names().join(", ")),
            });
        }
    })
}

/// Prefix of a learned policy's name: `policy:<dir>`.
const POLICY_PREFIX: &str = "policy:";

fn make_policy(
    name: &str,
    dir: &str,
    prior: &PlantParams,
    config: &serde_json::Value,
) -> Result<PolicyController, ControllerError> {
    let empty = config.is_null() || config.as_object().is_some_and(|map| map.is_empty());
    if !empty {
        return Err(ControllerError::InvalidConfig {
            controller: name.into(),
            message: format!("a policy takes no configuration (its manifest is its configuration), got {config}"),
        });
    }
    if dir.is_empty() {
        return Err(ControllerError::InvalidConfig {
            controller: name.into(),
            message: "no export directory after `policy:`".into(),
        });
    }
    PolicyController::load(dir, prior)
}

fn parse<T: DeserializeOwned>(name: &str, config: &serde_json::Value) -> Result<T, ControllerError> {
    let value = if config.is_null() {
        serde_json::Value::Object(Default::default())
    } else {
        config.clone()
    };
    serde_json::from_value(value).map_err(|e| ControllerError::InvalidConfig {
        controller: name.into(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use valveless_env::config;

    #[test]
    fn composite_name_and_unknown_names() {
        let prior = config::preset("testbed").unwrap();
        let c = make("p+vl", &prior, &serde_json::json!({"p": {"gain_per_m": 4.0}})).unwrap();
        assert_eq!(c.name(), "p+vl");
        assert_eq!(c.config()["p"]["gain_per_m"], 4.0);
        let err = make("p+pid", &prior, &serde_json::Value::Null)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("unknown controller `pid`"), "{err}");
        let err = make("p", &prior, &serde_json::json!({"gain": 1}))
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("unknown field `gain`"), "{err}");
        let err = make("adaptive+vl+vl", &prior, &serde_json::Value::Null)
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.contains("adaptive+vl+vl") && err.contains("`vl` appears twice"),
            "{err}"
        );
    }

    #[test]
    fn a_part_named_twice_is_refused_wherever_it_repeats() {
        let prior = config::preset("testbed").unwrap();
        for (spec, twice) in [("vl+vl", "vl"), ("p+vl+p", "p"), ("adaptive + vl + vl", "vl")] {
            let err = make(spec, &prior, &serde_json::Value::Null)
                .err()
                .expect(spec)
                .to_string();
            assert!(err.contains(&format!("`{twice}` appears twice")), "{spec}: {err}");
        }
    }

    #[test]
    fn every_registered_controller_rejects_an_out_of_range_field_by_name() {
        // One field of each, given through `make` as a user would; NaN cannot come through JSON,
        // so the values are negative, zero or past a bound.
        let prior = config::preset("testbed").unwrap();
        let cases = [
            ("p", serde_json::json!({"gain_per_m": -3.0}), "gain_per_m = -3"),
            (
                "pd",
                serde_json::json!({"derivative_gain_s_per_m": -0.5}),
                "derivative_gain_s_per_m = -0.5",
            ),
            ("sp", serde_json::json!({"k_per_s": 0.0}), "k_per_s = 0"),
            ("adaptive", serde_json::json!({"error_pole": 1.2}), "error_pole = 1.2"),
            (
                "hybrid",
                serde_json::json!({"error_pole_rad_per_s": -3.0}),
                "error_pole_rad_per_s = -3",
            ),
            (
                "vl",
                serde_json::json!({"oscillation_band_pa": 0.0}),
                "oscillation_band_pa = 0",
            ),
            ("vl-pump", serde_json::json!({"band_pa": -1.0}), "band_pa = -1"),
        ];
        let mut names: Vec<&str> = cases.iter().map(|(name, ..)| *name).collect();
        names.sort_unstable();
        let mut registered = controller_names().to_vec();
        registered.sort_unstable();
        assert_eq!(names, registered, "a case for every registered controller");
        for (name, config, expected) in cases {
            let err = make(name, &prior, &config).err().expect(name);
            assert!(matches!(err, ControllerError::InvalidConfig { .. }), "{name}: {err:?}");
            let message = err.to_string();
            assert!(
                message.contains(&format!("controller `{name}`")) && message.contains(expected),
                "{message}"
            );
            // Inside a composite the part still names itself.
            let partner = if name == "vl" { "p" } else { "vl" };
            let composite = make(
                &format!("{name}+{partner}"),
                &prior,
                &serde_json::json!({ name: config }),
            );
            let message = composite.err().expect(name).to_string();
            assert!(message.contains(expected), "{message}");
        }
    }
}
