//! 2-D convolution as used by every stream, with the fast paths that matter on a CPU.
//!
//! candle's CPU `conv2d` goes through a tiled im2col with small GEMMs; for the shapes of this
//! model a 1×1 convolution is simply a matrix product and a 3×3 stride-1 convolution is a
//! matrix product over nine shifted copies of the input. Both fast paths are built from
//! differentiable tensor ops, so training sees the same code as inference.

use candle_core::{Module, Result, Tensor, D};
use candle_nn::VarBuilder;

/// Most elements of the nine-shift matrix (`[B, 9·C_in, H·W]`) built at once; larger inputs
/// are split into batch chunks or row bands so the working set stays small.
const MAX_COLS_ELEMS: usize = 24 << 20;

/// A convolution layer `weight [out, in, k, k]` (+ optional bias), zero padding on every side.
#[derive(Debug, Clone)]
pub struct Conv2d {
    weight: Tensor,
    bias: Option<Tensor>,
    stride: usize,
    padding: usize,
    /// `weight` viewed as `[out, in·k·k]` for the matrix-product paths (no copy).
    w_mat: Tensor,
}

impl Conv2d {
    pub fn new(
        weight: Tensor,
        bias: Option<Tensor>,
        stride: usize,
        padding: usize,
    ) -> Result<Self> {
        let (o, i, kh, kw) = weight.dims4()?;
        // A view in the weight's own (ci, ky, kx) order: no copy of the parameters.
        let w_mat = weight.reshape((o, i * kh * kw))?;
        Ok(Self {
            weight,
            bias,
            stride,
            padding,
            w_mat,
        })
    }

    /// Loads `weight` (and `bias` when `bias` is true) from `vb`.
    pub fn load(
        vb: VarBuilder,
        c_in: usize,
        c_out: usize,
        k: usize,
        stride: usize,
        padding: usize,
        bias: bool,
    ) -> Result<Self> {
        let weight = vb.get((c_out, c_in, k, k), "weight")?;
        let bias = if bias {
            Some(vb.get(c_out, "bias")?)
        } else {
            None
        };
        Self::new(weight, bias, stride, padding)
    }

    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    pub fn out_channels(&self) -> usize {
        self.weight.dim(0).unwrap_or(0)
    }

    fn add_bias(&self, y: Tensor) -> Result<Tensor> {
        match &self.bias {
            Some(b) => y.broadcast_add(&b.reshape((1, b.dim(0)?, 1, 1))?),
            None => Ok(y),
        }
    }

    /// 1×1 (any stride): `[out, in] × [B, in, H·W]`.
    fn forward_1x1(&self, x: &Tensor) -> Result<Tensor> {
        let x = if self.stride > 1 {
            subsample(x, self.stride)?
        } else {
            x.clone()
        };
        let x = if self.padding > 0 {
            x.pad_with_zeros(2, self.padding, self.padding)?
                .pad_with_zeros(3, self.padding, self.padding)?
        } else {
            x
        };
        let (b, c, h, w) = x.dims4()?;
        let o = self.w_mat.dim(0)?;
        let y = self
            .w_mat
            .broadcast_matmul(&x.contiguous()?.reshape((b, c, h * w))?)?;
        y.reshape((b, o, h, w))
    }

    /// k×k stride 1: the k² shifted copies of the padded input stacked on the channel axis,
    /// then one matrix product; split into bands of rows when the copies would be large.
    fn forward_shifted(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let k = self.weight.dim(2)?;
        let p = self.padding;
        let (ho, wo) = (h + 2 * p + 1 - k, w + 2 * p + 1 - k);
        let xp = x.pad_with_zeros(2, p, p)?.pad_with_zeros(3, p, p)?;
        let per_image = k * k * c * ho * wo;
        if b > 1 && per_image * b > MAX_COLS_ELEMS {
            let per_chunk = (MAX_COLS_ELEMS / per_image).max(1);
            let mut outs = Vec::new();
            let mut s = 0;
            while s < b {
                let n = per_chunk.min(b - s);
                outs.push(self.shifted_band(&xp.narrow(0, s, n)?, k, 0, ho, wo)?);
                s += n;
            }
            return Tensor::cat(&outs, 0);
        }
        let rows_per_band = (MAX_COLS_ELEMS / (k * k * c * wo * b).max(1)).clamp(1, ho);
        if rows_per_band >= ho {
            return self.shifted_band(&xp, k, 0, ho, wo);
        }
        let mut outs = Vec::new();
        let mut r = 0;
        while r < ho {
            let n = rows_per_band.min(ho - r);
            outs.push(self.shifted_band(&xp, k, r, n, wo)?);
            r += n;
        }
        Tensor::cat(&outs, 2)
    }

    /// Output rows `r0 .. r0+n` of a stride-1 k×k convolution of the padded input `xp`.
    fn shifted_band(
        &self,
        xp: &Tensor,
        k: usize,
        r0: usize,
        n: usize,
        wo: usize,
    ) -> Result<Tensor> {
        let (b, c, _, _) = xp.dims4()?;
        let mut parts = Vec::with_capacity(k * k);
        for ky in 0..k {
            let rows = xp.narrow(2, r0 + ky, n)?;
            for kx in 0..k {
                parts.push(rows.narrow(3, kx, wo)?.unsqueeze(2)?);
            }
        }
        // [B, C, k·k, n, wo]: the weight's (ci, ky, kx) order.
        let cols = Tensor::cat(&parts, 2)?.reshape((b, c * k * k, n * wo))?;
        let o = self.w_mat.dim(0)?;
        self.w_mat.broadcast_matmul(&cols)?.reshape((b, o, n, wo))
    }
}

/// Every `s`-th row and column starting at 0: the sampling grid of a strided 1×1 convolution.
fn subsample(x: &Tensor, s: usize) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    let (ho, wo) = (h.div_ceil(s), w.div_ceil(s));
    let x = x
        .pad_with_zeros(2, 0, ho * s - h)?
        .pad_with_zeros(3, 0, wo * s - w)?;
    x.reshape((b, c, ho, s, wo, s))?
        .narrow(3, 0, 1)?
        .narrow(5, 0, 1)?
        .reshape((b, c, ho, wo))
}

impl Module for Conv2d {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let k = self.weight.dim(D::Minus1)?;
        let tracked = x.track_op() || self.weight.track_op();
        let plain_1x1 = k == 1 && self.stride == 1 && self.padding == 0;
        let y = if !tracked && !plain_1x1 && x.device().is_cpu() {
            super::im2col::conv2d_im2col(x, &self.w_mat, k, self.stride, self.padding)?
        } else if k == 1 {
            self.forward_1x1(x)?
        } else if self.stride == 1 {
            self.forward_shifted(x)?
        } else {
            x.conv2d(&self.weight, self.padding, self.stride, 1, 1)?
        };
        self.add_bias(y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};

    fn rand(shape: &[usize], seed: u64) -> Tensor {
        let n: usize = shape.iter().product();
        let v: Vec<f32> = (0..n as u64)
            .map(|i| crate::checkpoint::formula_value("t", &[7, 7], seed * 1_000_003 + i))
            .collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    #[test]
    fn fast_paths_match_candle_conv() {
        for &(k, s, p, b, c, o, h, w) in &[
            (3, 1, 1, 1, 5, 4, 9, 7),
            (3, 2, 1, 1, 5, 3, 9, 8),
            (3, 1, 1, 2, 5, 4, 9, 7),
            (1, 1, 0, 2, 5, 4, 9, 7),
            (1, 2, 0, 1, 5, 3, 9, 7),
            (3, 2, 1, 1, 5, 3, 9, 8),
            (3, 1, 1, 40, 3, 2, 6, 5),
        ] {
            let x = rand(&[b, c, h, w], 1);
            let wt = rand(&[o, c, k, k], 2);
            let bias = rand(&[o], 3);
            let conv = Conv2d::new(wt.clone(), Some(bias.clone()), s, p).unwrap();
            let ours = conv.forward(&x).unwrap();
            // The differentiable paths (taken when gradients are tracked).
            let var = candle_core::Var::from_tensor(&wt).unwrap();
            let tracked = Conv2d::new(var.as_tensor().clone(), Some(bias.clone()), s, p).unwrap();
            let ours_tracked = tracked.forward(&x).unwrap();
            let reference = x
                .conv2d(&wt, p, s, 1, 1)
                .unwrap()
                .broadcast_add(&bias.reshape((1, o, 1, 1)).unwrap())
                .unwrap();
            assert_eq!(ours.dims(), reference.dims(), "k{k} s{s}");
            let d = crate::model::compare::max_abs_diff(&ours, &reference).unwrap();
            assert!(d < 1e-5, "k{k} s{s} b{b}: {d}");
            let d = crate::model::compare::max_abs_diff(&ours_tracked, &reference).unwrap();
            assert!(d < 1e-5, "tracked k{k} s{s} b{b}: {d}");
            assert_eq!(ours.dtype(), DType::F32);
        }
    }
}
