//! 2-D convolution as used by every stream, with the fast paths that matter on a CPU.
//!
//! candle's CPU `conv2d` goes through a tiled im2col with small GEMMs. Here inference runs on
//! the kernel [`crate::nn::plan`] picks for the call's shape: Winograd for wide stride-1 3×3
//! layers ([`crate::nn::kernels::winograd`]), the direct kernels for narrow ones, else a banded
//! im2col with one GEMM per band or, for a 1×1 convolution, plain matrix products
//! ([`crate::nn::kernels::im2col`]), the bias added as the result is written. Training uses one
//! fused differentiable op ([`crate::nn::ops::conv`]) that also takes the bias and, through
//! [`Conv2d::forward_relu`], the ReLU.

use crate::nn::kernels::cpu_data::with_f32s;
use crate::nn::kernels::im2col;
use crate::nn::kernels::winograd;
use crate::nn::ops::conv;
use crate::nn::plan::{self, Algorithm, ConvShape, Mode};
use candle_core::{DType, Device, Module, Result, Tensor, D};
use candle_nn::VarBuilder;

/// A convolution layer `weight [out, in, k, k]` (+ optional bias), zero padding on every side.
#[derive(Debug, Clone)]
pub struct Conv2d {
    weight: Tensor,
    bias: Option<Tensor>,
    stride: usize,
    padding: usize,
    /// `weight` viewed as `[out, in·k·k]` for the matrix-product paths (no copy).
    w_mat: Tensor,
    /// The bias the fused training op adds: `bias`, or zeros made once for a bias-less layer.
    fused_bias: Tensor,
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
        let fused_bias = match &bias {
            Some(b) => b.clone(),
            None => Tensor::zeros(o, DType::F32, weight.device())?,
        };
        Ok(Self {
            weight,
            bias,
            stride,
            padding,
            w_mat,
            fused_bias,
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
}

impl Conv2d {
    /// Whether the training op serves this call: gradients are tracked, on the CPU in f32.
    fn fused(&self, x: &Tensor) -> bool {
        (x.track_op() || self.weight.track_op() || self.bias.as_ref().is_some_and(|b| b.track_op()))
            && crate::nn::ops::switch::fused_ops_on()
            && x.device().is_cpu()
            && x.dtype() == DType::F32
    }

    /// Counts the call's multiply-adds ([`crate::nn::work`]); nothing without the
    /// `diagnostics` feature.
    #[cfg(feature = "diagnostics")]
    fn count(&self, x: &Tensor) -> Result<()> {
        let (o, _, k, _) = self.weight.dims4()?;
        crate::nn::work::count_conv_on(x.dims4()?, o, k, self.stride, self.padding);
        Ok(())
    }

    #[cfg(not(feature = "diagnostics"))]
    fn count(&self, _: &Tensor) -> Result<()> {
        Ok(())
    }

    /// [`Self::count`] for the channel concatenation `cat[a, b]`, which the fused ops never
    /// build.
    #[cfg(feature = "diagnostics")]
    fn count_cat(&self, a: &Tensor, b: &Tensor) -> Result<()> {
        let (o, _, k, _) = self.weight.dims4()?;
        let (n, ca, h, w) = a.dims4()?;
        let input = (n, ca + b.dim(1)?, h, w);
        crate::nn::work::count_conv_on(input, o, k, self.stride, self.padding);
        Ok(())
    }

    #[cfg(not(feature = "diagnostics"))]
    fn count_cat(&self, _: &Tensor, _: &Tensor) -> Result<()> {
        Ok(())
    }

    fn fused_forward(&self, x: &Tensor, relu: bool) -> Result<Tensor> {
        self.count(x)?;
        conv::conv2d_fused(
            x,
            &self.weight,
            &self.fused_bias,
            self.stride,
            self.padding,
            relu,
        )
    }

    /// `conv(ReLU(cat[a, b]))` for a bias-less 1×1 layer (the lateral and stream fusions): one
    /// fused op (value and gradient) when training.
    pub fn forward_relu_cat(&self, a: &Tensor, b: &Tensor) -> Result<Tensor> {
        let pointwise = self.stride == 1 && self.padding == 0 && self.weight.dim(D::Minus1)? == 1;
        if self.bias.is_none()
            && pointwise
            && (self.fused(a) || b.track_op())
            && crate::nn::ops::switch::fused_ops_on()
            && b.dtype() == DType::F32
        {
            self.count_cat(a, b)?;
            return crate::nn::ops::fusion::relu_cat_pointwise(a, b, &self.weight);
        }
        self.forward(&Tensor::cat(&[a, b], 1)?.relu()?)
    }

    /// `conv(cat[skip, x])` (channels concatenated) for a skip connection `skip` that may need
    /// no gradient (the frozen CLIP's features): when training, the fused op computes `∂x` for
    /// `x`'s channels only ([`conv::conv2d_fused_after_frozen`]).
    pub fn forward_cat(&self, skip: &Tensor, x: &Tensor) -> Result<Tensor> {
        if self.fused(x) && skip.dtype() == DType::F32 {
            self.count_cat(skip, x)?;
            return conv::conv2d_fused_after_frozen(
                skip,
                x,
                &self.weight,
                &self.fused_bias,
                self.stride,
                self.padding,
                false,
            );
        }
        self.forward(&Tensor::cat(&[skip, x], 1)?)
    }

    /// `relu(conv(x) + bias)`: one fused op (value and gradient) when training.
    pub fn forward_relu(&self, x: &Tensor) -> Result<Tensor> {
        if self.fused(x) {
            return self.fused_forward(x, true);
        }
        self.forward(x)?.relu()
    }

    /// `relu?(conv(x) + bias + r)`, the end of a residual block with shortcut `r`: one fused op
    /// (value and gradient) when training a bias-less layer.
    pub fn forward_residual(&self, x: &Tensor, r: &Tensor, relu: bool) -> Result<Tensor> {
        if self.bias.is_none()
            && (self.fused(x) || r.track_op())
            && crate::nn::ops::switch::fused_ops_on()
            && r.dtype() == DType::F32
        {
            self.count(x)?;
            return conv::conv2d_fused_residual(
                x,
                &self.weight,
                r,
                self.stride,
                self.padding,
                relu,
            );
        }
        let y = (self.forward(x)? + r)?;
        if relu {
            y.relu()
        } else {
            Ok(y)
        }
    }
}

impl Conv2d {
    /// The inference convolution by Winograd's F(m×m, 3×3).
    fn winograd_forward(&self, x: &Tensor, shape: ConvShape, m: usize) -> Result<Tensor> {
        let x = x.to_dtype(DType::F32)?.contiguous()?;
        let w = self.weight.to_dtype(DType::F32)?.contiguous()?;
        let bias = match &self.bias {
            Some(b) => Some(b.to_dtype(DType::F32)?.to_vec1::<f32>()?),
            None => None,
        };
        let ws = winograd::Shape {
            b: shape.b,
            c: shape.c,
            h: shape.h,
            w: shape.w,
            p: shape.p,
        };
        let threads = crate::threads::kernel_threads();
        let y = with_f32s(&x, |xd| {
            with_f32s(&w, |wd| {
                winograd::conv3x3(xd, ws, m, wd, bias.as_deref(), threads).ok_or_else(|| {
                    candle_core::Error::Msg(format!("winograd: no F({m},3) for {shape:?}"))
                })
            })
        })?;
        Tensor::from_vec(y, (shape.b, shape.o, ws.ho(), ws.wo()), &Device::Cpu)
    }
}

impl Module for Conv2d {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        if self.fused(x) {
            return self.fused_forward(x, false);
        }
        let k = self.weight.dim(D::Minus1)?;
        let tracked = x.track_op()
            || self.weight.track_op()
            || self.bias.as_ref().is_some_and(|b| b.track_op());
        if !x.device().is_cpu() || (tracked && !crate::nn::ops::switch::fused_ops_on()) {
            self.count(x)?;
            return self.add_bias(x.conv2d(&self.weight, self.padding, self.stride, 1, 1)?);
        }
        let (b, c, h, w) = x.dims4()?;
        let (o, ci, _, _) = self.weight.dims4()?;
        if ci != c || self.stride == 0 || h + 2 * self.padding < k || w + 2 * self.padding < k {
            candle_core::bail!(
                "conv: input {:?} does not fit weight {:?} (stride {}, padding {})",
                x.dims(),
                self.weight.dims(),
                self.stride,
                self.padding
            );
        }
        let shape = ConvShape {
            b,
            c,
            h,
            w,
            o,
            k,
            s: self.stride,
            p: self.padding,
        };
        let threads = crate::threads::kernel_threads();
        let algorithm = plan::conv_algorithm(shape, threads, Mode::Inference);
        #[cfg(feature = "diagnostics")]
        crate::nn::work::count_planned(shape, algorithm);
        if let Algorithm::Winograd(m) = algorithm {
            return self.winograd_forward(x, shape, m);
        }
        let bias = self.bias.as_ref();
        if k == 1 && self.stride == 1 && self.padding == 0 {
            im2col::conv2d_pointwise(x, &self.w_mat, bias)
        } else {
            im2col::conv2d_im2col(x, &self.w_mat, bias, k, self.stride, self.padding)
        }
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
            // 1×1: one image; small images folded into one product; large ones apart.
            (1, 1, 0, 1, 5, 4, 9, 7),
            (1, 1, 0, 3, 4, 3, 33, 32),
        ] {
            let x = rand(&[b, c, h, w], 1);
            let wt = rand(&[o, c, k, k], 2);
            let bias = rand(&[o], 3);
            let conv = Conv2d::new(wt.clone(), Some(bias.clone()), s, p).unwrap();
            let ours = conv.forward(&x).unwrap();
            // The fused training op (taken when gradients are tracked).
            let var = candle_core::Var::from_tensor(&wt).unwrap();
            let tracked = Conv2d::new(var.as_tensor().clone(), Some(bias.clone()), s, p).unwrap();
            let ours_tracked = tracked.forward(&x).unwrap();
            let reference = x
                .conv2d(&wt, p, s, 1, 1)
                .unwrap()
                .broadcast_add(&bias.reshape((1, o, 1, 1)).unwrap())
                .unwrap();
            assert_eq!(ours.dims(), reference.dims(), "k{k} s{s}");
            let d = crate::nn::compare::max_abs_diff(&ours, &reference).unwrap();
            assert!(d < 1e-5, "k{k} s{s} b{b}: {d}");
            let d = crate::nn::compare::max_abs_diff(&ours_tracked, &reference).unwrap();
            assert!(d < 1e-5, "tracked k{k} s{s} b{b}: {d}");
            assert_eq!(ours.dtype(), DType::F32);
        }
    }
}
