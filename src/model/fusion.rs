//! Fusion operators of the original configs (spec §2): language "mult", stream "add" and
//! "conv", and the lateral 1×1-conv fusion.

use crate::nn::layers::conv::Conv2d;
use candle_core::{Module, Result, Tensor};
use candle_nn::{Linear, VarBuilder};

/// How the two streams' outputs are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum StreamFusionKind {
    /// `x1 + x2` (no parameters): the attention's fusion.
    Add,
    /// `conv1×1(ReLU(cat[x1, x2]))`, no bias (key `conv.1.weight`): the transport's fusion.
    Conv,
}

/// Stream fusion of the spatial (`x1`) and semantic (`x2`) outputs.
#[derive(Debug, Clone)]
pub enum StreamFusion {
    Add,
    Conv(Conv2d),
}

impl StreamFusion {
    /// `out` channels per stream; a conv fusion maps `2·out → out`.
    pub fn load(vb: VarBuilder, kind: StreamFusionKind, out: usize) -> Result<Self> {
        Ok(match kind {
            StreamFusionKind::Add => Self::Add,
            StreamFusionKind::Conv => {
                Self::Conv(Conv2d::load(vb.pp("conv.1"), 2 * out, out, 1, 1, 0, false)?)
            }
        })
    }

    pub fn forward(&self, x1: &Tensor, x2: &Tensor) -> Result<Tensor> {
        match self {
            Self::Add => x1 + x2,
            Self::Conv(c) => c.forward_relu_cat(x1, x2),
        }
    }
}

/// `FusionConvLat`: `conv1×1(ReLU(cat[x, lat]))` (key `conv.1.weight`).
#[derive(Debug, Clone)]
pub struct LateralFusion {
    conv: Conv2d,
}

impl LateralFusion {
    pub fn load(vb: VarBuilder, c_in: usize, c_out: usize) -> Result<Self> {
        Ok(Self {
            conv: Conv2d::load(vb.pp("conv.1"), c_in, c_out, 1, 1, 0, false)?,
        })
    }

    pub fn forward(&self, x: &Tensor, lat: &Tensor) -> Result<Tensor> {
        self.conv.forward_relu_cat(x, lat)
    }
}

/// Language "mult" fusion: `x · Linear(l)` broadcast over batch and pixels.
#[derive(Debug, Clone)]
pub struct LangMult {
    proj: Linear,
}

impl LangMult {
    pub fn load(vb: VarBuilder, lang_dim: usize, c: usize) -> Result<Self> {
        Ok(Self {
            proj: candle_nn::linear(lang_dim, c, vb)?,
        })
    }

    /// `x [N, C, H, W]`, `l [G, lang_dim]`: one sentence feature per sample of a batch, sample
    /// `g` owning the `N/G` consecutive entries `g·N/G ..` of `x` (one image, or the crops of
    /// one pick). `G = 1` broadcasts one instruction over every entry, as the original does.
    pub fn forward(&self, x: &Tensor, l: &Tensor) -> Result<Tensor> {
        let p = self.proj.forward(l)?;
        let (g, c) = p.dims2()?;
        if g == 1 {
            return x.broadcast_mul(&p.reshape((1, c, 1, 1))?);
        }
        let (n, cx, h, w) = x.dims4()?;
        if n % g != 0 {
            candle_core::bail!("{g} sentence features cannot be shared by {n} entries");
        }
        x.reshape((g, n / g, cx, h * w))?
            .broadcast_mul(&p.reshape((g, 1, c, 1))?)?
            .reshape((n, cx, h, w))
    }
}
