//! The whole CLIPort network: `attention` (pick) + `transport` (place), the instruction
//! encoding shared by an act, and the act() decision rule (spec §10) with per-stage timings.

use super::attention::Attention;
use super::config::ModelConfig;
use super::transport::{Transport, TransportFeatures};
use crate::render::Pixel;
use candle_core::{DType, Device, Result, Tensor};
use candle_nn::VarBuilder;
use std::time::{Duration, Instant};

/// The two modules, parameters under `attention.` and `transport.`.
pub struct Cliport {
    cfg: ModelConfig,
    pub attention: Attention,
    pub transport: Transport,
    /// Whether the semantic streams' text towers hold identical weights (the frozen CLIP of a
    /// released checkpoint), so one text encoding serves all three.
    shared_text: [bool; 2],
}

/// The instruction's sentence feature for each semantic stream `[1, embed_dim]`.
#[derive(Debug, Clone)]
pub struct EncodedInstruction {
    pub attention: Tensor,
    pub key: Tensor,
    pub query: Tensor,
}

/// Wall-clock time of each stage of one act().
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct StageTimes {
    pub encode_text: Duration,
    pub attention: Duration,
    pub pick_softmax: Duration,
    pub crops: Duration,
    pub query: Duration,
    pub key: Duration,
    pub correlation: Duration,
    pub place_softmax: Duration,
    pub total: Duration,
}

/// What act() decides, before pixels become poses.
#[derive(Debug, Clone)]
pub struct Decision {
    pub pick: Pixel,
    pub place: Pixel,
    pub rot_index: usize,
    pub pick_confidence: f32,
    pub place_confidence: f32,
    /// Pick probabilities, row-major `[H, W]`.
    pub pick_probs: Vec<f32>,
    /// Place probabilities `[R, H, W]`.
    pub place_probs: Vec<f32>,
    pub times: StageTimes,
}

impl Cliport {
    pub fn new(cfg: &ModelConfig, vb: VarBuilder) -> Result<Self> {
        let attention = Attention::load(vb.pp("attention"), cfg)?;
        let transport = Transport::load(vb.pp("transport"), cfg)?;
        Ok(Self { cfg: cfg.clone(), attention, transport, shared_text: [false; 2] })
    }

    /// The network on the parity fixtures' formula weights.
    pub fn formula(cfg: &ModelConfig) -> Result<Self> {
        let backend = crate::checkpoint::FormulaBackend::new();
        Self::new(cfg, VarBuilder::from_backend(Box::new(backend), DType::F32, Device::Cpu))
    }

    pub fn config(&self) -> &ModelConfig {
        &self.cfg
    }

    /// Declares which of the key/query text towers are identical to the attention's (the
    /// loader checks this); an identical tower's encoding is reused instead of recomputed.
    pub fn set_shared_text(&mut self, key: bool, query: bool) {
        self.shared_text = [key, query];
    }

    /// Encodes CLIP tokens `[1, 77]` once per distinct text tower.
    pub fn encode(&self, tokens: &Tensor) -> Result<EncodedInstruction> {
        let attention = self.attention.semantic().encode_text(tokens)?;
        let key = if self.shared_text[0] {
            attention.clone()
        } else {
            self.transport.key_semantic().encode_text(tokens)?
        };
        let query = if self.shared_text[1] {
            attention.clone()
        } else {
            self.transport.query_semantic().encode_text(tokens)?
        };
        Ok(EncodedInstruction { attention, key, query })
    }

    /// Raw HWC image (`[H][W][6]` f32, RGB 0..255 + heights) → `[1, 6, H, W]`.
    pub fn image_tensor(&self, hwc: &[f32]) -> Result<Tensor> {
        let (h, w) = self.cfg.in_shape;
        if hwc.len() != h * w * 6 {
            candle_core::bail!("image has {} values, expected {h}×{w}×6 = {}", hwc.len(), h * w * 6);
        }
        Tensor::from_slice(hwc, (h, w, 6), &Device::Cpu)?.permute((2, 0, 1))?.unsqueeze(0)?.contiguous()
    }

    /// Pick logits `[H, W]`.
    pub fn pick_logits(&self, img: &Tensor, l: &EncodedInstruction) -> Result<Tensor> {
        self.attention.forward(img, &l.attention, self.cfg.bn_mode)
    }

    /// Place logits `[R, H, W]` for a pick pixel.
    pub fn place_logits(&self, img: &Tensor, pick: Pixel, l: &EncodedInstruction) -> Result<Tensor> {
        self.transport.forward(img, pick, &l.key, &l.query, self.cfg.bn_mode)
    }

    /// One act(): pick = argmax of the pick softmax, place = argmax over (row, col, rotation)
    /// of the place softmax, first maximum in that order on ties.
    pub fn decide(&self, img: &Tensor, l: &EncodedInstruction, mut times: StageTimes) -> Result<Decision> {
        let start = Instant::now();
        let (h, w) = self.cfg.in_shape;
        let t = Instant::now();
        let pick_logits = self.pick_logits(img, l)?;
        times.attention = t.elapsed();
        let t = Instant::now();
        let pick_probs = softmax(&pick_logits.flatten_all()?.to_vec1::<f32>()?);
        let pi = argmax_first(pick_probs.iter().copied());
        let pick = Pixel::new(pi / w, pi % w);
        times.pick_softmax = t.elapsed();

        let bn = self.cfg.bn_mode;
        let tr = &self.transport;
        let t = Instant::now();
        let padded = tr.padded(img)?;
        let crops = tr.crops(&padded, pick)?;
        times.crops = t.elapsed();
        let t = Instant::now();
        let kernel = tr.kernel(&crops, &l.query, bn)?;
        drop(crops);
        times.query = t.elapsed();
        let t = Instant::now();
        let key = tr.key(&padded, &l.key, bn)?;
        times.key = t.elapsed();
        let t = Instant::now();
        let place_logits = tr.correlate(&TransportFeatures { key, kernel })?;
        times.correlation = t.elapsed();
        let t = Instant::now();
        let r = tr.n_rotations();
        let place_probs = softmax(&place_logits.flatten_all()?.to_vec1::<f32>()?);
        // argmax in (row, col, rotation) order over the [R, H, W] array.
        let hw = h * w;
        let order = (0..hw).flat_map(|p| (0..r).map(move |k| k * hw + p));
        let best = argmax_first(order.clone().map(|i| place_probs[i]));
        let flat = order.clone().nth(best).unwrap_or(0);
        let (rot_index, pix) = (flat / hw, flat % hw);
        times.place_softmax = t.elapsed();
        times.total += start.elapsed();
        Ok(Decision {
            pick,
            place: Pixel::new(pix / w, pix % w),
            rot_index,
            pick_confidence: pick_probs[pi],
            place_confidence: place_probs[flat],
            pick_probs,
            place_probs,
            times,
        })
    }

    /// Encodes the tokens and decides (times include the text encoding).
    pub fn act(&self, hwc: &[f32], tokens: &Tensor) -> Result<Decision> {
        let start = Instant::now();
        let l = self.encode(tokens)?;
        let times = StageTimes { encode_text: start.elapsed(), total: start.elapsed(), ..Default::default() };
        let img = self.image_tensor(hwc)?;
        self.decide(&img, &l, times)
    }
}

/// Softmax over all entries (float32, max-subtracted, as PyTorch).
pub fn softmax(x: &[f32]) -> Vec<f32> {
    let m = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = x.iter().map(|v| (v - m).exp()).collect();
    let s: f64 = e.iter().map(|&v| v as f64).sum();
    let inv = (1.0 / s) as f32;
    e.into_iter().map(|v| v * inv).collect()
}

/// Position of the first maximum.
pub fn argmax_first(it: impl Iterator<Item = f32>) -> usize {
    let (mut best, mut at) = (f32::NEG_INFINITY, 0);
    for (i, v) in it.enumerate() {
        if v > best {
            best = v;
            at = i;
        }
    }
    at
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn argmax_takes_the_first_of_equal_maxima() {
        assert_eq!(argmax_first([1.0, 3.0, 3.0, 2.0].into_iter()), 1);
    }

    #[test]
    fn softmax_sums_to_one() {
        let p = softmax(&[0.0, 1.0, 2.0]);
        assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!(p[2] > p[1] && p[1] > p[0]);
    }
}
