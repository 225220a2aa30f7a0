//! The spatial stream `ResNet45_10s(out_dim)` with its six lateral outputs (spec §3).

use super::blocks::ResStage;
use super::preprocess;
use crate::nn::layers::conv::Conv2d;
use crate::nn::ops::resample::resize_bilinear;
use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

/// Channel widths of the spatial stream: conv1, layer1..layer10, and the head's middle width.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SpatialWidths {
    pub conv1: usize,
    /// Output channels of layer1 … layer10.
    pub layers: [usize; 10],
    pub head_mid: usize,
}

impl SpatialWidths {
    /// The original widths (64, 64, 128, 256, 512, 1024, 512, 256, 128, 64, 32; head 16) scaled
    /// by `mult`, at least `floor` (and 1) channels each.
    pub fn scaled(mult: f64, floor: usize) -> Self {
        let s = |c: usize| super::config::scale_width(c, mult, floor);
        let base = [64, 128, 256, 512, 1024, 512, 256, 128, 64, 32];
        Self {
            conv1: s(64),
            layers: base.map(s),
            head_mid: s(16),
        }
    }

    /// Channels of the six laterals (outputs of layer5 … layer10).
    pub fn laterals(&self) -> [usize; 6] {
        [
            self.layers[4],
            self.layers[5],
            self.layers[6],
            self.layers[7],
            self.layers[8],
            self.layers[9],
        ]
    }
}

/// ResNet45_10s: conv1, ten residual stages (layer2–5 stride 2, layer6–10 upsample ×2), a head
/// at twice the input size, and a final bilinear halving.
#[derive(Debug, Clone)]
pub struct SpatialStream {
    conv1: Conv2d,
    layers: Vec<ResStage>,
    head: ResStage,
}

impl SpatialStream {
    pub fn load(vb: VarBuilder, in_ch: usize, out_dim: usize, w: &SpatialWidths) -> Result<Self> {
        let conv1 = Conv2d::load(vb.pp("conv1.0"), in_ch, w.conv1, 3, 1, 1, true)?;
        let mut layers = Vec::with_capacity(10);
        let mut c = w.conv1;
        for (i, &out) in w.layers.iter().enumerate() {
            let stride = if (1..=4).contains(&i) { 2 } else { 1 };
            let upsample = i >= 5;
            layers.push(ResStage::load(
                vb.pp(format!("layer{}", i + 1)),
                c,
                out,
                stride,
                upsample,
            )?);
            c = out;
        }
        let head = ResStage::load_head(vb.pp("conv2"), c, w.head_mid, out_dim)?;
        Ok(Self {
            conv1,
            layers,
            head,
        })
    }

    /// `x`: raw padded input `[N, 6, H, W]` (RGB 0..255, heights in m). Returns the output
    /// `[N, out, H, W]` and the laterals (outputs of layer5 … layer10).
    pub fn forward(&self, x: &Tensor) -> Result<(Tensor, Vec<Tensor>)> {
        let (_, _, h, w) = x.dims4()?;
        let x = preprocess::transporter(x)?;
        let mut y = self.conv1.forward_relu(&x)?;
        let mut lat = Vec::with_capacity(6);
        for (i, layer) in self.layers.iter().enumerate() {
            y = layer.forward(&y)?;
            if i >= 4 {
                lat.push(y.clone());
            }
        }
        let y = self.head.forward(&y)?;
        Ok((resize_bilinear(&y, h, w, false)?, lat))
    }
}
