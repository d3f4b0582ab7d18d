//! A test-only writer of policy exports (`manifest.json` + `policy.safetensors`), independent of
//! the loader: the safetensors bytes are laid out by hand and the golden actions come from a
//! plain loop over row-major weights, not from the nalgebra network under test.

#![allow(dead_code)]

use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use valveless_env::observation::{LAYOUT_VERSION, ObservationLayout};

/// A directory under the system's temp dir, removed when dropped.
pub struct TempDir(PathBuf);

impl TempDir {
    /// A new empty directory, unique to this process and call.
    pub fn new(tag: &str) -> Self {
        static COUNT: AtomicUsize = AtomicUsize::new(0);
        let k = COUNT.fetch_add(1, Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("valveless-policy-{}-{k}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).unwrap();
        Self(path)
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        &self.0
    }

    /// Its path as a string (for `policy:<dir>`).
    pub fn str(&self) -> &str {
        self.0.to_str().unwrap()
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A deterministic uniform stream (xorshift64*), so exports need no `rand`.
pub struct Stream(u64);

impl Stream {
    /// A stream from `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    /// Uniform in [−1, 1).
    pub fn unit(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let bits = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11;
        bits as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// One affine layer, weights row-major `[outputs][inputs]`.
#[derive(Clone)]
pub struct Dense {
    pub inputs: usize,
    pub outputs: usize,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

/// An export to write.
#[derive(Clone)]
pub struct Export {
    pub layout: ObservationLayout,
    pub pump_action: &'static str,
    pub activation: &'static str,
    pub squash: &'static str,
    pub layers: Vec<Dense>,
    /// (mean, var), with epsilon 1e-8 and clip 10.
    pub normalization: Option<(Vec<f64>, Vec<f64>)>,
    /// The manifest's `base` (the layout's `base_command` must agree).
    pub base: Option<&'static str>,
    /// `action.correction_limit_ma` (with `pump_action = "correction"`).
    pub correction_limit_ma: Option<f64>,
}

pub const EPSILON: f64 = 1e-8;
pub const CLIP: f64 = 10.0;

impl Export {
    /// Random weights U(−1/√inputs, 1/√inputs) (torch's default range) for `hidden` layers
    /// between the layout's observation and its action, with random normalization statistics.
    pub fn random(layout: ObservationLayout, hidden: &[usize], activation: &'static str, seed: u64) -> Self {
        let mut stream = Stream::new(seed);
        let n_obs = layout.size();
        let n_act = if layout.valve_actions { 3 } else { 1 };
        let dims: Vec<usize> = std::iter::once(n_obs)
            .chain(hidden.iter().copied())
            .chain([n_act])
            .collect();
        let layers = dims
            .windows(2)
            .map(|d| {
                let scale = 1.0 / (d[0] as f64).sqrt();
                Dense {
                    inputs: d[0],
                    outputs: d[1],
                    weight: (0..d[0] * d[1]).map(|_| (scale * stream.unit()) as f32).collect(),
                    bias: (0..d[1]).map(|_| (scale * stream.unit()) as f32).collect(),
                }
            })
            .collect();
        let mean = (0..n_obs).map(|_| 0.3 * stream.unit()).collect();
        let var = (0..n_obs).map(|_| 0.05 + 0.5 * (1.0 + stream.unit())).collect();
        Self {
            layout,
            pump_action: "displacement",
            activation,
            squash: "tanh",
            layers,
            normalization: Some((mean, var)),
            base: None,
            correction_limit_ma: None,
        }
    }

    /// The action by plain loops: normalization in f64 rounded to f32, layers in f32
    /// accumulated `b_i + Σ_j W_ij·h_j` in column order, then the squash.
    pub fn reference_act(&self, observation: &[f32]) -> Vec<f32> {
        let mut h: Vec<f32> = match &self.normalization {
            Some((mean, var)) => observation
                .iter()
                .zip(mean.iter().zip(var))
                .map(|(&o, (m, v))| ((f64::from(o) - m) / (v + EPSILON).sqrt()).clamp(-CLIP, CLIP) as f32)
                .collect(),
            None => observation.to_vec(),
        };
        for (k, layer) in self.layers.iter().enumerate() {
            let mut y = layer.bias.clone();
            for (i, yi) in y.iter_mut().enumerate() {
                for (j, hj) in h.iter().enumerate() {
                    *yi += layer.weight[i * layer.inputs + j] * hj;
                }
            }
            let activation = if k + 1 < self.layers.len() {
                self.activation
            } else {
                self.squash
            };
            for v in &mut y {
                *v = match activation {
                    "tanh" => v.tanh(),
                    "relu" => v.max(0.0),
                    "clip" => v.clamp(-1.0, 1.0),
                    other => panic!("test export: activation {other}"),
                };
            }
            h = y;
        }
        h
    }

    /// Observations a policy meets: every entry in [−1.5, 1.5].
    pub fn sample_observations(&self, count: usize, seed: u64) -> Vec<Vec<f32>> {
        let mut stream = Stream::new(seed);
        (0..count)
            .map(|_| (0..self.layout.size()).map(|_| (1.5 * stream.unit()) as f32).collect())
            .collect()
    }

    /// The manifest, with golden actions from [`Export::reference_act`] on 4 sample observations.
    pub fn manifest(&self) -> Value {
        let golden: Vec<Value> = self
            .sample_observations(4, 99)
            .into_iter()
            .map(|o| json!({"action": self.reference_act(&o), "observation": o}))
            .collect();
        let fields: Vec<String> = self.layout.fields().into_iter().map(|f| f.name).collect();
        let layers: Vec<[usize; 2]> = self.layers.iter().map(|l| [l.inputs, l.outputs]).collect();
        json!({
            "schema": "valveless.policy/1",
            "name": "test-policy",
            "algorithm": "sac",
            "observation": {
                "layout_version": LAYOUT_VERSION,
                "layout": self.layout,
                "fields": fields,
            },
            "normalization": self.normalization.as_ref().map(|(mean, var)| json!({
                "mean": mean, "var": var, "epsilon": EPSILON, "clip": CLIP,
            })),
            "network": {"activation": self.activation, "layers": layers},
            "base": self.base,
            "action": {
                "pump_action": self.pump_action,
                "valve_actions": self.layout.valve_actions,
                "correction_limit_ma": self.correction_limit_ma,
                "squash": self.squash,
            },
            "control_period_s": 0.02,
            "training": {"seed": 1, "timesteps": 0, "note": "written by controllers/tests/common/export.rs"},
            "golden": golden,
        })
    }

    /// The network's tensors.
    pub fn tensors(&self) -> Vec<Tensor> {
        self.layers
            .iter()
            .enumerate()
            .flat_map(|(k, l)| {
                [
                    Tensor::f32(&format!("layers.{k}.weight"), &[l.outputs, l.inputs], &l.weight),
                    Tensor::f32(&format!("layers.{k}.bias"), &[l.outputs], &l.bias),
                ]
            })
            .collect()
    }

    /// Writes both files into `dir`.
    pub fn write(&self, dir: &Path) {
        write_manifest(dir, &self.manifest());
        write_safetensors(dir, &self.tensors());
    }
}

/// One tensor of a safetensors file.
#[derive(Clone)]
pub struct Tensor {
    pub name: String,
    pub dtype: &'static str,
    pub shape: Vec<usize>,
    pub data: Vec<u8>,
}

impl Tensor {
    /// A float32 little-endian tensor.
    pub fn f32(name: &str, shape: &[usize], values: &[f32]) -> Self {
        Self {
            name: name.into(),
            dtype: "F32",
            shape: shape.to_vec(),
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }
}

/// Writes `manifest.json`.
pub fn write_manifest(dir: &Path, manifest: &Value) {
    std::fs::write(
        dir.join("manifest.json"),
        serde_json::to_string_pretty(manifest).unwrap(),
    )
    .unwrap();
}

/// Writes `policy.safetensors`: an 8-byte little-endian header length, the JSON header (padded
/// with spaces to a multiple of 8, as the reference writer does), then the data in order.
pub fn write_safetensors(dir: &Path, tensors: &[Tensor]) {
    let mut header = serde_json::Map::new();
    header.insert("__metadata__".into(), json!({"format": "pt"}));
    let mut offset = 0;
    for t in tensors {
        header.insert(
            t.name.clone(),
            json!({"dtype": t.dtype, "shape": t.shape, "data_offsets": [offset, offset + t.data.len()]}),
        );
        offset += t.data.len();
    }
    let mut header = serde_json::to_vec(&Value::Object(header)).unwrap();
    while header.len() % 8 != 0 {
        header.push(b' ');
    }
    let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
    bytes.extend_from_slice(&header);
    for t in tensors {
        bytes.extend_from_slice(&t.data);
    }
    std::fs::write(dir.join("policy.safetensors"), bytes).unwrap();
}
