//! The transport (place) module `TwoStreamTransportLangFusionLat` (spec §9).

use super::config::ModelConfig;
use super::fusion::StreamFusion;
use super::semantic::SemanticStream;
use super::spatial::SpatialStream;
use crate::nn::layers::norm::BnMode;
use crate::nn::ops::correlation::{place_logits, CorrelationMethod};
use crate::nn::ops::warp::{Rotation, WarpTable};
use crate::vocab::{Pixel, Rotations, OBS_CHANNELS};
use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

pub struct Transport {
    key_spatial: SpatialStream,
    key_semantic: SemanticStream,
    query_spatial: SpatialStream,
    query_semantic: SemanticStream,
    fusion_key: StreamFusion,
    fusion_query: StreamFusion,
    n_rotations: usize,
    pad: usize,
    in_shape: (usize, usize),
    correlation: CorrelationMethod,
}

/// The transport's two feature maps before the correlation.
#[derive(Debug, Clone)]
pub struct TransportFeatures {
    /// `fusion_key` output `[1, out, H+2p, W+2p]`.
    pub key: Tensor,
    /// `fusion_query` output: one kernel per rotation `[R, out, 2p, 2p]`.
    pub kernel: Tensor,
}

impl Transport {
    pub fn load(vb: VarBuilder, cfg: &ModelConfig) -> Result<Self> {
        let (sw, dd, out) = (cfg.spatial_widths(), cfg.decoder_dims(), cfg.trans_out_dim);
        Ok(Self {
            key_spatial: SpatialStream::load(vb.pp("key_stream_one"), OBS_CHANNELS, out, &sw)?,
            key_semantic: SemanticStream::load(vb.pp("key_stream_two"), &cfg.clip, &dd, out)?,
            query_spatial: SpatialStream::load(vb.pp("query_stream_one"), OBS_CHANNELS, out, &sw)?,
            query_semantic: SemanticStream::load(vb.pp("query_stream_two"), &cfg.clip, &dd, out)?,
            fusion_key: StreamFusion::load(vb.pp("fusion_key"), cfg.trans_fusion, out)?,
            fusion_query: StreamFusion::load(vb.pp("fusion_query"), cfg.trans_fusion, out)?,
            n_rotations: cfg.n_rotations,
            pad: cfg.pad_size(),
            in_shape: cfg.in_shape,
            correlation: cfg.correlation,
        })
    }

    pub fn key_semantic(&self) -> &SemanticStream {
        &self.key_semantic
    }

    pub fn query_semantic(&self) -> &SemanticStream {
        &self.query_semantic
    }

    pub fn n_rotations(&self) -> usize {
        self.n_rotations
    }

    /// The raw image `[1, 6, H, W]` zero-padded by `pad` on every side.
    pub fn padded(&self, img: &Tensor) -> Result<Tensor> {
        let p = self.pad;
        img.pad_with_zeros(2, p, p)?.pad_with_zeros(3, p, p)
    }

    /// The query streams' input: crop `k` of the padded image rotated by `k·360/R` degrees
    /// about the pick pixel → `[R, 6, 2p, 2p]` raw values.
    pub fn crops(&self, padded: &Tensor, pick: Pixel) -> Result<Tensor> {
        let (_, c, hp, wp) = padded.dims4()?;
        let p = self.pad;
        let pv = (pick.row + p, pick.col + p);
        let rots: Vec<Rotation> = (0..self.n_rotations)
            .map(|k| Rotation {
                angle_deg: Rotations::new(self.n_rotations).angle_deg(k),
                pivot: (pv.0 as f64, pv.1 as f64),
                h: hp,
                w: wp,
            })
            .collect();
        let crops = WarpTable::new(&rots, pv.0 - p, 2 * p, pv.1 - p, 2 * p).apply(padded)?;
        crops
            .reshape((c, self.n_rotations, 2 * p, 2 * p))?
            .transpose(0, 1)?
            .contiguous()
    }

    /// The key map (spatial + semantic on the padded image).
    pub fn key(&self, padded: &Tensor, l_key: &Tensor, bn: BnMode) -> Result<Tensor> {
        let (k1, lat) = self.key_spatial.forward(padded)?;
        let k2 = self.key_semantic.forward(padded, &lat, l_key, bn)?;
        drop(lat);
        self.fusion_key.forward(&k1, &k2)
    }

    /// The correlation kernels (spatial + semantic on all crops at once: in batch-statistics
    /// mode the crops share their `Up` BatchNorm statistics, as in the original).
    pub fn kernel(&self, crops: &Tensor, l_query: &Tensor, bn: BnMode) -> Result<Tensor> {
        let (q1, lat) = self.query_spatial.forward(crops)?;
        let q2 = self.query_semantic.forward(crops, &lat, l_query, bn)?;
        drop(lat);
        self.fusion_query.forward(&q1, &q2)
    }

    /// Key map and kernels for the raw image `[1, 6, H, W]` and pick pixel.
    pub fn features(
        &self,
        img: &Tensor,
        pick: Pixel,
        l_key: &Tensor,
        l_query: &Tensor,
        bn: BnMode,
    ) -> Result<TransportFeatures> {
        self.check_pick(pick)?;
        let padded = self.padded(img)?;
        let crops = self.crops(&padded, pick)?;
        let kernel = self.kernel(&crops, l_query, bn)?;
        drop(crops);
        let key = self.key(&padded, l_key, bn)?;
        Ok(TransportFeatures { key, kernel })
    }

    /// Features of a batch (training): raw images `[B, 6, H, W]`, one pick pixel and one
    /// sentence feature per image (`l_key`, `l_query`: `[B, embed]`). The key map is
    /// `[B, out, H+2p, W+2p]`, the kernels `[B·R, out, 2p, 2p]` (sample b's R kernels from
    /// `b·R`); each sample gets what [`Self::features`] gives it alone, in either BatchNorm mode
    /// (in batch-statistics mode a sample's R crops share their statistics, as there).
    pub fn features_batch(
        &self,
        img: &Tensor,
        picks: &[Pixel],
        l_key: &Tensor,
        l_query: &Tensor,
        bn: BnMode,
    ) -> Result<TransportFeatures> {
        let (b, _, _, _) = img.dims4()?;
        if picks.len() != b || l_key.dim(0)? != b || l_query.dim(0)? != b {
            candle_core::bail!(
                "a batch of {b} images needs {b} picks and sentence features, got {}, {}, {}",
                picks.len(),
                l_key.dim(0)?,
                l_query.dim(0)?
            );
        }
        for &p in picks {
            self.check_pick(p)?;
        }
        let padded = self.padded(img)?;
        let crops = picks
            .iter()
            .enumerate()
            .map(|(i, &p)| self.crops(&padded.narrow(0, i, 1)?, p))
            .collect::<Result<Vec<_>>>()?;
        let crops = Tensor::cat(&crops, 0)?;
        let kernel = self.kernel(&crops, l_query, bn)?;
        drop(crops);
        let key = self.key(&padded, l_key, bn)?;
        Ok(TransportFeatures { key, kernel })
    }

    /// Features for several BatchNorm modes at once: the spatial streams and CLIP are
    /// mode-independent and run once, only the decoders run per mode.
    pub fn features_modes(
        &self,
        img: &Tensor,
        pick: Pixel,
        l_key: &Tensor,
        l_query: &Tensor,
        modes: &[BnMode],
    ) -> Result<Vec<TransportFeatures>> {
        self.check_pick(pick)?;
        let padded = self.padded(img)?;
        let crops = self.crops(&padded, pick)?;
        let run = |x: &Tensor,
                   sp: &SpatialStream,
                   se: &SemanticStream,
                   fu: &StreamFusion,
                   l: &Tensor|
         -> Result<Vec<Tensor>> {
            let (_, _, h, w) = x.dims4()?;
            let (x1, lat) = sp.forward(x)?;
            let v = se.visual(x)?;
            modes
                .iter()
                .map(|&bn| fu.forward(&x1, &se.decode(&v, &lat, l, bn, h, w, &mut |_, _| {})?))
                .collect()
        };
        let kernels = run(
            &crops,
            &self.query_spatial,
            &self.query_semantic,
            &self.fusion_query,
            l_query,
        )?;
        let keys = run(
            &padded,
            &self.key_spatial,
            &self.key_semantic,
            &self.fusion_key,
            l_key,
        )?;
        Ok(keys
            .into_iter()
            .zip(kernels)
            .map(|(key, kernel)| TransportFeatures { key, kernel })
            .collect())
    }

    /// Place logits `[R, H, W]` (rotation, row, col) from the two feature maps.
    pub fn correlate(&self, f: &TransportFeatures) -> Result<Tensor> {
        place_logits(&f.key, &f.kernel, self.pad, self.correlation)
    }

    /// Place logits `[R, H, W]` (before the softmax).
    pub fn forward(
        &self,
        img: &Tensor,
        pick: Pixel,
        l_key: &Tensor,
        l_query: &Tensor,
        bn: BnMode,
    ) -> Result<Tensor> {
        self.correlate(&self.features(img, pick, l_key, l_query, bn)?)
    }

    fn check_pick(&self, pick: Pixel) -> Result<()> {
        let (h, w) = self.in_shape;
        if pick.row >= h || pick.col >= w {
            candle_core::bail!(
                "pick pixel ({}, {}) outside the {h}×{w} image",
                pick.row,
                pick.col
            );
        }
        Ok(())
    }
}
