//! BatchNorm2d with the two behaviours the original shows at inference (spec `model.md` §11).

use crate::nn::ops::norm::{batch_norm_fused, Statistics};
use candle_core::{DType, Result, Tensor};
use candle_nn::VarBuilder;

/// Which statistics the semantic stream's `Up` BatchNorms use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum BnMode {
    /// "Mode A": the statistics of the current call (mean and biased variance over N×H×W),
    /// as the original's `act()` computes (it never switches to eval mode).
    Batch,
    /// "Mode B": the running statistics stored in the checkpoint (eval mode).
    Running,
}

/// An affine BatchNorm2d (eps 1e-5) with its running statistics.
#[derive(Debug, Clone)]
pub struct BatchNorm2d {
    weight: Tensor,
    bias: Tensor,
    running_mean: Tensor,
    running_var: Tensor,
    eps: f64,
}

impl BatchNorm2d {
    /// Loads `weight`, `bias`, `running_mean`, `running_var` (`num_batches_tracked`, an
    /// integer counter, is never read).
    pub fn load(vb: VarBuilder, c: usize) -> Result<Self> {
        Ok(Self {
            weight: vb.get(c, "weight")?,
            bias: vb.get(c, "bias")?,
            running_mean: vb.get(c, "running_mean")?,
            running_var: vb.get(c, "running_var")?,
            eps: 1e-5,
        })
    }

    /// A layer from its four tensors (eps 1e-5).
    pub fn from_parts(
        weight: Tensor,
        bias: Tensor,
        running_mean: Tensor,
        running_var: Tensor,
    ) -> Self {
        Self {
            weight,
            bias,
            running_mean,
            running_var,
            eps: 1e-5,
        }
    }

    /// Normalises `x [N, C, H, W]` with the statistics `mode` selects.
    pub fn forward(&self, x: &Tensor, mode: BnMode) -> Result<Tensor> {
        self.forward_grouped(x, mode, 1)
    }

    /// `relu?(self.forward_grouped(x, mode, groups))`. While training (gradients tracked, on
    /// the CPU in f32) this is one fused op with its own backward ([`crate::nn::ops::norm`]), the
    /// same values within float rounding; otherwise candle's operations.
    pub fn forward_grouped_relu(
        &self,
        x: &Tensor,
        mode: BnMode,
        groups: usize,
        relu: bool,
    ) -> Result<Tensor> {
        let tracked = x.track_op() || self.weight.track_op() || self.bias.track_op();
        if tracked
            && crate::nn::ops::switch::fused_ops_on()
            && x.device().is_cpu()
            && x.dtype() == DType::F32
        {
            let stats = match mode {
                BnMode::Batch => Statistics::Batch { groups },
                BnMode::Running => Statistics::Running {
                    mean: self.running_mean.to_dtype(DType::F32)?.to_vec1()?,
                    var: self.running_var.to_dtype(DType::F32)?.to_vec1()?,
                },
            };
            return batch_norm_fused(x, &self.weight, &self.bias, stats, self.eps, relu);
        }
        let y = self.forward_grouped_unfused(x, mode, groups)?;
        if relu {
            y.relu()
        } else {
            Ok(y)
        }
    }

    /// As [`Self::forward`] for a batch of `groups` independent samples, each owning `N/groups`
    /// consecutive entries of `x` (one image, or the R crops of one pick). In batch-statistics
    /// mode each sample is normalised with its own statistics, over its entries × H × W: a batch
    /// of B samples gives every sample exactly what a call on that sample alone would.
    /// `groups == 1` is PyTorch's BatchNorm over the whole of N × H × W.
    pub fn forward_grouped(&self, x: &Tensor, mode: BnMode, groups: usize) -> Result<Tensor> {
        self.forward_grouped_relu(x, mode, groups, false)
    }

    /// [`Self::forward_grouped`] as candle's operations, whether or not gradients are tracked.
    pub fn forward_grouped_unfused(
        &self,
        x: &Tensor,
        mode: BnMode,
        groups: usize,
    ) -> Result<Tensor> {
        match mode {
            BnMode::Running => {
                self.normalise(x, &self.running_mean.clone(), &self.running_var.clone())
            }
            BnMode::Batch if groups <= 1 => {
                let (mean, var) = batch_statistics(x)?;
                self.normalise(x, &mean, &var)
            }
            BnMode::Batch => {
                let (n, c, h, w) = x.dims4()?;
                if n % groups != 0 {
                    candle_core::bail!("BatchNorm: {n} entries cannot form {groups} groups");
                }
                let per = n / groups;
                // [G, per, C, H·W] → per-(group, channel) statistics over per × H × W.
                let xg = x.reshape((groups, per, c, h * w))?;
                let x64 = xg
                    .to_dtype(DType::F64)?
                    .transpose(1, 2)?
                    .contiguous()?
                    .reshape((groups, c, per * h * w))?;
                let mean = x64.mean_keepdim(2)?;
                let var = x64.broadcast_sub(&mean)?.sqr()?.mean(2)?;
                let (mean, var) = (
                    mean.squeeze(2)?.to_dtype(x.dtype())?,
                    var.to_dtype(x.dtype())?,
                );
                let scale = self
                    .weight
                    .unsqueeze(0)?
                    .broadcast_div(&(var + self.eps)?.sqrt()?)?;
                let shift = self.bias.unsqueeze(0)?.broadcast_sub(&(mean * &scale)?)?;
                xg.broadcast_mul(&scale.reshape((groups, 1, c, 1))?)?
                    .broadcast_add(&shift.reshape((groups, 1, c, 1))?)?
                    .reshape((n, c, h, w))
            }
        }
    }

    /// `x` normalised with the given per-channel mean and variance, then scaled and shifted.
    pub fn normalise(&self, x: &Tensor, mean: &Tensor, var: &Tensor) -> Result<Tensor> {
        let c = self.weight.dim(0)?;
        let scale = (self.weight.clone() / (var + self.eps)?.sqrt()?)?;
        let shift = (&self.bias - (mean * &scale)?)?;
        x.broadcast_mul(&scale.reshape((1, c, 1, 1))?)?
            .broadcast_add(&shift.reshape((1, c, 1, 1))?)
    }
}

/// Per-channel mean and biased variance of `x [N, C, H, W]` over N×H×W (differentiable),
/// accumulated in float64 as PyTorch's CPU kernel does.
pub fn batch_statistics(x: &Tensor) -> Result<(Tensor, Tensor)> {
    let x64 = x
        .to_dtype(DType::F64)?
        .transpose(0, 1)?
        .contiguous()?
        .flatten_from(1)?;
    let mean = x64.mean(1)?;
    let var = x64.broadcast_sub(&mean.unsqueeze(1)?)?.sqr()?.mean(1)?;
    Ok((mean.to_dtype(x.dtype())?, var.to_dtype(x.dtype())?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn batch_mode_normalises_each_channel_over_n_h_w() {
        let dev = Device::Cpu;
        let bn = BatchNorm2d {
            weight: Tensor::new(&[1f32, 2.0], &dev).unwrap(),
            bias: Tensor::new(&[0f32, 1.0], &dev).unwrap(),
            running_mean: Tensor::new(&[0f32, 0.0], &dev).unwrap(),
            running_var: Tensor::new(&[1f32, 1.0], &dev).unwrap(),
            eps: 0.0,
        };
        // channel 0 values {0, 2, 4, 6} over N=2, H=1, W=2: mean 3, biased var 5.
        let x = Tensor::new(
            &[[[[0f32, 2.0]], [[1.0, 1.0]]], [[[4.0, 6.0]], [[1.0, 1.0]]]],
            &dev,
        )
        .unwrap();
        let y = bn.forward(&x, BnMode::Batch).unwrap();
        let v = y.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!((v[0] + 3.0 / 5f32.sqrt()).abs() < 1e-6);
        let yr = bn
            .forward(&x, BnMode::Running)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert_eq!(yr[0], 0.0);
        assert_eq!(yr[2], 3.0);
    }

    #[test]
    fn grouped_batch_statistics_equal_separate_calls() {
        let dev = Device::Cpu;
        let bn = BatchNorm2d {
            weight: Tensor::new(&[1.5f32, 0.5, 2.0], &dev).unwrap(),
            bias: Tensor::new(&[0.1f32, -1.0, 0.3], &dev).unwrap(),
            running_mean: Tensor::zeros(3, DType::F32, &dev).unwrap(),
            running_var: Tensor::ones(3, DType::F32, &dev).unwrap(),
            eps: 1e-5,
        };
        let v: Vec<f32> = (0..6 * 3 * 4 * 5)
            .map(|i| ((i * 37 % 101) as f32 / 13.0).sin() * (1.0 + (i % 7) as f32))
            .collect();
        let x = Tensor::from_vec(v, (6, 3, 4, 5), &dev).unwrap();
        // Three samples of two entries each.
        let grouped = bn.forward_grouped(&x, BnMode::Batch, 3).unwrap();
        for g in 0..3 {
            let alone = bn
                .forward(&x.narrow(0, 2 * g, 2).unwrap(), BnMode::Batch)
                .unwrap();
            let d = crate::nn::compare::max_abs_diff(&grouped.narrow(0, 2 * g, 2).unwrap(), &alone)
                .unwrap();
            assert!(d < 1e-5, "group {g}: {d}");
        }
        // One group is the plain BatchNorm; groups must divide N.
        let one = bn.forward_grouped(&x, BnMode::Batch, 1).unwrap();
        let plain = bn.forward(&x, BnMode::Batch).unwrap();
        assert_eq!(crate::nn::compare::max_abs_diff(&one, &plain).unwrap(), 0.0);
        assert!(bn.forward_grouped(&x, BnMode::Batch, 4).is_err());
        // Grouped statistics differ from whole-batch ones (the test can fail).
        let d = crate::nn::compare::max_abs_diff(&grouped, &plain).unwrap();
        assert!(d > 1e-3, "{d}");
    }
}
