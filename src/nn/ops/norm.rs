//! The training BatchNorm: one differentiable op for `relu?(BatchNorm2d(x))` with its own CPU
//! forward and backward, in place of candle's op-by-op graph (a float64 copy, a transpose,
//! two means, a broadcast subtract and square, then a broadcast multiply and add, and the
//! backward of every one of them with a zero-filled gradient buffer each).
//!
//! The statistics are the same as [`crate::nn::layers::norm::BatchNorm2d::forward_grouped`]'s: per sample
//! (group of `N/G` consecutive entries) and channel, the mean and biased variance over the
//! group's entries × H × W, accumulated in float64 (8 interleaved partial sums), computed
//! once in the forward and kept for the backward; or the stored running statistics. The
//! normalisation is then `x · scale + shift` in f32 with `scale = γ / √(σ² + ε)` and
//! `shift = β − μ · scale`, as there.
//!
//! Backward, with the upstream gradient `g` masked by the ReLU and `x̂ = (x − μ) / √(σ² + ε)`:
//! `∂β = Σ g`, `∂γ = Σ g · x̂`, and `∂x = scale · (g − mean(g) − x̂ · mean(g · x̂))` per group and
//! channel with batch statistics (`∂x = scale · g` with running ones, which are constants).

use crate::nn::kernels::cpu_data::{f32s, storage_f32s};
use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};
use std::sync::Mutex;

/// Which statistics normalise the input.
#[derive(Debug, Clone)]
pub enum Statistics {
    /// Each group's own mean and biased variance (training mode).
    Batch { groups: usize },
    /// The stored running mean and variance, one per channel (eval mode).
    Running { mean: Vec<f32>, var: Vec<f32> },
}

/// `relu?(BatchNorm2d(x))` for `x [N, C, H, W]`, `weight`, `bias [C]`, differentiable in all
/// three.
pub fn batch_norm_fused(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    stats: Statistics,
    eps: f64,
    relu: bool,
) -> Result<Tensor> {
    x.contiguous()?.apply_op3(
        &weight.contiguous()?,
        &bias.contiguous()?,
        BatchNormOp {
            stats,
            eps,
            relu,
            kept: Mutex::default(),
        },
    )
}

#[derive(Debug)]
struct BatchNormOp {
    stats: Statistics,
    eps: f64,
    relu: bool,
    /// The forward's statistics, per (group, channel), for the backward (which computes
    /// them again when they are missing).
    kept: Mutex<Vec<(f32, f32)>>,
}

/// `Σ f(v)` over `xs` in float64, in 8 interleaved partial sums (lane `i` takes the values
/// at `i mod 8`) added up at the end: the same value as one running sum up to float64
/// rounding, and a loop whose sums do not wait on each other.
fn lane_sum(xs: &[f32], f: impl Fn(f32) -> f64) -> f64 {
    let mut lanes = [0f64; 8];
    let chunks = xs.chunks_exact(8);
    let rest = chunks.remainder();
    for chunk in chunks {
        for (lane, &v) in lanes.iter_mut().zip(chunk) {
            *lane += f(v);
        }
    }
    for (lane, &v) in lanes.iter_mut().zip(rest) {
        *lane += f(v);
    }
    lanes.iter().sum()
}

/// Sizes of one call: `groups` samples of `per` entries, `c` channels of `hw` values.
#[derive(Debug, Clone, Copy)]
struct Geometry {
    groups: usize,
    per: usize,
    c: usize,
    hw: usize,
}

impl Geometry {
    /// The planes `[H·W]` of group `g`, channel `ch`: their offsets in `x`.
    fn planes(&self, g: usize, ch: usize) -> impl Iterator<Item = usize> + '_ {
        (g * self.per..(g + 1) * self.per).map(move |n| (n * self.c + ch) * self.hw)
    }

    /// Values per (group, channel).
    fn count(&self) -> usize {
        self.per * self.hw
    }
}

impl BatchNormOp {
    fn geometry(&self, x: &[usize], c_param: usize) -> Result<Geometry> {
        let &[n, c, h, w] = x else {
            candle_core::bail!("BatchNorm: input {x:?} must have 4 dimensions");
        };
        if c != c_param {
            candle_core::bail!("BatchNorm: input {x:?} has {c} channels, parameters {c_param}");
        }
        let groups = match &self.stats {
            Statistics::Batch { groups } => (*groups).max(1),
            Statistics::Running { mean, var } => {
                if mean.len() != c || var.len() != c {
                    candle_core::bail!("BatchNorm: running statistics do not have {c} channels");
                }
                1
            }
        };
        if n % groups != 0 {
            candle_core::bail!("BatchNorm: {n} entries cannot form {groups} groups");
        }
        Ok(Geometry {
            groups,
            per: n / groups,
            c,
            hw: h * w,
        })
    }

    /// Per (group, channel), row-major: the mean and variance in f32 (as the op-by-op path
    /// rounds them before use).
    fn statistics(&self, g: &Geometry, x: &[f32]) -> Vec<(f32, f32)> {
        let mut out = Vec::with_capacity(g.groups * g.c);
        for gi in 0..g.groups {
            for ch in 0..g.c {
                match &self.stats {
                    Statistics::Running { mean, var } => out.push((mean[ch], var[ch])),
                    Statistics::Batch { .. } => {
                        let n = g.count() as f64;
                        let sum: f64 = g
                            .planes(gi, ch)
                            .map(|o| lane_sum(&x[o..o + g.hw], |v| v as f64))
                            .sum();
                        let mean = sum / n;
                        let sq: f64 = g
                            .planes(gi, ch)
                            .map(|o| lane_sum(&x[o..o + g.hw], |v| (v as f64 - mean).powi(2)))
                            .sum();
                        out.push((mean as f32, (sq / n) as f32));
                    }
                }
            }
        }
        out
    }

    /// `(scale, shift)` of each (group, channel) from its statistics and the parameters.
    fn affine(&self, stats: &[(f32, f32)], weight: &[f32], bias: &[f32]) -> Vec<(f32, f32)> {
        let c = weight.len();
        stats
            .iter()
            .enumerate()
            .map(|(i, &(mean, var))| {
                let scale = weight[i % c] / (var + self.eps as f32).sqrt();
                (scale, bias[i % c] - mean * scale)
            })
            .collect()
    }
}

impl CustomOp3 for BatchNormOp {
    fn name(&self) -> &'static str {
        "cliport-batch-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, weight, bias) = (f32s(s1, l1)?, f32s(s2, l2)?, f32s(s3, l3)?);
        if weight.len() != bias.len() {
            candle_core::bail!("BatchNorm: {} weights, {} biases", weight.len(), bias.len());
        }
        let g = self.geometry(l1.dims(), weight.len())?;
        let stats = self.statistics(&g, x);
        let affine = self.affine(&stats, weight, bias);
        if let Ok(mut kept) = self.kept.lock() {
            *kept = stats;
        }
        let mut out = vec![0f32; x.len()];
        for gi in 0..g.groups {
            for ch in 0..g.c {
                let (scale, shift) = affine[gi * g.c + ch];
                for o in g.planes(gi, ch) {
                    let (src, dst) = (&x[o..o + g.hw], &mut out[o..o + g.hw]);
                    if self.relu {
                        dst.iter_mut()
                            .zip(src)
                            .for_each(|(d, &v)| *d = (v * scale + shift).max(0.0));
                    } else {
                        dst.iter_mut()
                            .zip(src)
                            .for_each(|(d, &v)| *d = v * scale + shift);
                    }
                }
            }
        }
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        weight: &Tensor,
        bias: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (x_c, w_c, b_c) = (x.contiguous()?, weight.contiguous()?, bias.contiguous()?);
        let (res_c, grad_c) = (res.contiguous()?, grad.contiguous()?);
        let (xs, xl) = x_c.storage_and_layout();
        let (ws, wl) = w_c.storage_and_layout();
        let (bs, bl) = b_c.storage_and_layout();
        let (rs, rl) = res_c.storage_and_layout();
        let (gs, gl) = grad_c.storage_and_layout();
        let (xv, wv, bv) = (
            storage_f32s(&xs, xl)?,
            storage_f32s(&ws, wl)?,
            storage_f32s(&bs, bl)?,
        );
        let (yv, gv) = (storage_f32s(&rs, rl)?, storage_f32s(&gs, gl)?);
        let g = self.geometry(xl.dims(), wv.len())?;
        let kept = self.kept.lock().map(|k| k.clone()).unwrap_or_default();
        let stats = if kept.len() == g.groups * g.c {
            kept
        } else {
            self.statistics(&g, xv)
        };
        let affine = self.affine(&stats, wv, bv);
        let batch = matches!(self.stats, Statistics::Batch { .. });
        let relu = self.relu;
        // The upstream gradient, masked by the ReLU (no gradient where the output is 0).
        let up = move |y: f32, d: f32| -> f64 {
            if relu && y <= 0.0 {
                0.0
            } else {
                d as f64
            }
        };
        let mut gx = vec![0f32; xv.len()];
        let (mut gw, mut gb) = (vec![0f64; g.c], vec![0f64; g.c]);
        let n = g.count() as f64;
        for gi in 0..g.groups {
            for ch in 0..g.c {
                let (mean, var) = stats[gi * g.c + ch];
                let (scale, _) = affine[gi * g.c + ch];
                let (mean, scale) = (mean as f64, scale as f64);
                let inv = 1.0 / (var as f64 + self.eps as f32 as f64).sqrt();
                let (mut sum_g, mut sum_gx) = (0f64, 0f64);
                for o in g.planes(gi, ch) {
                    let r = o..o + g.hw;
                    for ((&x, &y), &d) in xv[r.clone()].iter().zip(&yv[r.clone()]).zip(&gv[r]) {
                        let d = up(y, d);
                        sum_g += d;
                        sum_gx += d * (x as f64 - mean) * inv;
                    }
                }
                gb[ch] += sum_g;
                gw[ch] += sum_gx;
                let (mg, mgx) = if batch {
                    (sum_g / n, sum_gx / n)
                } else {
                    (0.0, 0.0)
                };
                for o in g.planes(gi, ch) {
                    let r = o..o + g.hw;
                    let src = xv[r.clone()].iter().zip(&yv[r.clone()]).zip(&gv[r.clone()]);
                    for (dst, ((&x, &y), &d)) in gx[r].iter_mut().zip(src) {
                        let xhat = (x as f64 - mean) * inv;
                        *dst = (scale * (up(y, d) - mg - xhat * mgx)) as f32;
                    }
                }
            }
        }
        let to_f32 = |v: Vec<f64>| v.into_iter().map(|a| a as f32).collect::<Vec<f32>>();
        Ok((
            Some(Tensor::from_vec(gx, x.shape(), x.device())?),
            Some(Tensor::from_vec(
                to_f32(gw),
                weight.shape(),
                weight.device(),
            )?),
            Some(Tensor::from_vec(to_f32(gb), bias.shape(), bias.device())?),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::compare::assert_same_value_and_gradients;
    use crate::nn::layers::norm::{BatchNorm2d, BnMode};
    use candle_core::{Device, Var};

    fn values(n: usize, seed: u64, offset: f32) -> Vec<f32> {
        (0..n as u64)
            .map(|i| {
                offset + crate::checkpoint::formula_value("t", &[7, 7], seed * 1_000_003 + i) * 3.0
            })
            .collect()
    }

    /// The fused op against candle's op-by-op BatchNorm (+ ReLU), in value and in the
    /// gradients of x, γ and β, for a loss that weights every output differently.
    #[test]
    fn fused_batch_norm_equals_candle_in_value_and_gradient() {
        let dev = Device::Cpu;
        for &(n, c, h, w, groups, running, relu) in &[
            (1, 3, 5, 4, 1, false, true),
            (4, 3, 5, 4, 2, false, true),
            (6, 2, 3, 7, 3, false, false),
            (4, 5, 4, 4, 4, false, true),
            (2, 3, 5, 4, 1, true, true),
            (3, 4, 2, 3, 1, true, false),
        ] {
            let x = Var::from_vec(values(n * c * h * w, 1, 0.7), (n, c, h, w), &dev).unwrap();
            let gamma = Var::from_vec(values(c, 2, 1.0), c, &dev).unwrap();
            let beta = Var::from_vec(values(c, 3, 0.0), c, &dev).unwrap();
            let rm = Tensor::from_vec(values(c, 4, 0.5), c, &dev).unwrap();
            let rv = Tensor::from_vec(values(c, 5, 2.0), c, &dev).unwrap();
            let bn = BatchNorm2d::from_parts(
                gamma.as_tensor().clone(),
                beta.as_tensor().clone(),
                rm.clone(),
                rv.clone(),
            );
            let (stats, mode) = if running {
                (
                    Statistics::Running {
                        mean: rm.to_vec1().unwrap(),
                        var: rv.to_vec1().unwrap(),
                    },
                    BnMode::Running,
                )
            } else {
                (Statistics::Batch { groups }, BnMode::Batch)
            };
            let ours = batch_norm_fused(
                x.as_tensor(),
                gamma.as_tensor(),
                beta.as_tensor(),
                stats,
                1e-5,
                relu,
            )
            .unwrap();
            let theirs = bn
                .forward_grouped_unfused(x.as_tensor(), mode, groups)
                .unwrap();
            let theirs = if relu { theirs.relu().unwrap() } else { theirs };
            let case = format!("n{n} c{c} groups {groups} running {running} relu {relu}");
            let vars = [("x", &x), ("γ", &gamma), ("β", &beta)];
            assert_same_value_and_gradients(&case, &ours, &theirs, 6, &vars);
        }
    }

    #[test]
    fn bad_shapes_are_errors() {
        let dev = Device::Cpu;
        let x = Tensor::zeros((3, 2, 2, 2), candle_core::DType::F32, &dev).unwrap();
        let p = Tensor::ones(2, candle_core::DType::F32, &dev).unwrap();
        let three = Tensor::ones(3, candle_core::DType::F32, &dev).unwrap();
        let batch = |groups| Statistics::Batch { groups };
        assert!(batch_norm_fused(&x, &p, &p, batch(2), 1e-5, false).is_err());
        assert!(batch_norm_fused(&x, &three, &three, batch(1), 1e-5, false).is_err());
        assert!(batch_norm_fused(&x, &p, &three, batch(1), 1e-5, false).is_err());
        let short = Statistics::Running {
            mean: vec![0.0],
            var: vec![1.0],
        };
        assert!(batch_norm_fused(&x, &p, &p, short, 1e-5, false).is_err());
        assert!(batch_norm_fused(&x, &p, &p, batch(3), 1e-5, true).is_ok());
    }
}
