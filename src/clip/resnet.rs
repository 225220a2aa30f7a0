//! OpenAI's modified ResNet (CLIP's RN50 image tower), written here on candle ops: three-conv
//! stem, anti-aliased average-pool strides, bottleneck stages, attention pool. candle-transformers
//! has no such model. The tower is frozen, so every BatchNorm (always in eval mode for CLIP, see
//! model.md §11) is folded into the convolution before it at load time:
//! `w' = w·γ/√(σ²+ε)`, `b' = β − μ·γ/√(σ²+ε)`.
//!
//! Pretraining a tower from scratch (`cliport pretrain-clip`) builds it with
//! [`ModifiedResNet::new_training`] instead: every BatchNorm then normalises with the statistics
//! of the current batch (PyTorch's training mode, differentiable) and reports them to a
//! [`BatchStats`] sink, from which the trainer keeps the running statistics that the folded,
//! frozen tower uses afterwards.

use super::config::ClipConfig;
use crate::nn::layers::conv::Conv2d;
use crate::nn::layers::norm::{batch_statistics, BatchNorm2d};
use candle_core::{DType, Module, Result, Tensor};
use candle_nn::{Linear, VarBuilder};
use std::sync::{Arc, Mutex};

const BN_EPS: f64 = 1e-5;

/// One BatchNorm's batch statistics: its prefix (e.g. `visual.layer1.0.bn2`), the per-channel
/// mean and the unbiased variance (detached), as PyTorch folds them into its running averages.
#[derive(Debug, Clone)]
pub struct BnBatchStat {
    pub prefix: String,
    pub mean: Tensor,
    pub var: Tensor,
    /// Values per channel the statistics were taken over (batch × height × width).
    pub count: usize,
}

/// Where a training-mode tower reports the statistics of each forward pass.
#[derive(Debug, Clone, Default)]
pub struct BatchStats(Arc<Mutex<Vec<BnBatchStat>>>);

impl BatchStats {
    pub fn new() -> Self {
        Self::default()
    }

    /// The statistics reported since the last call, in forward order.
    pub fn take(&self) -> Vec<BnBatchStat> {
        std::mem::take(&mut *self.0.lock().unwrap_or_else(|e| e.into_inner()))
    }

    fn push(&self, s: BnBatchStat) {
        self.0.lock().unwrap_or_else(|e| e.into_inner()).push(s);
    }
}

/// A training-mode BatchNorm (the model's [`BatchNorm2d`] on batch statistics) that reports
/// the statistics of each call.
struct TrainBn {
    bn: BatchNorm2d,
    prefix: String,
    sink: BatchStats,
}

impl TrainBn {
    fn forward(&self, y: &Tensor) -> Result<Tensor> {
        let (b, _, h, w) = y.dims4()?;
        let n = b * h * w;
        if n < 2 {
            candle_core::bail!("batch-statistics BatchNorm needs more than one value per channel");
        }
        let (mean, var) = batch_statistics(y)?;
        self.sink.push(BnBatchStat {
            prefix: self.prefix.clone(),
            mean: mean.detach(),
            var: (&var * (n as f64 / (n - 1) as f64))?.detach(),
            count: n,
        });
        self.bn.normalise(y, &mean, &var)
    }
}

/// A bias-free convolution followed by an eval-mode BatchNorm, folded into one conv with bias.
///
/// The frozen tower (no gradient tracked, f32 on the CPU) runs the model's inference
/// convolution ([`Conv2d`], whatever kernel [`crate::nn::plan`] picks: matrix products,
/// im2col, Winograd), the folded bias added as the result is written. A tower being trained
/// keeps differentiable candle ops: stride-1 1×1 convolutions and 3×3 ones with ≥ 64 input
/// channels as one matrix product (`[O, k²·C] × [k²·C, H·W]`, the 3×3 case on an explicit
/// im2col of 9 shifted views), the others through candle's `conv2d`.
struct ConvBn {
    weight: Tensor,
    /// The folded BatchNorm's bias `[O]` (eval mode); `None` in training mode.
    bias: Option<Tensor>,
    /// Training mode: the BatchNorm applied after the (unfolded) convolution.
    train_bn: Option<TrainBn>,
    /// Eval mode: the folded convolution as the model's inference layer (a view of `weight`).
    frozen: Option<Conv2d>,
    k: usize,
    stride: usize,
    padding: usize,
}

impl ConvBn {
    /// conv weight `conv.weight` under `vb_conv`, BatchNorm under `vb_bn`; with `train`, the
    /// BatchNorm normalises with batch statistics and reports them there.
    fn new(
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        vb_conv: VarBuilder,
        vb_bn: VarBuilder,
        train: Option<&BatchStats>,
    ) -> Result<Self> {
        let w = vb_conv
            .get((cout, cin, k, k), "weight")?
            .to_dtype(DType::F32)?;
        let dtype = vb_conv.dtype();
        let (weight, bias, train_bn) = match train {
            Some(sink) => (
                w.to_dtype(dtype)?,
                None,
                Some(TrainBn {
                    bn: BatchNorm2d::load(vb_bn.clone(), cout)?,
                    prefix: vb_bn.prefix(),
                    sink: sink.clone(),
                }),
            ),
            None => {
                let get = |n: &str| vb_bn.get(cout, n)?.to_dtype(DType::F32);
                let (gamma, beta) = (get("weight")?, get("bias")?);
                let (mean, var) = (get("running_mean")?, get("running_var")?);
                let scale = (gamma / (var + BN_EPS)?.sqrt()?)?;
                let bias = (beta - (mean * &scale)?)?;
                let weight = w
                    .broadcast_mul(&scale.reshape((cout, 1, 1, 1))?)?
                    .to_dtype(dtype)?;
                (weight, Some(bias.to_dtype(dtype)?), None)
            }
        };
        let frozen = match (&train_bn, &bias) {
            (None, Some(b)) if weight.dtype() == DType::F32 => {
                Some(Conv2d::new(weight.clone(), Some(b.clone()), stride, k / 2)?)
            }
            _ => None,
        };
        Ok(Self {
            weight,
            bias,
            train_bn,
            frozen,
            k,
            stride,
            padding: k / 2,
        })
    }

    /// Whether the inference convolutions serve this call (nothing to differentiate).
    fn frozen_path(&self, x: &Tensor) -> bool {
        self.train_bn.is_none()
            && !x.track_op()
            && !self.weight.track_op()
            && x.device().is_cpu()
            && x.dtype() == DType::F32
            && self.weight.dtype() == DType::F32
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let o = self.weight.dim(0)?;
        if let (Some(conv), true) = (&self.frozen, self.frozen_path(x)) {
            return conv.forward(x);
        }
        #[cfg(feature = "diagnostics")]
        crate::nn::work::count_conv_on((b, c, h, w), o, self.k, self.stride, self.padding);
        let matmul = self.stride == 1 && (self.k == 1 || (self.k == 3 && c >= 64));
        let out = if matmul {
            let cols = if self.k == 1 {
                x.reshape((b, c, h * w))?
            } else {
                let xp = x.pad_with_zeros(2, 1, 1)?.pad_with_zeros(3, 1, 1)?;
                let mut views = Vec::with_capacity(9);
                for ky in 0..3 {
                    for kx in 0..3 {
                        views.push(xp.narrow(2, ky, h)?.narrow(3, kx, w)?);
                    }
                }
                Tensor::cat(&views, 1)?.reshape((b, 9 * c, h * w))?
            };
            // The weight as [O, k·k·C] in (ky, kx, c) column order, as the views are stacked.
            let matrix = self
                .weight
                .permute((0, 2, 3, 1))?
                .contiguous()?
                .reshape((o, self.k * self.k * c))?;
            matrix
                .broadcast_left(b)?
                .matmul(&cols)?
                .reshape((b, o, h, w))?
        } else {
            x.conv2d(&self.weight, self.padding, self.stride, 1, 1)?
        };
        match (&self.bias, &self.train_bn) {
            (_, Some(bn)) => bn.forward(&out),
            (Some(bias), None) => out.broadcast_add(&bias.reshape((1, o, 1, 1))?),
            (None, None) => Ok(out),
        }
    }
}

/// Bottleneck(inplanes, planes, stride), expansion 4, average-pool downsampling.
struct Bottleneck {
    conv1: ConvBn,
    conv2: ConvBn,
    conv3: ConvBn,
    downsample: Option<ConvBn>,
    stride: usize,
}

impl Bottleneck {
    fn new(
        inplanes: usize,
        planes: usize,
        stride: usize,
        vb: VarBuilder,
        train: Option<&BatchStats>,
    ) -> Result<Self> {
        let out = planes * 4;
        let downsample = if stride > 1 || inplanes != out {
            let d = vb.pp("downsample");
            Some(ConvBn::new(
                inplanes,
                out,
                1,
                1,
                d.pp("0"),
                d.pp("1"),
                train,
            )?)
        } else {
            None
        };
        let conv = |cin, cout, k, c: &str, b: &str| {
            ConvBn::new(cin, cout, k, 1, vb.pp(c), vb.pp(b), train)
        };
        Ok(Self {
            conv1: conv(inplanes, planes, 1, "conv1", "bn1")?,
            conv2: conv(planes, planes, 3, "conv2", "bn2")?,
            conv3: conv(planes, out, 1, "conv3", "bn3")?,
            downsample,
            stride,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = self.conv1.forward(x)?.relu()?;
        let h = self.conv2.forward(&h)?.relu()?;
        let h = avg_pool(&h, self.stride)?;
        let h = self.conv3.forward(&h)?;
        let identity = match &self.downsample {
            Some(d) => d.forward(&avg_pool(x, self.stride)?)?,
            None => x.clone(),
        };
        (h + identity)?.relu()
    }
}

/// `nn.AvgPool2d(s)` (kernel = stride = s, floor); identity for s = 1.
fn avg_pool(x: &Tensor, s: usize) -> Result<Tensor> {
    if s > 1 {
        x.avg_pool2d(s)
    } else {
        Ok(x.clone())
    }
}

/// CLIP's attention pool (`visual.attnpool`): one query (the mean token) attends over the grid.
struct AttentionPool {
    positional_embedding: Tensor,
    q_proj: Linear,
    k_proj: Linear,
    v_proj: Linear,
    c_proj: Linear,
    heads: usize,
}

impl AttentionPool {
    fn new(cfg: &ClipConfig, vb: VarBuilder) -> Result<Self> {
        let e = cfg.vision_out_channels();
        let grid = cfg.image_resolution / 32;
        Ok(Self {
            positional_embedding: vb.get((grid * grid + 1, e), "positional_embedding")?,
            q_proj: candle_nn::linear(e, e, vb.pp("q_proj"))?,
            k_proj: candle_nn::linear(e, e, vb.pp("k_proj"))?,
            v_proj: candle_nn::linear(e, e, vb.pp("v_proj"))?,
            c_proj: candle_nn::linear(e, cfg.embed_dim, vb.pp("c_proj"))?,
            heads: cfg.vision_heads,
        })
    }

    /// x [B, C, h, w] with h·w + 1 = positional rows → [B, embed_dim].
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let n = self.positional_embedding.dim(0)?;
        if h * w + 1 != n {
            candle_core::bail!(
                "the attention pool was made for a {0}×{0} grid ({1}×{1} input); found {h}×{w}",
                ((n - 1) as f64).sqrt() as usize,
                ((n - 1) as f64).sqrt() as usize * 32
            );
        }
        let tokens = x.flatten_from(2)?.transpose(1, 2)?; // [B, hw, C]
        let mean = tokens.mean_keepdim(1)?;
        let tokens =
            Tensor::cat(&[&mean, &tokens], 1)?.broadcast_add(&self.positional_embedding)?;
        let hd = c / self.heads;
        let heads = |t: Tensor, l: usize| -> Result<Tensor> {
            t.reshape((b, l, self.heads, hd))?
                .transpose(1, 2)?
                .contiguous()
        };
        let q = heads(self.q_proj.forward(&tokens.narrow(1, 0, 1)?)?, 1)?;
        let q = (q * (1.0 / (hd as f64).sqrt()))?;
        let k = heads(self.k_proj.forward(&tokens)?, n)?;
        let v = heads(self.v_proj.forward(&tokens)?, n)?;
        // The generic softmax has a backward pass (the tabletop CLIP is trained through it).
        let att = candle_nn::ops::softmax(&q.matmul(&k.t()?)?, candle_core::D::Minus1)?;
        let out = att.matmul(&v)?.transpose(1, 2)?.reshape((b, c))?;
        self.c_proj.forward(&out)
    }
}

/// The modified ResNet: `prepool` returns the 8 maps CLIPort's decoder reads.
pub struct ModifiedResNet {
    stem: [ConvBn; 3],
    layers: Vec<Vec<Bottleneck>>,
    attnpool: AttentionPool,
}

impl ModifiedResNet {
    /// Parameters under `vb` (the `visual` prefix of a CLIP state dict), BatchNorms folded.
    pub fn new(cfg: &ClipConfig, vb: VarBuilder) -> Result<Self> {
        Self::build(cfg, vb, None)
    }

    /// The same tower with training-mode BatchNorms (batch statistics, reported to `stats`).
    pub fn new_training(cfg: &ClipConfig, vb: VarBuilder, stats: &BatchStats) -> Result<Self> {
        Self::build(cfg, vb, Some(stats))
    }

    fn build(cfg: &ClipConfig, vb: VarBuilder, train: Option<&BatchStats>) -> Result<Self> {
        let w = cfg.vision_width;
        let stem = [
            ConvBn::new(3, w / 2, 3, 2, vb.pp("conv1"), vb.pp("bn1"), train)?,
            ConvBn::new(w / 2, w / 2, 3, 1, vb.pp("conv2"), vb.pp("bn2"), train)?,
            ConvBn::new(w / 2, w, 3, 1, vb.pp("conv3"), vb.pp("bn3"), train)?,
        ];
        let mut inplanes = w;
        let mut layers = Vec::new();
        for (li, &blocks) in cfg.vision_layers.iter().enumerate() {
            let planes = w << li;
            let stride = if li == 0 { 1 } else { 2 };
            let vbl = vb.pp(format!("layer{}", li + 1));
            let mut stage = Vec::with_capacity(blocks);
            for b in 0..blocks {
                let s = if b == 0 { stride } else { 1 };
                stage.push(Bottleneck::new(inplanes, planes, s, vbl.pp(b), train)?);
                inplanes = planes * 4;
            }
            layers.push(stage);
        }
        Ok(Self {
            stem,
            layers,
            attnpool: AttentionPool::new(cfg, vb.pp("attnpool"))?,
        })
    }

    /// CLIP-normalised RGB [B,3,H,W] → (layer4 map [B, 32·width, H/32, W/32], the 8 maps
    /// `[stem relu1, relu2, relu3, stem avgpool, layer1, layer2, layer3, layer4]`).
    pub fn prepool(&self, image: &Tensor) -> Result<(Tensor, Vec<Tensor>)> {
        let (_, c, h, w) = image.dims4()?;
        if c != 3 || h < 32 || w < 32 {
            candle_core::bail!(
                "CLIP expects [B, 3, H, W] RGB with H, W ≥ 32, found {:?}",
                image.dims()
            );
        }
        let mut ims = Vec::with_capacity(8);
        let mut x = image.clone();
        for conv in &self.stem {
            x = conv.forward(&x)?.relu()?;
            ims.push(x.clone());
        }
        x = x.avg_pool2d(2)?;
        ims.push(x.clone());
        for stage in &self.layers {
            for block in stage {
                x = block.forward(&x)?;
            }
            ims.push(x.clone());
        }
        Ok((x, ims))
    }

    /// The image embedding [B, embed_dim] (prepool + attention pool); the input must have the
    /// size the attention pool was made for (`image_resolution`).
    pub fn encode_image(&self, image: &Tensor) -> Result<Tensor> {
        let (x, _) = self.prepool(image)?;
        self.attnpool.forward(&x)
    }
}
