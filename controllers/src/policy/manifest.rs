//! `manifest.json` of a policy export (schema [`SCHEMA`]): what the network observes, how its
//! input is normalized, its shape, how its output becomes an action, and golden input → output
//! pairs that a loader must reproduce.
//!
//! ```json
//! {
//!   "schema": "valveless.policy/1",
//!   "name": "sac-randomized",
//!   "algorithm": "sac",
//!   "base": null,
//!   "observation": {
//!     "layout_version": 3,
//!     "layout": {"preview_steps": 5, "preview_stride": 5, "valve_actions": false,
//!                "command_history": 10, "position_history": 4, "base_command": false},
//!     "fields": ["position", "reference", "reference_preview_1", "…"]
//!   },
//!   "normalization": {"mean": [], "var": [], "epsilon": 1e-8, "clip": 10.0},
//!   "network": {"activation": "relu", "layers": [[14, 64], [64, 64], [64, 1]]},
//!   "action": {"pump_action": "displacement", "valve_actions": false, "squash": "tanh"},
//!   "control_period_s": 0.02,
//!   "training": {"free-form": "config, seeds, timesteps, library versions"},
//!   "golden": [{"observation": [], "action": []}]
//! }
//! ```
//!
//! `base` names the classical controller the policy runs beside (`"vl"`: the valve loop it
//! trained with; `"hybrid+vl"` with `action.pump_action = "correction"`: a residual policy,
//! whose action corrects the base's pump current by at most `action.correction_limit_ma`); absent
//! or `null` for a policy alone.
//!
//! Unknown fields are errors everywhere except inside `training`, which is kept as written.
//! `normalization` may be `null` (or absent): the network then reads the raw observation.
//! `network.layers[k]` is `[inputs, outputs]` of layer `k`, whose tensors in
//! `policy.safetensors` are `layers.k.weight` (`[outputs, inputs]`) and `layers.k.bias`
//! (`[outputs]`).

use serde::{Deserialize, Serialize};
use valveless_env::observation::{ObservationLayout, PumpAction};

/// The `schema` value this build reads.
pub const SCHEMA: &str = "valveless.policy/1";

/// The whole manifest; see the module docs for an example.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`SCHEMA`].
    pub schema: String,
    /// Name of the policy, e.g. `"sac-randomized"`.
    pub name: String,
    /// Training algorithm, e.g. `"sac"`, `"ppo"`, `"td3"`.
    pub algorithm: String,
    /// The classical controller the policy runs beside (module docs), if any.
    #[serde(default)]
    pub base: Option<String>,
    /// What the network observes.
    pub observation: ObservationSpec,
    /// Observation normalization (`None`: the raw observation is the network's input).
    #[serde(default)]
    pub normalization: Option<Normalization>,
    /// The network's shape and hidden activation.
    pub network: NetworkSpec,
    /// How the network's output becomes an action.
    pub action: ActionSpec,
    /// Control period the policy was trained at \[s\].
    pub control_period_s: f64,
    /// Free-form record of the training run (config, seeds, timesteps, library versions).
    #[serde(default)]
    pub training: serde_json::Value,
    /// Input → output pairs computed by the exporter, reproduced at load.
    pub golden: Vec<GoldenVector>,
}

/// The observation the policy was trained on ([`valveless_env::observation`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservationSpec {
    /// [`valveless_env::observation::LAYOUT_VERSION`] at training time.
    pub layout_version: u32,
    /// Preview and valve entries of the layout.
    pub layout: ObservationLayout,
    /// Names of the entries, in order (must equal the layout's).
    pub fields: Vec<String>,
}

/// Running statistics of the observation, as stable-baselines3's `VecNormalize` keeps them:
/// `x = clamp((o − mean) / sqrt(var + epsilon), −clip, clip)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalization {
    /// Mean of each observation entry.
    pub mean: Vec<f64>,
    /// Variance of each observation entry (≥ 0).
    pub var: Vec<f64>,
    /// Added to the variance before the square root (≥ 0).
    pub epsilon: f64,
    /// Bound of the normalized entries (> 0).
    pub clip: f64,
}

/// Shape of the multilayer perceptron.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkSpec {
    /// Activation of the hidden layers (the output layer is linear).
    pub activation: Activation,
    /// `[inputs, outputs]` of each layer, input layer first.
    pub layers: Vec<[usize; 2]>,
}

/// Activation of the hidden layers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// `tanh(h)` (PPO's default).
    Tanh,
    /// `max(h, 0)` (SAC's and TD3's default).
    Relu,
}

/// How the network's output `y` becomes the action.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionSpec {
    /// How the first action entry drives the pump.
    pub pump_action: PumpAction,
    /// Whether the action also holds the two valve commands (3 entries instead of 1).
    pub valve_actions: bool,
    /// Largest correction of `pump_action = "correction"` \[mA\] (only there).
    #[serde(default)]
    pub correction_limit_ma: Option<f64>,
    /// Squashing of the output into [−1, 1].
    pub squash: Squash,
}

/// Squashing of the network's output into [−1, 1].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Squash {
    /// `a = tanh(y)` (SAC's squashed Gaussian mean).
    Tanh,
    /// `a = clamp(y, −1, 1)` (PPO's and TD3's action clipping).
    Clip,
}

/// One golden pair: the exporter's action for a raw observation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoldenVector {
    /// Raw (unnormalized) observation.
    pub observation: Vec<f32>,
    /// The action the exported actor gives for it (after squashing).
    pub action: Vec<f32>,
}
