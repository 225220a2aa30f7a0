//! The residual blocks shared by the spatial stream and the LingUNet decoder (spec §2).

use crate::nn::layers::conv::Conv2d;
use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

/// Bottleneck with a projection shortcut: 1×1 → 3×3 (stride s) → 1×1, + 1×1 (stride s) of
/// the input (`shortcut.0`); no BatchNorm in the `cliport` configuration.
#[derive(Debug, Clone)]
pub struct ConvBlock {
    conv1: Conv2d,
    conv2: Conv2d,
    conv3: Conv2d,
    shortcut: Conv2d,
    final_relu: bool,
}

impl ConvBlock {
    pub fn load(
        vb: VarBuilder,
        c_in: usize,
        f: [usize; 3],
        stride: usize,
        final_relu: bool,
    ) -> Result<Self> {
        Ok(Self {
            conv1: Conv2d::load(vb.pp("conv1"), c_in, f[0], 1, 1, 0, false)?,
            conv2: Conv2d::load(vb.pp("conv2"), f[0], f[1], 3, stride, 1, false)?,
            conv3: Conv2d::load(vb.pp("conv3"), f[1], f[2], 1, 1, 0, false)?,
            shortcut: Conv2d::load(vb.pp("shortcut.0"), c_in, f[2], 1, stride, 0, false)?,
            final_relu,
        })
    }
}

impl Module for ConvBlock {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let a = self.conv1.forward_relu(x)?;
        let a = self.conv2.forward_relu(&a)?;
        self.conv3
            .forward_residual(&a, &self.shortcut.forward(x)?, self.final_relu)
    }
}

/// Bottleneck whose residual is the input itself.
#[derive(Debug, Clone)]
pub struct IdentityBlock {
    conv1: Conv2d,
    conv2: Conv2d,
    conv3: Conv2d,
    final_relu: bool,
}

impl IdentityBlock {
    pub fn load(vb: VarBuilder, c_in: usize, f: [usize; 3], final_relu: bool) -> Result<Self> {
        Ok(Self {
            conv1: Conv2d::load(vb.pp("conv1"), c_in, f[0], 1, 1, 0, false)?,
            conv2: Conv2d::load(vb.pp("conv2"), f[0], f[1], 3, 1, 1, false)?,
            conv3: Conv2d::load(vb.pp("conv3"), f[1], f[2], 1, 1, 0, false)?,
            final_relu,
        })
    }
}

impl Module for IdentityBlock {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let a = self.conv1.forward_relu(x)?;
        let a = self.conv2.forward_relu(&a)?;
        self.conv3.forward_residual(&a, x, self.final_relu)
    }
}

/// `nn.Sequential(ConvBlock, IdentityBlock[, UpsamplingBilinear2d(×2)])` (keys `.0`, `.1`).
#[derive(Debug, Clone)]
pub struct ResStage {
    conv: ConvBlock,
    identity: IdentityBlock,
    upsample: bool,
}

impl ResStage {
    /// `ConvBlock(c_in, [c; 3], stride)` + `IdentityBlock(c, [c; 3])`, optionally followed by ×2.
    pub fn load(
        vb: VarBuilder,
        c_in: usize,
        c: usize,
        stride: usize,
        upsample: bool,
    ) -> Result<Self> {
        Ok(Self {
            conv: ConvBlock::load(vb.pp("0"), c_in, [c; 3], stride, true)?,
            identity: IdentityBlock::load(vb.pp("1"), c, [c; 3], true)?,
            upsample,
        })
    }

    /// The head of a stream: `[mid, mid, out]` filters, no final ReLU in either block.
    pub fn load_head(vb: VarBuilder, c_in: usize, mid: usize, out: usize) -> Result<Self> {
        Ok(Self {
            conv: ConvBlock::load(vb.pp("0"), c_in, [mid, mid, out], 1, false)?,
            identity: IdentityBlock::load(vb.pp("1"), out, [mid, mid, out], false)?,
            upsample: false,
        })
    }
}

impl Module for ResStage {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.identity.forward(&self.conv.forward(x)?)?;
        if self.upsample {
            crate::nn::ops::resample::upsample2x(&y)
        } else {
            Ok(y)
        }
    }
}
