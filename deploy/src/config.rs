//! The deployment configuration (`--config deploy.toml`) and the look-ups both binaries share:
//! scenarios by suite name or file, the controller's nominal prior, and the top controller of
//! a leaderboard (`--from-leaderboard results.json`).
//!
//! The file has the sections `[nodes]` ([`NodeIds`]), `[safe_state]` ([`SafeState`]),
//! `[safety]` ([`SafetyConfig`]) and `[reconnect]` ([`ReconnectConfig`]) and the key `prior`
//! ([`DeployConfig::prior`]); `deploy/deploy.toml` is a commented example that spells out
//! every default (a test keeps it so).
//!
//! Every field has a default, so an empty file (or no `--config`) is a valid configuration.

use crate::messages::NodeIds;
use crate::safety::SafetyConfig;
use serde::Deserialize;
use std::path::Path;
use valveless_bench::BenchError;
use valveless_bench::bench::Results;
use valveless_bench::suite::Suite;
use valveless_env::params::PlantParams;
use valveless_env::scenario::Scenario;

/// Errors of the deployment's configuration and command lines; each names the file, field or
/// flag at fault and the rule broken.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A file that cannot be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A suite or scenario that cannot be resolved (the message names its file and field).
    #[error("{flag}: {source}")]
    Bench {
        /// The argument at fault: `--suite` or `scenario`.
        flag: &'static str,
        /// The benchmark's error.
        #[source]
        source: Box<valveless_bench::BenchError>,
    },
    /// A configuration or results file that does not parse or breaks a rule.
    #[error("{origin}: {message}")]
    Invalid {
        /// The file (or flag) at fault.
        origin: String,
        /// What is wrong, naming the field and value.
        message: String,
    },
}

fn invalid(origin: impl Into<String>, message: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        origin: origin.into(),
        message: message.into(),
    }
}

/// The valve openings of the safe state (the pump current of the safe state is always 0 mA:
/// zero displacement).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafeState {
    /// Opening of flow-control valve 4a, 0…1. Default 0 (closed: the load is held on line A).
    pub valve_a: f64,
    /// Opening of flow-control valve 4b, 0…1. Default 0.
    pub valve_b: f64,
}

impl Default for SafeState {
    fn default() -> Self {
        Self {
            valve_a: 0.0,
            valve_b: 0.0,
        }
    }
}

/// Reconnection after a transport loss: the wait doubles from the initial to the largest.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReconnectConfig {
    /// First wait [ms]. Default 100.
    pub initial_backoff_ms: u64,
    /// Largest wait [ms]. Default 2000.
    pub max_backoff_ms: u64,
}

impl ReconnectConfig {
    /// The shortest first wait and the longest wait [ms].
    pub const RANGE_MS: (u64, u64) = (10, 60_000);
}

impl Default for ReconnectConfig {
    fn default() -> Self {
        Self {
            initial_backoff_ms: 100,
            max_backoff_ms: 2000,
        }
    }
}

/// `deploy.toml` (module docs).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DeployConfig {
    /// Node addresses on the bus.
    pub nodes: NodeIds,
    /// The controller's nominal plant: a preset name or a preset file (module docs).
    pub prior: Option<String>,
    /// Valve openings of the safe state.
    pub safe_state: SafeState,
    /// Thresholds of the safety state machine.
    pub safety: SafetyConfig,
    /// Reconnection after a transport loss.
    pub reconnect: ReconnectConfig,
}

impl DeployConfig {
    /// Reads and checks `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses and checks configuration text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| invalid(origin, e.to_string().trim_end()))?;
        config.validate().map_err(|m| invalid(origin, m))?;
        Ok(config)
    }

    /// Checks the ranges of every field; each message names the field, its value and the
    /// rule.
    pub fn validate(&self) -> Result<(), String> {
        for (field, value) in [
            ("safe_state.valve_a", self.safe_state.valve_a),
            ("safe_state.valve_b", self.safe_state.valve_b),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(format!("{field} = {value}: must be an opening 0…1"));
            }
        }
        self.safety.validate()?;
        let r = &self.reconnect;
        let (least, most) = ReconnectConfig::RANGE_MS;
        if !(least <= r.initial_backoff_ms && r.initial_backoff_ms <= r.max_backoff_ms && r.max_backoff_ms <= most) {
            return Err(format!(
                "reconnect.initial_backoff_ms = {}, max_backoff_ms = {}: need {least} ≤ initial ≤ max ≤ {most} \
                 (a shorter wait reopens a failing device in a busy loop; a longer one leaves the bus \
                 unwatched for over a minute)",
                r.initial_backoff_ms, r.max_backoff_ms
            ));
        }
        Ok(())
    }

    /// The controller's nominal plant: [`DeployConfig::prior`] if set, else the nominal plant
    /// of `scenario` (what the benchmark gives a controller on it), else the `testbed` preset.
    pub fn prior(&self, scenario: Option<&Scenario>) -> Result<PlantParams, ConfigError> {
        match (&self.prior, scenario) {
            (Some(name), _) => valveless_env::config::preset(name)
                .or_else(|_| valveless_env::config::load_preset_file(Path::new(name)))
                .map_err(|e| {
                    invalid(
                        "prior",
                        format!(
                            "`{name}` is neither a built-in preset ({}) nor a readable preset file: {e}",
                            valveless_env::config::preset_names().join(", ")
                        ),
                    )
                }),
            (None, Some(scenario)) => Ok(scenario.nominal),
            (None, None) => valveless_env::config::preset("testbed").map_err(|e| invalid("prior", e.to_string())),
        }
    }
}

/// A time given on a command line [s]: `value` must be finite, positive and at most `max_s`;
/// the error names `flag`, the value and, in `why`, the reason for the bound.
pub fn check_seconds(flag: &str, value: f64, max_s: f64, why: &str) -> Result<f64, String> {
    if value.is_finite() && value > 0.0 && value <= max_s {
        Ok(value)
    } else {
        Err(format!(
            "{flag} {value:?}: must be a positive number of seconds up to {max_s} ({why})"
        ))
    }
}

/// The scenario `spec`: a scenario of `suite` by name, else a built-in scenario, else a
/// scenario file ([`Suite::resolve_scenario`]). Returns its name (the suite's name, or the
/// spec) and the scenario.
pub fn resolve_scenario(spec: &str, suite: &str) -> Result<(String, Scenario), ConfigError> {
    let suite = Suite::load(suite).map_err(|source| ConfigError::Bench {
        flag: "--suite",
        source: Box::new(source),
    })?;
    let s = suite
        .resolve_scenario(spec, None, None)
        .map_err(|source| ConfigError::Bench {
            flag: "scenario",
            source: Box::new(source),
        })?;
    Ok((s.name, s.scenario))
}

/// The controller to deploy from a results file: the spec of its top-ranked row and the
/// configuration it ran with.
#[derive(Clone, Debug, PartialEq)]
pub struct LeaderboardPick {
    /// Controller spec, e.g. `"adaptive+vl"` or `"policy:runs/sac"`.
    pub controller: String,
    /// Its configuration: the benchmark ranks every controller with its registry defaults
    /// (`null`), so that is what the ranked code ran with.
    pub config: serde_json::Value,
    /// Its score on the leaderboard.
    pub score: f64,
}

/// The top-ranked controller of a results file (`valveless.results/2`, or `/1`) (ties: the first listed, which
/// is the first by name).
pub fn top_of_leaderboard(path: &Path) -> Result<LeaderboardPick, ConfigError> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: origin.clone(),
        source,
    })?;
    let results = Results::from_json_str(&text, &origin).map_err(|e| match e {
        BenchError::Results { reason, .. } => invalid(&origin, reason),
        other => invalid(&origin, other.to_string()),
    })?;
    let top = results
        .leaderboard
        .iter()
        .min_by_key(|row| row.rank)
        .ok_or_else(|| invalid(&origin, "the leaderboard is empty"))?;
    Ok(LeaderboardPick {
        controller: top.controller.clone(),
        config: serde_json::Value::Null,
        score: top.score,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_file_is_the_default_configuration() {
        let c = DeployConfig::parse("", "deploy.toml").unwrap();
        assert_eq!(c.safety, SafetyConfig::default());
        assert_eq!(c.safe_state, SafeState::default());
        assert!(c.prior.is_none());
    }

    #[test]
    fn the_example_file_spells_out_the_defaults() {
        let example = DeployConfig::parse(include_str!("../deploy.toml"), "deploy/deploy.toml").unwrap();
        let default = DeployConfig::default();
        assert_eq!(example.nodes, default.nodes);
        assert_eq!(example.safe_state, default.safe_state);
        assert_eq!(example.safety, default.safety);
        assert_eq!(example.reconnect, default.reconnect);
        assert_eq!(example.prior, default.prior);
    }

    #[test]
    fn bad_fields_are_refused_naming_file_field_and_value() {
        for (text, needle) in [
            ("[safe_state]\nvalve_a = 1.5\n", "safe_state.valve_a = 1.5"),
            ("[safety]\nfault_limit = 0\n", "safety.fault_limit = 0"),
            ("[safety]\ntimeout = 3\n", "unknown field `timeout`"),
            ("colour = 1\n", "unknown field `colour`"),
            (
                "[reconnect]\ninitial_backoff_ms = 500\nmax_backoff_ms = 100\n",
                "initial ≤ max",
            ),
            ("[reconnect]\nmax_backoff_ms = 600000\n", "max ≤ 60000"),
            ("[reconnect]\ninitial_backoff_ms = 1\n", "need 10 ≤ initial"),
            (
                "[safety]\nsensor_timeout_periods = 100000\n",
                "safety.sensor_timeout_periods = 100000: must be 1…50 periods",
            ),
            ("[safety]\nrecovery_frames = 10\n", "unknown field `recovery_frames`"),
        ] {
            let e = DeployConfig::parse(text, "deploy.toml").unwrap_err().to_string();
            assert!(e.starts_with("deploy.toml: ") && e.contains(needle), "{text}: {e}");
        }
    }

    #[test]
    fn times_on_a_command_line_are_bounded_and_the_message_says_why() {
        assert_eq!(check_seconds("--duration", 17.0, 60.0, "a minute"), Ok(17.0));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e19, 1e300] {
            let e = check_seconds("--duration", bad, 60.0, "a minute").unwrap_err();
            assert!(
                e.starts_with(&format!(
                    "--duration {bad:?}: must be a positive number of seconds up to 60 (a minute)"
                )),
                "{e}"
            );
        }
    }

    #[test]
    fn the_prior_follows_config_then_scenario_then_testbed() {
        let (_, step) = resolve_scenario("step", "thesis-v1").unwrap();
        let testbed = valveless_env::config::preset("testbed").unwrap();
        let none = DeployConfig::default();
        assert_eq!(none.prior(None).unwrap(), testbed);
        let nominal = none.prior(Some(&step)).unwrap();
        assert_eq!(nominal.load.added_mass_kg, 142.8, "the step scenario's known load");
        let ch3 = DeployConfig {
            prior: Some("ch3".into()),
            ..DeployConfig::default()
        };
        assert_eq!(
            ch3.prior(Some(&step)).unwrap(),
            valveless_env::config::preset("ch3").unwrap()
        );
        let bad = DeployConfig {
            prior: Some("nope".into()),
            ..DeployConfig::default()
        };
        let e = bad.prior(None).unwrap_err().to_string();
        assert!(e.contains("`nope` is neither a built-in preset"), "{e}");
    }

    #[test]
    fn scenarios_resolve_by_suite_name_then_builtin_and_unknown_names_list_the_choices() {
        assert_eq!(
            resolve_scenario("two-sine-82kg", "thesis-v1").unwrap().1.duration_s,
            60.0
        );
        assert_eq!(
            resolve_scenario("extend-retract", "thesis-v1").unwrap().0,
            "extend-retract"
        );
        let e = resolve_scenario("no-such", "thesis-v1").unwrap_err().to_string();
        assert!(
            e.contains("`no-such` is not a scenario of suite `thesis-v1`") && e.contains("two-sine-82kg"),
            "{e}"
        );
    }

    #[test]
    fn the_leaderboard_pick_is_the_top_ranked_row() {
        let dir = std::env::temp_dir().join(format!("valveless-deploy-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let suite = Suite::load("thesis-v1").unwrap();
        let runs: Vec<_> = [("p", 20.0), ("pd+vl", 61.0), ("adaptive", 40.0)]
            .into_iter()
            .map(|(c, score)| valveless_bench::bench::RunResult {
                controller: c.into(),
                scenario: "step".into(),
                seed: 1,
                metrics: Default::default(),
                failed: false,
                failure: None,
                score,
                not_applicable: false,
            })
            .collect();
        let results = Results {
            schema: valveless_bench::bench::RESULTS_SCHEMA.into(),
            tool_version: "0".into(),
            suite: suite.info(),
            seeds: vec![1],
            presets: vec![],
            leaderboard: valveless_bench::bench::rank_with(&runs, &["step".into()]),
            runs,
            wall_time_s: 0.0,
        };
        let path = dir.join("results.json");
        std::fs::write(&path, serde_json::to_string(&results).unwrap()).unwrap();
        let pick = top_of_leaderboard(&path).unwrap();
        assert_eq!((pick.controller.as_str(), pick.score), ("pd+vl", 61.0));
        std::fs::write(&path, r#"{"schema": "valveless.suite/1"}"#).unwrap();
        let e = top_of_leaderboard(&path).unwrap_err().to_string();
        assert!(
            e.contains("field `schema` = \"valveless.suite/1\": expected \"valveless.results/2\""),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
