//! The LingUNet decoder of the semantic stream `CLIPLingUNetLat` (spec §4): CLIP's prepool
//! features up to the stream output, with language fusion at three scales and lateral fusion
//! with the spatial stream at six.

use super::blocks::ResStage;
use super::fusion::{LangMult, LateralFusion};
use crate::nn::layers::conv::Conv2d;
use crate::nn::layers::norm::{BatchNorm2d, BnMode};
use crate::nn::ops::resample::{resize_bilinear, upsample2x};
use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

/// The CLIP visual maps the decoder reads: layer1 … layer3 (skips) and the final layer4 map.
#[derive(Debug, Clone)]
pub struct VisualFeatures {
    pub layer1: Tensor,
    pub layer2: Tensor,
    pub layer3: Tensor,
    pub layer4: Tensor,
}

/// Channel counts that fix the decoder's parameter shapes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct DecoderDims {
    /// CLIP layer1 … layer4 channels (RN50: 256, 512, 1024, 2048).
    pub clip: [usize; 4],
    /// CLIP sentence-feature width (RN50: 1024).
    pub lang: usize,
    /// Decoder widths after up1, up2, up3, layer1, layer2, layer3 (original: 512 … 16).
    pub dec: [usize; 6],
    /// Spatial-stream lateral channels (original: 1024 … 32).
    pub lat: [usize; 6],
}

/// U-Net `Up` (bilinear): ×2 (align_corners=True), `cat[skip, x]`, DoubleConv with BatchNorms.
#[derive(Debug, Clone)]
struct Up {
    conv_a: Conv2d,
    bn_a: BatchNorm2d,
    conv_b: Conv2d,
    bn_b: BatchNorm2d,
}

impl Up {
    fn load(vb: VarBuilder, c_in: usize, c_out: usize) -> Result<Self> {
        let vb = vb.pp("conv.double_conv");
        let mid = c_in / 2;
        Ok(Self {
            conv_a: Conv2d::load(vb.pp("0"), c_in, mid, 3, 1, 1, true)?,
            bn_a: BatchNorm2d::load(vb.pp("1"), mid)?,
            conv_b: Conv2d::load(vb.pp("3"), mid, c_out, 3, 1, 1, true)?,
            bn_b: BatchNorm2d::load(vb.pp("4"), c_out)?,
        })
    }

    /// `groups`: independent samples in the batch (see [`BatchNorm2d::forward_grouped`]).
    fn forward(&self, x: &Tensor, skip: &Tensor, bn: BnMode, groups: usize) -> Result<Tensor> {
        let x = upsample2x(x)?;
        let (_, _, sh, sw) = skip.dims4()?;
        let (_, _, xh, xw) = x.dims4()?;
        let x = if (xh, xw) != (sh, sw) {
            // F.pad to the skip's size (half on each side, the remainder at the end).
            let (dy, dx) = (sh.saturating_sub(xh), sw.saturating_sub(xw));
            x.pad_with_zeros(2, dy / 2, dy - dy / 2)?
                .pad_with_zeros(3, dx / 2, dx - dx / 2)?
        } else {
            x
        };
        // The skip (CLIP's features) needs no gradient: the fused op leaves its part out.
        let x = self.bn_a.forward_grouped_relu(
            &self.conv_a.forward_cat(skip, &x)?,
            bn,
            groups,
            true,
        )?;
        self.bn_b
            .forward_grouped_relu(&self.conv_b.forward(&x)?, bn, groups, true)
    }
}

/// The decoder half of `CLIPLingUNetLat(out_dim)`.
#[derive(Debug, Clone)]
pub struct LingUNetDecoder {
    conv1: Conv2d,
    lang: [LangMult; 3],
    up: [Up; 3],
    lat_fusion: Vec<LateralFusion>,
    layers: [ResStage; 3],
    conv2: Conv2d,
}

impl LingUNetDecoder {
    pub fn load(vb: VarBuilder, d: &DecoderDims, out_dim: usize) -> Result<Self> {
        let c4 = d.clip[3];
        let half = c4 / 2;
        let conv1 = Conv2d::load(vb.pp("conv1.0"), c4, half, 3, 1, 1, false)?;
        let lang = [
            LangMult::load(vb.pp("lang_proj1"), d.lang, half)?,
            LangMult::load(vb.pp("lang_proj2"), d.lang, d.dec[0])?,
            LangMult::load(vb.pp("lang_proj3"), d.lang, d.dec[1])?,
        ];
        let up = [
            Up::load(vb.pp("up1"), d.clip[2] + half, d.dec[0])?,
            Up::load(vb.pp("up2"), d.clip[1] + d.dec[0], d.dec[1])?,
            Up::load(vb.pp("up3"), d.clip[0] + d.dec[1], d.dec[2])?,
        ];
        let lat_fusion = (0..6)
            .map(|i| {
                LateralFusion::load(
                    vb.pp(format!("lat_fusion{}", i + 1)),
                    d.dec[i] + d.lat[i],
                    d.dec[i],
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let layers = [
            ResStage::load(vb.pp("layer1"), d.dec[2], d.dec[3], 1, true)?,
            ResStage::load(vb.pp("layer2"), d.dec[3], d.dec[4], 1, true)?,
            ResStage::load(vb.pp("layer3"), d.dec[4], d.dec[5], 1, true)?,
        ];
        let conv2 = Conv2d::load(vb.pp("conv2.0"), d.dec[5], out_dim, 1, 1, 0, true)?;
        Ok(Self {
            conv1,
            lang,
            up,
            lat_fusion,
            layers,
            conv2,
        })
    }

    /// Decodes CLIP features `v`, the spatial laterals `lat` (layer5 … layer10 outputs) and the
    /// sentence feature `l [G, lang]` to the stream output `[N, out, h, w]`. A batch holds `G`
    /// independent samples (one sentence feature each, `N/G` consecutive entries each); in
    /// batch-statistics mode each sample's BatchNorms see only its own entries.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        v: &VisualFeatures,
        lat: &[Tensor],
        l: &Tensor,
        bn: BnMode,
        h: usize,
        w: usize,
    ) -> Result<Tensor> {
        self.forward_traced(v, lat, l, bn, h, w, &mut |_, _| {})
    }

    /// As [`Self::forward`], handing each checkpoint of the parity fixtures (`conv1`,
    /// `lat_fusion1` … `lat_fusion6`) and the `Up` outputs (`up1` … `up3`) to `trace`.
    #[allow(clippy::too_many_arguments)]
    pub fn forward_traced(
        &self,
        v: &VisualFeatures,
        lat: &[Tensor],
        l: &Tensor,
        bn: BnMode,
        h: usize,
        w: usize,
        trace: &mut dyn FnMut(&str, &Tensor),
    ) -> Result<Tensor> {
        if lat.len() != 6 {
            candle_core::bail!("LingUNet needs 6 laterals, got {}", lat.len());
        }
        let groups = l.dim(0)?;
        let x = self.conv1.forward_relu(&v.layer4)?;
        trace("conv1", &x);
        let x = self.lang[0].forward(&x, l)?;
        let skips = [&v.layer3, &v.layer2, &v.layer1];
        let mut x = x;
        for i in 0..3 {
            if i > 0 {
                x = self.lang[i].forward(&x, l)?;
            }
            x = self.up[i].forward(&x, skips[i], bn, groups)?;
            trace(&format!("up{}", i + 1), &x);
            x = self.lat_fusion[i].forward(&x, &lat[i])?;
            trace(&format!("lat_fusion{}", i + 1), &x);
        }
        for i in 0..3 {
            x = self.layers[i].forward(&x)?;
            x = self.lat_fusion[3 + i].forward(&x, &lat[3 + i])?;
            trace(&format!("lat_fusion{}", i + 4), &x);
        }
        let x = self.conv2.forward(&x)?;
        resize_bilinear(&x, h, w, false)
    }
}
