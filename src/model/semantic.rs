//! The semantic stream `CLIPLingUNetLat` (spec §4): the frozen CLIP (owned, under
//! `clip_rn50.`) and the LingUNet decoder.

use super::lingunet::{DecoderDims, LingUNetDecoder, VisualFeatures};
use super::preprocess;
use crate::clip::{Clip, ClipConfig};
use crate::nn::layers::norm::BnMode;
use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

pub struct SemanticStream {
    clip: Clip,
    decoder: LingUNetDecoder,
}

impl SemanticStream {
    pub fn load(
        vb: VarBuilder,
        clip: &ClipConfig,
        dims: &DecoderDims,
        out_dim: usize,
    ) -> Result<Self> {
        Ok(Self {
            clip: Clip::new(clip, vb.pp("clip_rn50"))?,
            decoder: LingUNetDecoder::load(vb, dims, out_dim)?,
        })
    }

    pub fn clip(&self) -> &Clip {
        &self.clip
    }

    /// The sentence feature `[1, embed_dim]` of CLIP tokens `[1, 77]`.
    pub fn encode_text(&self, tokens: &Tensor) -> Result<Tensor> {
        Ok(self.clip.encode_text(tokens)?.0)
    }

    /// CLIP prepool features of a raw `[N, 6, H, W]` input.
    pub fn visual(&self, x: &Tensor) -> Result<VisualFeatures> {
        let (layer4, im) = self.clip.prepool(&preprocess::clip_rgb(x)?)?;
        if im.len() < 8 {
            candle_core::bail!("CLIP prepool returned {} maps, expected 8", im.len());
        }
        Ok(VisualFeatures {
            layer1: im[4].clone(),
            layer2: im[5].clone(),
            layer3: im[6].clone(),
            layer4,
        })
    }

    /// The stream output `[N, out, H, W]` for raw input `x`, spatial laterals and sentence
    /// feature `l`.
    pub fn forward(&self, x: &Tensor, lat: &[Tensor], l: &Tensor, bn: BnMode) -> Result<Tensor> {
        self.forward_traced(x, lat, l, bn, &mut |_, _| {})
    }

    /// As [`Self::forward`], handing the decoder's checkpoints to `trace`.
    pub fn forward_traced(
        &self,
        x: &Tensor,
        lat: &[Tensor],
        l: &Tensor,
        bn: BnMode,
        trace: &mut dyn FnMut(&str, &Tensor),
    ) -> Result<Tensor> {
        let (_, _, h, w) = x.dims4()?;
        let v = self.visual(x)?;
        self.decoder.forward_traced(&v, lat, l, bn, h, w, trace)
    }

    /// The decoder alone on precomputed CLIP features (output size `h × w`).
    #[allow(clippy::too_many_arguments)]
    pub fn decode(
        &self,
        v: &VisualFeatures,
        lat: &[Tensor],
        l: &Tensor,
        bn: BnMode,
        h: usize,
        w: usize,
        trace: &mut dyn FnMut(&str, &Tensor),
    ) -> Result<Tensor> {
        self.decoder.forward_traced(v, lat, l, bn, h, w, trace)
    }
}
