//! The actor network on nalgebra: normalization, hidden layers, linear output, squashing.
//!
//! Normalization runs in `f64` and rounds once to `f32`, as stable-baselines3's `VecNormalize`
//! (numpy, float64 statistics) followed by the cast of the policy's float32 input; the layers run
//! in `f32`, as the torch actor does. Each layer is `y = b + W·h` with `W` column-major, so output
//! `i` accumulates `b_i + W_i0·h_0 + W_i1·h_1 + …` in that order.

use super::manifest::{Activation, NetworkSpec, Normalization, Squash};
use nalgebra::{DMatrix, DVector};
use safetensors::{Dtype, SafeTensors};

/// One affine layer and its output buffer.
#[derive(Clone, Debug)]
struct Layer {
    /// `[outputs, inputs]`.
    weight: DMatrix<f32>,
    /// `[outputs]`.
    bias: DVector<f32>,
    /// The layer's last output (after its activation for a hidden layer).
    out: DVector<f32>,
}

/// `x = clamp((o − mean) / std, −clip, clip)` with `std = sqrt(var + epsilon)`.
#[derive(Clone, Debug)]
struct Normalizer {
    mean: Vec<f64>,
    std: Vec<f64>,
    clip: f64,
}

/// Normalization, layers and squashing, with every buffer preallocated.
#[derive(Clone, Debug)]
pub(crate) struct Mlp {
    normalizer: Option<Normalizer>,
    layers: Vec<Layer>,
    activation: Activation,
    squash: Squash,
    /// The network's input (the normalized observation).
    input: DVector<f32>,
}

impl Mlp {
    /// Reads the tensors of `spec` from the bytes of a safetensors file. The normalization
    /// statistics must already be checked; the error names the tensor and what is wrong with it.
    pub(crate) fn from_safetensors(
        bytes: &[u8],
        spec: &NetworkSpec,
        squash: Squash,
        normalization: Option<&Normalization>,
    ) -> Result<Self, String> {
        let tensors = SafeTensors::deserialize(bytes).map_err(|e| format!("not a valid safetensors file: {e}"))?;
        let expected: Vec<String> = (0..spec.layers.len())
            .flat_map(|k| [format!("layers.{k}.weight"), format!("layers.{k}.bias")])
            .collect();
        let mut names = tensors.names();
        names.sort();
        if let Some(stray) = names.iter().find(|n| !expected.iter().any(|e| e == **n)) {
            return Err(format!(
                "tensor `{stray}` is not part of the network: `network.layers` has {} layers, \
                 so the file holds exactly {}",
                spec.layers.len(),
                expected.join(", ")
            ));
        }
        let read = |name: &str, shape: &[usize], layer: usize| -> Result<Vec<f32>, String> {
            let view = tensors.tensor(name).map_err(|_| {
                format!(
                    "tensor `{name}` is missing (`network.layers` has {} layers)",
                    spec.layers.len()
                )
            })?;
            if view.dtype() != Dtype::F32 {
                return Err(format!("tensor `{name}` has dtype {:?}: expected F32", view.dtype()));
            }
            if view.shape() != shape {
                let [inputs, outputs] = spec.layers[layer];
                return Err(format!(
                    "tensor `{name}` has shape {:?}: `network.layers[{layer}]` = [{inputs}, {outputs}] needs {shape:?}",
                    view.shape()
                ));
            }
            let values: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            if let Some(k) = values.iter().position(|v| !v.is_finite()) {
                let at = if shape.len() == 2 {
                    format!("[{}, {}]", k / shape[1], k % shape[1])
                } else {
                    format!("[{k}]")
                };
                return Err(format!(
                    "tensor `{name}`{at} = {}: every entry must be finite",
                    values[k]
                ));
            }
            Ok(values)
        };
        let mut layers = Vec::with_capacity(spec.layers.len());
        for (k, &[inputs, outputs]) in spec.layers.iter().enumerate() {
            let weight = read(&format!("layers.{k}.weight"), &[outputs, inputs], k)?;
            let bias = read(&format!("layers.{k}.bias"), &[outputs], k)?;
            layers.push(Layer {
                weight: DMatrix::from_row_slice(outputs, inputs, &weight),
                bias: DVector::from_vec(bias),
                out: DVector::zeros(outputs),
            });
        }
        let normalizer = normalization.map(|n| Normalizer {
            mean: n.mean.clone(),
            std: n.var.iter().map(|v| (v + n.epsilon).sqrt()).collect(),
            clip: n.clip,
        });
        Ok(Self {
            normalizer,
            activation: spec.activation,
            squash,
            input: DVector::zeros(spec.layers[0][0]),
            layers,
        })
    }

    /// The action for a raw observation of the input size (not checked here). Allocates nothing.
    pub(crate) fn forward(&mut self, observation: &[f32]) -> &[f32] {
        let input = self.input.as_mut_slice();
        match &self.normalizer {
            Some(n) => {
                for (((x, &o), mean), std) in input.iter_mut().zip(observation).zip(&n.mean).zip(&n.std) {
                    *x = ((f64::from(o) - mean) / std).clamp(-n.clip, n.clip) as f32;
                }
            }
            None => input.copy_from_slice(observation),
        }
        let last = self.layers.len() - 1;
        for k in 0..=last {
            let (done, rest) = self.layers.split_at_mut(k);
            let layer = &mut rest[0];
            let h = done.last().map_or(&self.input, |previous| &previous.out);
            layer.out.copy_from(&layer.bias);
            let out = layer.out.as_mut_slice();
            affine(layer.weight.as_slice(), h.as_slice(), out);
            if k < last {
                match self.activation {
                    Activation::Tanh => out.iter_mut().for_each(|v| *v = tanh(*v)),
                    // `v < 0` keeps a NaN a NaN, as torch's relu does.
                    Activation::Relu => out.iter_mut().for_each(|v| {
                        if *v < 0.0 {
                            *v = 0.0;
                        }
                    }),
                }
            } else {
                match self.squash {
                    Squash::Tanh => out.iter_mut().for_each(|v| *v = tanh(*v)),
                    Squash::Clip => out.iter_mut().for_each(|v| *v = v.clamp(-1.0, 1.0)),
                }
            }
        }
        self.layers[last].out.as_slice()
    }
}

/// Rows of `y` kept in registers while a block runs through all columns.
const BLOCK: usize = 16;

/// `y += W·h` for a column-major `W` of `y.len()` rows: `y_i += W_i0·h_0`, then `+= W_i1·h_1`, …
/// This is nalgebra's `gemv` order, bitwise, sixteen rows at a time so that they stay in registers
/// and the block vectorizes; `gemv` itself indexes through runtime strides, which does not.
fn affine(weight: &[f32], h: &[f32], y: &mut [f32]) {
    let rows = y.len();
    let mut blocks = y.chunks_exact_mut(BLOCK);
    for (b, block) in blocks.by_ref().enumerate() {
        let start = b * BLOCK;
        let mut acc = [0.0f32; BLOCK];
        acc.copy_from_slice(block);
        for (column, &h_j) in weight.chunks_exact(rows).zip(h) {
            let w: &[f32; BLOCK] = column[start..start + BLOCK].try_into().expect("a block of rows");
            for (a, &w_i) in acc.iter_mut().zip(w) {
                *a += w_i * h_j;
            }
        }
        block.copy_from_slice(&acc);
    }
    let start = rows - blocks.into_remainder().len();
    for i in start..rows {
        let mut sum = y[i];
        for (column, &h_j) in weight.chunks_exact(rows).zip(h) {
            sum += column[i] * h_j;
        }
        y[i] = sum;
    }
}

/// tanh in f32 within 1 ulp of the rounded value, from +, −, ×, ÷ and bit operations only: it
/// vectorizes over a layer (the C library's `tanhf` is a call per entry) and gives bitwise the
/// same result on every machine (C libraries' `tanhf` differ). The polynomials are Cephes'
/// (S. L. Moshier) `tanhf` and `expf`, in f32:
///
/// ```text
/// |x| ≤ 0.625:  tanh x = x + x·z·P(z),  z = x²
/// |x| > 0.625:  tanh|x| = 1 − 2/(e^(2|x|) + 1),  e^t = 2^n·(1 + r + r²·Q(r)),
///               n = round(t/ln 2), r = t − n·ln 2 (ln 2 split in two parts)
/// ```
///
/// |x| is capped at 10, where tanh rounds to 1 in f32; a NaN stays NaN.
fn tanh(x: f32) -> f32 {
    let a = x.abs();
    let a = if a > 10.0 { 10.0 } else { a };
    let z = a * a;
    let small =
        ((((-5.704_988_7e-3 * z + 2.063_909e-2) * z - 5.373_971_5e-2) * z + 1.333_144_2e-1) * z - 3.333_328e-1) * z * a
            + a;
    let t = 2.0 * a;
    // 1.5·2^23 + t/ln 2 holds round(t/ln 2) in its low mantissa bits (t ≤ 20).
    const ROUND: f32 = 12_582_912.0;
    let k = t * std::f32::consts::LOG2_E + ROUND;
    let n = k - ROUND;
    // ln 2 = 355/512 (the literal rounds to it exactly) − 2.121_944_4e-4, so n·355/512 is exact.
    let r = t - n * 0.693_359_4 - n * -2.121_944_4e-4;
    let q = ((((1.987_569_1e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r + 1.666_666_6e-1)
        * r
        + 0.5;
    let two_to_n = f32::from_bits(k.to_bits().wrapping_sub(ROUND.to_bits()).wrapping_add(127) << 23);
    let large = 1.0 - 2.0 / ((q * (r * r) + r + 1.0) * two_to_n + 1.0);
    (if a > 0.625 { large } else { small }).copysign(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tanh_is_within_one_ulp_of_the_rounded_value_and_odd() {
        let mut worst = 0;
        // Every 61st float in [0, 12], and the odd half.
        for bits in (0..12.0f32.to_bits()).step_by(61) {
            let x = f32::from_bits(bits);
            let exact = f64::from(x).tanh() as f32;
            let ulps = (i64::from(tanh(x).to_bits()) - i64::from(exact.to_bits())).abs();
            worst = worst.max(ulps);
            assert_eq!(tanh(-x), -tanh(x), "{x}");
        }
        assert!(worst <= 1, "{worst} ulp");
        assert_eq!((tanh(f32::INFINITY), tanh(f32::NEG_INFINITY)), (1.0, -1.0));
        assert!(tanh(f32::NAN).is_nan());
        assert_eq!(tanh(1e-30), 1e-30);
    }

    #[test]
    fn the_blocked_product_is_bitwise_nalgebras_gemv() {
        for (rows, cols) in [(64, 64), (64, 14), (1, 64), (3, 64), (40, 7)] {
            let w = DMatrix::from_fn(rows, cols, |i, j| ((i * 31 + j * 17) as f32 * 0.37).sin());
            let h = DVector::from_fn(cols, |j, _| (j as f32 * 0.3).cos());
            let b = DVector::from_fn(rows, |i, _| (i as f32 * 0.7).sin());
            let mut by_gemv = b.clone();
            by_gemv.gemv(1.0, &w, &h, 1.0);
            let mut blocked = b.clone();
            affine(w.as_slice(), h.as_slice(), blocked.as_mut_slice());
            assert_eq!(blocked, by_gemv, "{rows} × {cols}");
        }
    }
}
