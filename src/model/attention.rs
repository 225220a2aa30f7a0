//! The attention (pick) module `TwoStreamAttentionLangFusionLat` (spec §5).

use super::config::ModelConfig;
use super::fusion::StreamFusion;
use super::semantic::SemanticStream;
use super::spatial::SpatialStream;
use crate::nn::layers::norm::BnMode;
use crate::nn::ops::warp::{Rotation, WarpTable};
use crate::vocab::OBS_CHANNELS;
use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

pub struct Attention {
    spatial: SpatialStream,
    semantic: SemanticStream,
    fusion: StreamFusion,
    in_shape: (usize, usize),
    /// The angle-0 warp of the padded square input, `None` when it is exactly the identity
    /// (it is for the closed-form warp; the reference's float32 grid differs by ≲ 1e-5).
    warp: Option<WarpTable>,
}

impl Attention {
    pub fn load(vb: VarBuilder, cfg: &ModelConfig) -> Result<Self> {
        let spatial = SpatialStream::load(
            vb.pp("attn_stream_one"),
            OBS_CHANNELS,
            1,
            &cfg.spatial_widths(),
        )?;
        let semantic =
            SemanticStream::load(vb.pp("attn_stream_two"), &cfg.clip, &cfg.decoder_dims(), 1)?;
        let fusion = StreamFusion::load(vb.pp("fusion"), cfg.attn_fusion, 1)?;
        let side = cfg.in_shape.0.max(cfg.in_shape.1);
        let rot = Rotation {
            angle_deg: 0.0,
            pivot: ((side / 2) as f64, (side / 2) as f64),
            h: side,
            w: side,
        };
        let table = WarpTable::full(rot);
        let warp = if table.is_identity() {
            None
        } else {
            Some(table)
        };
        Ok(Self {
            spatial,
            semantic,
            fusion,
            in_shape: cfg.in_shape,
            warp,
        })
    }

    pub fn semantic(&self) -> &SemanticStream {
        &self.semantic
    }

    pub fn spatial(&self) -> &SpatialStream {
        &self.spatial
    }

    /// Zero padding (rows, cols) on each side that makes the input square.
    pub fn padding(&self) -> (usize, usize) {
        let (h, w) = self.in_shape;
        let side = h.max(w);
        ((side - h) / 2, (side - w) / 2)
    }

    /// The padded, angle-0-warped input `[1, 6, S, S]` both streams receive, from the raw
    /// image `[1, 6, H, W]`.
    pub fn stream_input(&self, img: &Tensor) -> Result<Tensor> {
        let (pr, pc) = self.padding();
        let x = img.pad_with_zeros(2, pr, pr)?.pad_with_zeros(3, pc, pc)?;
        match &self.warp {
            Some(t) => t.apply(&x),
            None => Ok(x),
        }
    }

    /// Pick logits `[H, W]` (before the softmax) for the raw image `[1, 6, H, W]` (RGB 0..255,
    /// heights in m) and the sentence feature `l` of this module's CLIP.
    pub fn forward(&self, img: &Tensor, l: &Tensor, bn: BnMode) -> Result<Tensor> {
        let mut out = self.forward_traced(img, l, &[bn], &mut |_, _, _| {})?;
        out.pop()
            .ok_or_else(|| candle_core::Error::Msg("no attention output".into()))
    }

    /// Pick logits `[B, H, W]` of a batch of raw images `[B, 6, H, W]` with one sentence
    /// feature per image `l [B, embed]` (training): every image gets exactly the logits
    /// [`Self::forward`] gives it alone, in either BatchNorm mode.
    pub fn forward_batch(&self, img: &Tensor, l: &Tensor, bn: BnMode) -> Result<Tensor> {
        let (b, _, _, _) = img.dims4()?;
        if l.dim(0)? != b {
            candle_core::bail!("{b} images need {b} sentence features, got {}", l.dim(0)?);
        }
        let x = self.stream_input(img)?;
        let (_, _, sh, sw) = x.dims4()?;
        let (x1, lat) = self.spatial.forward(&x)?;
        let v = self.semantic.visual(&x)?;
        let x2 = self
            .semantic
            .decode(&v, &lat, l, bn, sh, sw, &mut |_, _| {})?;
        let logits = self.fusion.forward(&x1, &x2)?;
        let logits = match &self.warp {
            Some(t) => t.apply(&logits)?,
            None => logits,
        };
        let (h, w) = self.in_shape;
        let (pr, pc) = self.padding();
        logits.narrow(2, pr, h)?.narrow(3, pc, w)?.squeeze(1)
    }

    /// Pick logits for several BatchNorm modes at once (the spatial stream and CLIP are
    /// mode-independent and run once). `trace(mode, name, tensor)` sees the stream outputs
    /// (`spatial_out`, `lat0`…`lat5`, `semantic_out`) and the decoder checkpoints: the parity
    /// tests' hook (feature `diagnostics`).
    #[cfg(feature = "diagnostics")]
    pub fn forward_modes(
        &self,
        img: &Tensor,
        l: &Tensor,
        modes: &[BnMode],
        trace: &mut dyn FnMut(Option<BnMode>, &str, &Tensor),
    ) -> Result<Vec<Tensor>> {
        self.forward_traced(img, l, modes, trace)
    }

    fn forward_traced(
        &self,
        img: &Tensor,
        l: &Tensor,
        modes: &[BnMode],
        trace: &mut dyn FnMut(Option<BnMode>, &str, &Tensor),
    ) -> Result<Vec<Tensor>> {
        let x = self.stream_input(img)?;
        let (_, _, sh, sw) = x.dims4()?;
        let (x1, lat) = self.spatial.forward(&x)?;
        trace(None, "spatial_out", &x1);
        for (i, t) in lat.iter().enumerate() {
            trace(None, &format!("lat{i}"), t);
        }
        let v = self.semantic.visual(&x)?;
        let (h, w) = self.in_shape;
        let (pr, pc) = self.padding();
        let mut outs = Vec::with_capacity(modes.len());
        for &bn in modes {
            let x2 = self
                .semantic
                .decode(&v, &lat, l, bn, sh, sw, &mut |n, t| trace(Some(bn), n, t))?;
            trace(Some(bn), "semantic_out", &x2);
            let logits = self.fusion.forward(&x1, &x2)?;
            let logits = match &self.warp {
                Some(t) => t.apply(&logits)?,
                None => logits,
            };
            outs.push(
                logits
                    .narrow(2, pr, h)?
                    .narrow(3, pc, w)?
                    .squeeze(0)?
                    .squeeze(0)?,
            );
        }
        Ok(outs)
    }
}
