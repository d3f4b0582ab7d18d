//! `policy:<dir>`: a learned policy exported from training (DESIGN §5), run as a [`Controller`]
//! like any other, so the benchmark, Python and the deployed loop run it unchanged.
//!
//! **Export** (`<dir>`): `manifest.json` ([`manifest`], schema [`manifest::SCHEMA`]) and
//! `policy.safetensors`, the actor MLP as float32 little-endian tensors `layers.k.weight`
//! (`[outputs, inputs]`) and `layers.k.bias` (`[outputs]`), input layer first.
//!
//! **Inference** ([`Policy::act`]), with o the raw observation of
//! [`valveless_env::observation`] (f32):
//!
//! ```text
//! x   = clamp((o − mean) / sqrt(var + epsilon), −clip, clip)   f64, rounded once to f32
//!                                                              (x = o without normalization)
//! h_k = act(W_k·h_(k−1) + b_k)                                 hidden layers, f32, act ∈ {tanh, relu}
//! y   = W_L·h_(L−1) + b_L                                      linear output layer, f32
//! a   = tanh(y)  or  clamp(y, −1, 1)                           the manifest's squash
//! ```
//!
//! The command is [`ActionMapping::command`] of `a` for the nominal prior. tanh is the crate's
//! own f32 function (within 1 ulp of the rounded value): with it every step is IEEE arithmetic
//! (+, −, ×, ÷, √) in a fixed order, so an export gives bitwise the same actions on every
//! machine, where C libraries' `tanhf` differ. An update allocates nothing.
//!
//! **Validation at load** ([`Policy::load`]), each failure a
//! [`ControllerError::InvalidPolicy`] naming the file and the field: both files readable, the
//! manifest valid JSON of [`manifest::SCHEMA`] without unknown fields, the layout version equal
//! to [`LAYOUT_VERSION`], the field names equal to the layout's, the action's valve flag equal to
//! the layout's, the layers chained from the observation size to the action size, every tensor
//! present, F32, of its layer's shape and finite (and no other tensor), the normalization
//! statistics finite with `var ≥ 0` and `var + epsilon > 0`, and at least one golden vector,
//! every one reproduced within [`GOLDEN_TOLERANCE`] (max abs difference). JSON has no
//! non-finite numbers: a `NaN` or `Infinity` that Python's `json.dumps` wrote is refused as
//! invalid JSON, with its line, column and key.
//!
//! **As a controller** ([`PolicyController`]), one period follows [`valveless_env::task::Task`]
//! exactly, so the benchmark's commands are bitwise those of a Python loop that feeds
//! `Task::observe` to the same policy and steps `Task::step` with its action:
//! [`Observer::sense`] of the measurement and reference, [`Observer::write`] with the preview,
//! the network, [`Observer::acted`] with the action widened to f64, then
//! [`ActionMapping::command`]. The observer is built for the `dt_s` of the first update after a
//! reset (the control period is what the environment runs at; the manifest's
//! `control_period_s` records the training rate and is not enforced); a change of `dt_s` builds
//! it again, at rest. A non-finite measurement gives a non-finite command, which the loops
//! refuse, as for every controller.

pub mod manifest;
mod mlp;

use crate::{Command, Controller, ControllerError, Diagnostic, Measurement, PlantParams, Reference};
use manifest::{Manifest, SCHEMA};
use mlp::Mlp;
use std::path::{Path, PathBuf};
use valveless_env::base::combine;
use valveless_env::error::EnvError;
use valveless_env::observation::{
    ActionMapping, LAYOUT_VERSION, ObservationLayout, Observer, PumpAction, READABLE_LAYOUT_VERSIONS,
};
use valveless_env::task::TaskConfig;

/// Largest max-abs difference allowed between a golden action and the loaded network's.
pub const GOLDEN_TOLERANCE: f32 = 1e-5;
/// File name of the manifest inside an export directory.
pub const MANIFEST_FILE: &str = "manifest.json";
/// File name of the tensors inside an export directory.
pub const TENSORS_FILE: &str = "policy.safetensors";

/// A loaded, validated policy export: observation → action.
#[derive(Clone, Debug)]
pub struct Policy {
    dir: PathBuf,
    manifest: Manifest,
    mlp: Mlp,
}

impl Policy {
    /// Loads and validates the export in `dir` (see the module docs); the golden vectors are
    /// reproduced before it returns.
    pub fn load(dir: impl AsRef<Path>) -> Result<Self, ControllerError> {
        let dir = dir.as_ref();
        let manifest_path = dir.join(MANIFEST_FILE);
        let invalid = |path: &Path| {
            let path = path.to_path_buf();
            move |message: String| ControllerError::InvalidPolicy { path, message }
        };
        let manifest = read_manifest(&manifest_path).map_err(invalid(&manifest_path))?;
        let tensors_path = dir.join(TENSORS_FILE);
        let bytes = std::fs::read(&tensors_path).map_err(|e| invalid(&tensors_path)(format!("cannot read: {e}")))?;
        let mlp = Mlp::from_safetensors(
            &bytes,
            &manifest.network,
            manifest.action.squash,
            manifest.normalization.as_ref(),
        )
        .map_err(invalid(&tensors_path))?;
        let mut policy = Self {
            dir: dir.to_path_buf(),
            manifest,
            mlp,
        };
        policy.check_golden().map_err(invalid(&manifest_path))?;
        Ok(policy)
    }

    /// The export directory, as given to [`Policy::load`].
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The observation layout the policy reads.
    pub fn layout(&self) -> ObservationLayout {
        self.manifest.observation.layout
    }

    /// The mapping of its action to a [`Command`].
    pub fn actions(&self) -> ActionMapping {
        ActionMapping {
            pump_action: self.manifest.action.pump_action,
            valve_actions: self.manifest.action.valve_actions,
            correction_limit_ma: self.manifest.action.correction_limit_ma.unwrap_or(0.0),
        }
    }

    /// The classical controller the policy runs beside (its manifest's `base`), if any.
    pub fn base(&self) -> Option<&str> {
        self.manifest.base.as_deref()
    }

    /// Number of observation entries.
    pub fn observation_size(&self) -> usize {
        self.layout().size()
    }

    /// Number of action entries (1 or 3).
    pub fn action_size(&self) -> usize {
        self.actions().size()
    }

    /// The action (entries in [−1, 1], or NaN where the observation had a NaN) for a raw
    /// observation of [`Policy::observation_size`] entries. Allocates nothing.
    pub fn act(&mut self, observation: &[f32]) -> Result<&[f32], ControllerError> {
        let expected = self.observation_size();
        if observation.len() != expected {
            return Err(ControllerError::ObservationSize {
                policy: self.dir.display().to_string(),
                expected,
                got: observation.len(),
            });
        }
        Ok(self.mlp.forward(observation))
    }

    fn check_golden(&mut self) -> Result<(), String> {
        for (k, golden) in self.manifest.golden.iter().enumerate() {
            let action = self.mlp.forward(&golden.observation);
            let difference = action
                .iter()
                .zip(&golden.action)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, |worst, d| if d > worst || d.is_nan() { d } else { worst });
            if difference.is_nan() || difference > GOLDEN_TOLERANCE {
                return Err(format!(
                    "`golden[{k}]`: the network gives {action:?} where the manifest has {:?}: \
                     max abs difference {difference:.3e} > {GOLDEN_TOLERANCE:e}",
                    golden.action
                ));
            }
        }
        Ok(())
    }
}

/// The `base` named by the manifest in `dir`, read without validating the export (for labels:
/// the leaderboard names a residual policy's base); `None` if there is none or the manifest
/// cannot be read.
pub fn declared_base(dir: impl AsRef<Path>) -> Option<String> {
    let text = std::fs::read(dir.as_ref().join(MANIFEST_FILE)).ok()?;
    let value: serde_json::Value = serde_json::from_slice(&text).ok()?;
    value.get("base")?.as_str().map(String::from)
}

/// Reads and validates the manifest (everything but the tensors and the golden actions).
fn read_manifest(path: &Path) -> Result<Manifest, String> {
    let text = std::fs::read(path).map_err(|e| format!("cannot read: {e}"))?;
    let value: serde_json::Value = serde_json::from_slice(&text).map_err(|e| json_error(&text, &e))?;
    match value.get("schema") {
        Some(serde_json::Value::String(s)) if s == SCHEMA => {}
        Some(other) => return Err(format!("`schema` = {other}: this build reads \"{SCHEMA}\"")),
        None => return Err(format!("`schema` is missing: this build reads \"{SCHEMA}\"")),
    }
    let manifest: Manifest = serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        if path == "." {
            e.into_inner().to_string()
        } else {
            format!("`{path}`: {}", e.into_inner())
        }
    })?;
    validate(&manifest)?;
    Ok(manifest)
}

/// The parser's message, and what it means when it stopped at a non-finite number, which
/// Python's `json.dumps` writes (`NaN`, `Infinity`) but JSON has not.
fn json_error(text: &[u8], e: &serde_json::Error) -> String {
    let line_start: usize = text
        .split(|&b| b == b'\n')
        .take(e.line().saturating_sub(1))
        .map(|line| line.len() + 1)
        .sum();
    let offset = (line_start + e.column().saturating_sub(1)).min(text.len());
    let token = ["NaN", "-Infinity", "Infinity"]
        .into_iter()
        .find(|t| text[offset..].starts_with(t.as_bytes()) || text[..offset].ends_with(t.as_bytes()));
    let Some(token) = token else {
        return format!("not valid JSON: {e}");
    };
    // The key of the object or array holding the number: the last `"key":` before it.
    let before = String::from_utf8_lossy(&text[..offset]);
    let key = before
        .rfind("\":")
        .and_then(|end| before[..end].rfind('"').map(|start| &before[start + 1..end]));
    let within = key.map(|k| format!(" (in `{k}`)")).unwrap_or_default();
    format!(
        "not valid JSON: `{token}` at line {} column {}{within}: every number of an export must be finite",
        e.line(),
        e.column()
    )
}

/// The checks of the module docs that need only the manifest.
fn validate(m: &Manifest) -> Result<(), String> {
    let o = &m.observation;
    if !READABLE_LAYOUT_VERSIONS.contains(&o.layout_version) {
        return Err(format!(
            "`observation.layout_version` = {}: this build reads layout versions {READABLE_LAYOUT_VERSIONS:?}",
            o.layout_version
        ));
    }
    let layout = o.layout;
    if o.layout_version < LAYOUT_VERSION && !layout.is_version_2() {
        return Err(format!(
            "`observation.layout_version` = {}: a layout with command or position history or a base \
             command is of version {LAYOUT_VERSION}",
            o.layout_version
        ));
    }
    if layout.base_command != m.base.is_some() {
        return Err(format!(
            "`observation.layout.base_command` = {} but `base` = {:?}: a policy with a base observes its \
             command, and only then",
            layout.base_command, m.base
        ));
    }
    let a = &m.action;
    let correction = a.pump_action == PumpAction::Correction;
    match (correction, a.correction_limit_ma, &m.base) {
        (true, _, None) => {
            return Err("`action.pump_action` = \"correction\" corrects a base controller: `base` is missing".into());
        }
        (true, None, _) => {
            return Err("`action.pump_action` = \"correction\" needs `action.correction_limit_ma`".into());
        }
        (false, Some(limit), _) => {
            return Err(format!(
                "`action.correction_limit_ma` = {limit}: only a \"correction\" pump action has one"
            ));
        }
        _ => {}
    }
    // The task's own rule for a layout (preview and history bounds, the base, the correction
    // limit), so a policy accepts what a task does.
    TaskConfig {
        preview_steps: layout.preview_steps,
        preview_stride: layout.preview_stride,
        valve_actions: layout.valve_actions,
        command_history: layout.command_history,
        position_history: layout.position_history,
        pump_action: a.pump_action,
        base: m.base.clone(),
        correction_limit_ma: a
            .correction_limit_ma
            .unwrap_or(valveless_env::task::DEFAULT_CORRECTION_LIMIT_MA),
        ..Default::default()
    }
    .validate()
    .map_err(|e| match e {
        EnvError::InvalidValue {
            field, value, reason, ..
        } if field == "base" || field == "correction_limit_ma" || field == "pump_action" => {
            let place = match field.as_str() {
                "base" => "base".to_string(),
                other => format!("action.{other}"),
            };
            format!("`{place}` = {value}: {reason}")
        }
        EnvError::InvalidValue {
            field, value, reason, ..
        } => format!("`observation.layout.{field}` = {value}: {reason}"),
        other => format!("`observation.layout`: {other}"),
    })?;
    let names: Vec<String> = layout.fields().into_iter().map(|f| f.name).collect();
    if o.fields.len() != names.len() {
        return Err(format!(
            "`observation.fields` has {} names, layout version {} with preview_steps = {}, \
             preview_stride = {}, valve_actions = {}, command_history = {}, position_history = {}, \
             base_command = {} has {}: {}",
            o.fields.len(),
            o.layout_version,
            layout.preview_steps,
            layout.preview_stride,
            layout.valve_actions,
            layout.command_history,
            layout.position_history,
            layout.base_command,
            names.len(),
            names.join(", ")
        ));
    }
    if let Some((k, (got, want))) = o.fields.iter().zip(&names).enumerate().find(|(_, (g, w))| g != w) {
        return Err(format!(
            "`observation.fields[{k}]` = \"{got}\": the layout has \"{want}\" there"
        ));
    }
    if a.valve_actions != layout.valve_actions {
        return Err(format!(
            "`action.valve_actions` = {} but `observation.layout.valve_actions` = {}: a policy that \
             acts on the valves observes its previous valve actions, and only then",
            a.valve_actions, layout.valve_actions
        ));
    }
    if !(m.control_period_s.is_finite() && m.control_period_s > 0.0) {
        return Err(format!(
            "`control_period_s` = {}: must be finite and > 0",
            m.control_period_s
        ));
    }
    let observation_size = layout.size();
    let action_size = if a.valve_actions { 3 } else { 1 };
    check_layers(&m.network.layers, observation_size, action_size)?;
    if let Some(n) = &m.normalization {
        for (field, values) in [("mean", &n.mean), ("var", &n.var)] {
            if values.len() != observation_size {
                return Err(format!(
                    "`normalization.{field}` has {} entries: the observation has {observation_size}",
                    values.len()
                ));
            }
        }
        if let Some((k, v)) = n.mean.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(format!("`normalization.mean[{k}]` = {v}: must be finite"));
        }
        if let Some((k, v)) = n.var.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v >= 0.0)) {
            return Err(format!("`normalization.var[{k}]` = {v}: must be finite and ≥ 0"));
        }
        if !(n.epsilon.is_finite() && n.epsilon >= 0.0) {
            return Err(format!(
                "`normalization.epsilon` = {}: must be finite and ≥ 0",
                n.epsilon
            ));
        }
        if let Some((k, v)) = n.var.iter().enumerate().find(|(_, v)| **v + n.epsilon <= 0.0) {
            return Err(format!(
                "`normalization.var[{k}]` = {v} with `normalization.epsilon` = {}: var + epsilon must be > 0",
                n.epsilon
            ));
        }
        if !(n.clip.is_finite() && n.clip > 0.0) {
            return Err(format!("`normalization.clip` = {}: must be finite and > 0", n.clip));
        }
    }
    if m.golden.is_empty() {
        return Err("`golden` is empty: an export carries at least one input → output pair to check".into());
    }
    for (k, g) in m.golden.iter().enumerate() {
        if g.observation.len() != observation_size {
            return Err(format!(
                "`golden[{k}].observation` has {} entries: the observation has {observation_size}",
                g.observation.len()
            ));
        }
        if g.action.len() != action_size {
            return Err(format!(
                "`golden[{k}].action` has {} entries: the action has {action_size}",
                g.action.len()
            ));
        }
        for (field, values) in [("observation", &g.observation), ("action", &g.action)] {
            if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(format!("`golden[{k}].{field}[{i}]` = {v}: must be finite (as f32)"));
            }
        }
    }
    Ok(())
}

/// `network.layers` chains from the observation to the action.
fn check_layers(layers: &[[usize; 2]], observation_size: usize, action_size: usize) -> Result<(), String> {
    let Some(&[first_inputs, _]) = layers.first() else {
        return Err("`network.layers` is empty: the network needs at least its output layer".into());
    };
    if first_inputs != observation_size {
        return Err(format!(
            "`network.layers[0]` = {:?} takes {first_inputs} inputs: the observation has {observation_size}",
            layers[0]
        ));
    }
    for (k, pair) in layers.windows(2).enumerate() {
        if pair[1][0] != pair[0][1] {
            return Err(format!(
                "`network.layers[{}]` = {:?} takes {} inputs but `network.layers[{k}]` = {:?} gives {}",
                k + 1,
                pair[1],
                pair[1][0],
                pair[0],
                pair[0][1]
            ));
        }
    }
    if let Some((k, layer)) = layers.iter().enumerate().find(|(_, l)| l[1] == 0) {
        return Err(format!(
            "`network.layers[{k}]` = {layer:?}: a layer needs at least one output"
        ));
    }
    let last = layers.len() - 1;
    if layers[last][1] != action_size {
        return Err(format!(
            "`network.layers[{last}]` = {:?} gives {} outputs: the action has {action_size} (`action.valve_actions`)",
            layers[last], layers[last][1]
        ));
    }
    Ok(())
}

/// A [`Policy`] behind the [`Controller`] trait; see the module docs for one period.
pub struct PolicyController {
    spec: String,
    policy: Policy,
    prior: PlantParams,
    mapping: ActionMapping,
    /// The classical controller of the manifest's `base`, run before the network each period.
    base: Option<Box<dyn Controller>>,
    /// The observer and the period it was built for (`None` after a reset).
    observer: Option<(Observer, f64)>,
    observation: Vec<f32>,
    action: [f32; 3],
}

impl PolicyController {
    /// The controller of the export in `dir` (its name is `policy:<dir>`, `dir` as given) for
    /// the nominal plant `prior`.
    pub fn load(dir: &str, prior: &PlantParams) -> Result<Self, ControllerError> {
        Self::new(dir, Policy::load(dir)?, prior)
    }

    /// The controller of a loaded `policy`, named `policy:<dir>`, with its base controller
    /// built for `prior`.
    pub fn new(dir: &str, policy: Policy, prior: &PlantParams) -> Result<Self, ControllerError> {
        let base = match policy.base() {
            Some(spec) => Some(
                crate::registry::make(spec, prior, &serde_json::Value::Null).map_err(|e| {
                    ControllerError::InvalidPolicy {
                        path: policy.dir.join(MANIFEST_FILE),
                        message: format!("`base` = {spec:?}: {e}"),
                    }
                })?,
            ),
            None => None,
        };
        Ok(Self {
            spec: format!("policy:{dir}"),
            observation: vec![0.0; policy.observation_size()],
            mapping: policy.actions(),
            policy,
            prior: *prior,
            base,
            observer: None,
            action: [0.0; 3],
        })
    }

    /// The policy.
    pub fn policy(&self) -> &Policy {
        &self.policy
    }
}

impl Controller for PolicyController {
    fn name(&self) -> String {
        self.spec.clone()
    }

    fn reset(&mut self) {
        self.observer = None;
        self.action = [0.0; 3];
        if let Some(base) = &mut self.base {
            base.reset();
        }
    }

    fn update(&mut self, measurement: &Measurement, reference: &Reference, dt_s: f64) -> Command {
        self.update_with_preview(measurement, reference, &[], dt_s)
    }

    fn preview_periods(&self) -> usize {
        let base = self.base.as_ref().map_or(0, |b| b.preview_periods());
        self.policy.layout().preview_periods().max(base)
    }

    fn update_with_preview(
        &mut self,
        measurement: &Measurement,
        reference: &Reference,
        preview: &[Reference],
        dt_s: f64,
    ) -> Command {
        let layout = self.policy.layout();
        let observer = match &mut self.observer {
            Some((observer, period_s)) if *period_s == dt_s => observer,
            slot => &mut slot.insert((Observer::new(layout, dt_s), dt_s)).0,
        };
        observer.sense(measurement, reference);
        let base = self.base.as_mut().map(|base| {
            let own = base.preview_periods().min(preview.len());
            base.update_with_preview(measurement, reference, &preview[..own], dt_s)
        });
        let i_max = self.prior.pump.max_current_ma;
        if let Some(base) = &base {
            observer.set_base_command(base.pump_current_ma / i_max);
        }
        observer.write(measurement, reference, preview, &mut self.observation);
        let n = self.mapping.size();
        let action = self.policy.mlp.forward(&self.observation);
        self.action[..n].copy_from_slice(action);
        let mut taken = [0.0; 3];
        for (slot, &a) in taken.iter_mut().zip(&self.action[..n]) {
            *slot = f64::from(a).clamp(-1.0, 1.0);
        }
        let own = self.mapping.command(&self.action[..n], &self.prior);
        let command = match &base {
            Some(base) => combine(base, &own),
            None => own,
        };
        observer.acted(&taken[..n], command.pump_current_ma / i_max);
        command
    }

    fn config(&self) -> serde_json::Value {
        let m = &self.policy.manifest;
        serde_json::json!({
            "dir": self.policy.dir.display().to_string(),
            "name": m.name,
            "algorithm": m.algorithm,
            "schema": m.schema,
            "layout_version": m.observation.layout_version,
            "control_period_s": m.control_period_s,
            "base": m.base,
        })
    }

    fn diagnostics(&self, out: &mut Vec<Diagnostic>) {
        if let Some(base) = &self.base {
            base.diagnostics(out);
        }
        out.push(("pump_action", f64::from(self.action[0])));
        if self.mapping.valve_actions {
            out.push(("valve_a_action", f64::from(self.action[1])));
            out.push(("valve_b_action", f64::from(self.action[2])));
        }
    }
}
