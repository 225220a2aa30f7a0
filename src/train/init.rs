//! Deterministic initial values of parameters, chosen by name and shape, each drawn from its
//! own seeded stream (`seed` mixed with the name's hash), so the order in which a model asks
//! for its tensors does not matter and equal names get equal values.

use crate::checkpoint::fnv1a64;
use candle_core::{Device, Result, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Which family of network a tensor belongs to (the two use different conventions).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InitStyle {
    /// The transporter streams: He-uniform convolutions (±√(6/fan_in)), linear weights at
    /// PyTorch's default ±1/√fan_in, biases zero, norms (1, 0).
    Torch,
    /// OpenAI CLIP's `initialize_parameters` (token embedding N(0, 0.02), positional
    /// N(0, 0.01), projections N(0, width^−½), logit scale ln(1/0.07)); He-uniform
    /// convolutions for the image tower (its BatchNorms are folded, so nothing renormalises).
    Clip,
}

/// A buffer that is never trained (BatchNorm running statistics).
pub fn is_buffer(name: &str) -> bool {
    name.ends_with("running_mean")
        || name.ends_with("running_var")
        || name.ends_with("num_batches_tracked")
}

/// The initial value of `name` with `shape`.
pub fn init_tensor(name: &str, shape: &[usize], seed: u64, style: InitStyle) -> Result<Tensor> {
    let dev = &Device::Cpu;
    let n: usize = shape.iter().product();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ fnv1a64(name));
    let fill = |v: f32| Tensor::full(v, shape, dev);
    if name.ends_with("running_var") {
        return fill(1.0);
    }
    if name.ends_with("running_mean") || name.ends_with("num_batches_tracked") {
        return fill(0.0);
    }
    if name.ends_with("logit_scale") {
        return fill((1.0f32 / 0.07).ln());
    }
    if shape.len() <= 1 {
        let last = name.rsplit('.').next().unwrap_or("");
        return fill(if last == "weight" { 1.0 } else { 0.0 });
    }
    let fan_in: usize = shape[1..].iter().product();
    let values: Vec<f32> = match style {
        InitStyle::Clip if name.ends_with("token_embedding.weight") => normal(&mut rng, n, 0.02),
        InitStyle::Clip if name.ends_with("attnpool.positional_embedding") => {
            normal(&mut rng, n, (shape[1] as f32).powf(-0.5))
        }
        InitStyle::Clip if name.ends_with("positional_embedding") => normal(&mut rng, n, 0.01),
        InitStyle::Clip if name.ends_with("text_projection") => {
            normal(&mut rng, n, (shape[0] as f32).powf(-0.5))
        }
        InitStyle::Clip if shape.len() == 4 => uniform(&mut rng, n, (6.0 / fan_in as f32).sqrt()),
        InitStyle::Clip => normal(&mut rng, n, (fan_in as f32).powf(-0.5)),
        // He-uniform convolutions: the streams have no normalisation before the decoder, and at
        // PyTorch's default (±1/√fan_in) the tiny presets' outputs vanish (pick logits spanning
        // ~4e-5 at init, gradients ~1e-4: nothing learns in a short run).
        // The last convolution of each residual branch (`conv3`) keeps the default scale, so the
        // residual sums do not blow up either (He everywhere: pick logits of ~1e3 at init).
        InitStyle::Torch if shape.len() == 4 && !name.ends_with("conv3.weight") => {
            uniform(&mut rng, n, (6.0 / fan_in as f32).sqrt())
        }
        InitStyle::Torch => uniform(&mut rng, n, 1.0 / (fan_in as f32).sqrt()),
    };
    Tensor::from_vec(values, shape, dev)
}

fn uniform(rng: &mut ChaCha8Rng, n: usize, bound: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-bound..bound)).collect()
}

/// Box–Muller normal samples.
fn normal(rng: &mut ChaCha8Rng, n: usize, std: f32) -> Vec<f32> {
    (0..n)
        .map(|_| {
            let u1: f32 = rng.random_range(f32::EPSILON..1.0);
            let u2: f32 = rng.random();
            std * (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_name_same_values_other_name_other_values() {
        let a = init_tensor("a.fc.weight", &[4, 27], 7, InitStyle::Torch).unwrap();
        let b = init_tensor("a.fc.weight", &[4, 27], 7, InitStyle::Torch).unwrap();
        let c = init_tensor("b.fc.weight", &[4, 27], 7, InitStyle::Torch).unwrap();
        let d = |x: &Tensor, y: &Tensor| {
            (x - y)
                .unwrap()
                .abs()
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        };
        assert_eq!(d(&a, &b), 0.0);
        assert!(d(&a, &c) > 0.0);
        let bound = 1.0 / 27f32.sqrt();
        let m = crate::nn::compare::max_abs(&a).unwrap();
        assert!(m <= bound && m > 0.5 * bound);
    }

    #[test]
    fn norms_and_buffers_start_as_identity() {
        let one = |n: &str| {
            init_tensor(n, &[3], 0, InitStyle::Clip)
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        };
        assert_eq!(one("x.bn1.weight"), vec![1.0; 3]);
        assert_eq!(one("x.bn1.bias"), vec![0.0; 3]);
        assert_eq!(one("x.bn1.running_var"), vec![1.0; 3]);
        assert_eq!(one("x.bn1.running_mean"), vec![0.0; 3]);
        assert!(is_buffer("x.bn1.running_var") && !is_buffer("x.bn1.weight"));
    }
}
