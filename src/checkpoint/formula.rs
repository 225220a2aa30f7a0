//! The deterministic "formula weights" of the parity fixtures (`tests/fixtures/parity/README.md`):
//! every tensor is a pure function of its state-dict key, so the original's outputs can be
//! reproduced without shipping a weight file.

use candle_core::{DType, Device, Result, Shape, Tensor};
use std::sync::Mutex;

/// FNV-1a 64-bit hash of a key's UTF-8 bytes: the per-tensor seed.
pub fn fnv1a64(name: &str) -> u64 {
    fnv1a64_bytes(name.as_bytes())
}

/// 64-bit FNV-1a of bytes ([`fnv1a64`] of a name is that of its UTF-8 bytes).
pub fn fnv1a64_bytes(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

fn splitmix(seed: u64, index: u64) -> u64 {
    let x = seed.wrapping_add(index).wrapping_add(0x9E3779B97F4A7C15);
    let mut z = x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
    z ^ (z >> 31)
}

/// The value of element `index` (row-major) of tensor `name` with shape `dims`.
pub fn formula_value(name: &str, dims: &[usize], index: u64) -> f32 {
    formula_value_seeded(fnv1a64(name), name, dims, index)
}

fn formula_value_seeded(seed: u64, name: &str, dims: &[usize], index: u64) -> f32 {
    let z = splitmix(seed, index);
    let u = (z >> 40) as f32 * (1.0f32 / 16_777_216.0);
    let v = 2.0f32 * u - 1.0f32;
    if dims.len() >= 2 {
        let numel: usize = dims.iter().product();
        let fan_in = numel / dims[0];
        let s = (3.0f64 / fan_in as f64).sqrt() as f32;
        v * s
    } else if name.ends_with("running_var") {
        1.0f32 + 0.5f32 * u
    } else if name.ends_with("running_mean") {
        0.1f32 * v
    } else if name.ends_with("weight") {
        1.0f32 + 0.1f32 * v
    } else {
        0.1f32 * v
    }
}

/// The whole tensor `name` of shape `dims`, as f32 values in row-major order.
pub fn formula_tensor(name: &str, dims: &[usize]) -> Vec<f32> {
    let seed = fnv1a64(name);
    let n: usize = dims.iter().product();
    (0..n as u64)
        .map(|i| formula_value_seeded(seed, name, dims, i))
        .collect()
}

/// A `VarBuilder` backend that creates every requested tensor from the formula and records
/// which keys (with shapes) were asked for, so a model's parameter list can be checked.
#[derive(Default)]
pub struct FormulaBackend {
    requested: Mutex<Vec<(String, Vec<usize>)>>,
}

impl FormulaBackend {
    pub fn new() -> Self {
        Self::default()
    }

    /// The (key, shape) pairs requested so far, in request order (repeats included).
    pub fn requested(&self) -> Vec<(String, Vec<usize>)> {
        self.requested.lock().map(|v| v.clone()).unwrap_or_default()
    }
}

impl candle_nn::var_builder::SimpleBackend for FormulaBackend {
    fn get(
        &self,
        s: Shape,
        name: &str,
        _h: candle_nn::Init,
        dtype: DType,
        dev: &Device,
    ) -> Result<Tensor> {
        let dims = s.dims().to_vec();
        if let Ok(mut r) = self.requested.lock() {
            r.push((name.to_string(), dims.clone()));
        }
        let data = formula_tensor(name, &dims);
        Tensor::from_vec(data, s, dev)?.to_dtype(dtype)
    }

    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> Result<Tensor> {
        candle_core::bail!("formula weights need a shape for {name}")
    }

    fn contains_tensor(&self, _name: &str) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Check triples from the parity README.
    #[test]
    fn check_triples() {
        let cases: &[(&str, &[usize], u64, u32, u64)] = &[
            (
                "attention.attn_stream_one.conv1.0.weight",
                &[64, 6, 3, 3],
                2863,
                0x3e143a4c,
                0x42b4f89119731965,
            ),
            (
                "attention.attn_stream_one.conv1.0.bias",
                &[64],
                19,
                0xbcc95340,
                0xabce69d12bcc90a0,
            ),
            (
                "attention.attn_stream_two.clip_rn50.visual.bn1.running_var",
                &[32],
                21,
                0x3f97a98e,
                0x860d0cd64b96b3ba,
            ),
            (
                "attention.attn_stream_two.clip_rn50.visual.bn1.running_mean",
                &[32],
                12,
                0x3d80a6db,
                0x40cb00d03e032498,
            ),
            (
                "attention.attn_stream_two.clip_rn50.visual.bn1.weight",
                &[32],
                20,
                0x3f866cae,
                0xedb5772186a69df1,
            ),
            (
                "attention.attn_stream_two.clip_rn50.logit_scale",
                &[],
                0,
                0xbd0714aa,
                0x3d67b68727062bf6,
            ),
            (
                "attention.attn_stream_two.clip_rn50.text_projection",
                &[512, 1024],
                294543,
                0x3c2bd036,
                0xd47bcd8c5e22c439,
            ),
            (
                "transport.query_stream_two.lat_fusion6.conv.1.weight",
                &[16, 48, 1, 1],
                158,
                0xbe53b0da,
                0xb820f957bbfa968f,
            ),
        ];
        for (name, dims, idx, bits, seed) in cases {
            assert_eq!(fnv1a64(name), *seed, "seed of {name}");
            assert_eq!(
                formula_value(name, dims, *idx).to_bits(),
                *bits,
                "value of {name}[{idx}]"
            );
        }
    }
}
