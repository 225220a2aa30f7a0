//! The whole CLIPort network: `attention` (pick) + `transport` (place), the instruction
//! encoding shared by an act, and the act() decision rule (spec §10) with per-stage timings.

use super::attention::Attention;
use super::config::ModelConfig;
use super::transport::{Transport, TransportFeatures};
use crate::render::Pixel;
use candle_core::{DType, Device, Result, Tensor};
use candle_nn::VarBuilder;
use std::time::{Duration, Instant};

/// (key, shape) pairs, in request or state-dict order.
pub type KeyShapes = Vec<(String, Vec<usize>)>;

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
    /// Process CPU time (all threads) of the whole act, where the OS reports it.
    pub cpu_total: Duration,
    /// Multiply-adds of the convolutions of each stream ([`super::work`]).
    pub macs: StageMacs,
}

/// Multiply-adds of one act()'s convolutions, per stage, counted from the layer shapes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct StageMacs {
    pub attention: u64,
    pub query: u64,
    pub key: u64,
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
        Ok(Self {
            cfg: cfg.clone(),
            attention,
            transport,
            shared_text: [false; 2],
        })
    }

    /// The network on the parity fixtures' formula weights.
    pub fn formula(cfg: &ModelConfig) -> Result<Self> {
        Ok(Self::formula_with_requests(cfg)?.0)
    }

    /// As [`Self::formula`], also returning every (key, shape) the model asked for, in order.
    pub fn formula_with_requests(cfg: &ModelConfig) -> Result<(Self, KeyShapes)> {
        let backend = std::sync::Arc::new(crate::checkpoint::FormulaBackend::new());
        let vb = VarBuilder::from_backend(
            Box::new(SharedBackend(backend.clone())),
            DType::F32,
            Device::Cpu,
        );
        let m = Self::new(cfg, vb)?;
        Ok((m, backend.requested()))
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
        Ok(EncodedInstruction {
            attention,
            key,
            query,
        })
    }

    /// Raw HWC image (`[H][W][6]` f32, RGB 0..255 + heights) → `[1, 6, H, W]`.
    pub fn image_tensor(&self, hwc: &[f32]) -> Result<Tensor> {
        let (h, w) = self.cfg.in_shape;
        if hwc.len() != h * w * 6 {
            candle_core::bail!(
                "image has {} values, expected {h}×{w}×6 = {}",
                hwc.len(),
                h * w * 6
            );
        }
        Tensor::from_slice(hwc, (h, w, 6), &Device::Cpu)?
            .permute((2, 0, 1))?
            .unsqueeze(0)?
            .contiguous()
    }

    /// Pick logits `[H, W]`.
    pub fn pick_logits(&self, img: &Tensor, l: &EncodedInstruction) -> Result<Tensor> {
        self.attention.forward(img, &l.attention, self.cfg.bn_mode)
    }

    /// Place logits `[R, H, W]` for a pick pixel.
    pub fn place_logits(
        &self,
        img: &Tensor,
        pick: Pixel,
        l: &EncodedInstruction,
    ) -> Result<Tensor> {
        self.transport
            .forward(img, pick, &l.key, &l.query, self.cfg.bn_mode)
    }

    /// One act(): pick = argmax of the pick softmax, place = argmax over (row, col, rotation)
    /// of the place softmax, first maximum in that order on ties.
    pub fn decide(
        &self,
        img: &Tensor,
        l: &EncodedInstruction,
        mut times: StageTimes,
    ) -> Result<Decision> {
        let start = Instant::now();
        let cpu0 = super::profile::process_cpu_time();
        let bn = self.cfg.bn_mode;
        let tr = &self.transport;
        let t = Instant::now();
        let padded = tr.padded(img)?;
        times.crops = t.elapsed();
        // The key stream does not depend on the pick: it runs on a second thread beside the
        // attention and query streams (the same operations, so the same numbers).
        let (picked, kernel, key) = std::thread::scope(|scope| {
            let key_job = scope.spawn(|| {
                let t = Instant::now();
                let (key, macs) = super::work::counted(|| tr.key(&padded, &l.key, bn));
                key.map(|k| (k, t.elapsed(), macs))
            });
            let picked = (|| {
                let t = Instant::now();
                let (pick_logits, macs) = super::work::counted(|| self.pick_logits(img, l));
                let pick_logits = pick_logits?;
                times.attention = t.elapsed();
                times.macs.attention = macs;
                let t = Instant::now();
                let picked = pick_from_logits(&pick_logits)?;
                times.pick_softmax = t.elapsed();
                let t = Instant::now();
                let crops = tr.crops(&padded, picked.0)?;
                times.crops += t.elapsed();
                let t = Instant::now();
                let (kernel, macs) = super::work::counted(|| tr.kernel(&crops, &l.query, bn));
                let kernel = kernel?;
                times.query = t.elapsed();
                times.macs.query = macs;
                Ok::<_, candle_core::Error>((picked, kernel))
            })();
            let keyed = key_job
                .join()
                .map_err(|_| candle_core::Error::Msg("the key stream thread panicked".into()))?;
            let ((picked, kernel), (key, key_time, key_macs)) = (picked?, keyed?);
            times.key = key_time;
            times.macs.key = key_macs;
            Ok::<_, candle_core::Error>((picked, kernel, key))
        })?;
        let (pick, pick_probs, pick_confidence) = picked;
        let t = Instant::now();
        let place_logits = tr.correlate(&TransportFeatures { key, kernel })?;
        times.correlation = t.elapsed();
        let t = Instant::now();
        let (place, rot_index, place_probs, place_confidence) = place_from_logits(&place_logits)?;
        times.place_softmax = t.elapsed();
        times.total += start.elapsed();
        if let (Some(a), Some(b)) = (cpu0, super::profile::process_cpu_time()) {
            times.cpu_total += b.saturating_sub(a);
        }
        Ok(Decision {
            pick,
            place,
            rot_index,
            pick_confidence,
            place_confidence,
            pick_probs,
            place_probs,
            times,
        })
    }

    /// Encodes the tokens and decides (times include the text encoding).
    pub fn act(&self, hwc: &[f32], tokens: &Tensor) -> Result<Decision> {
        let start = Instant::now();
        let l = self.encode(tokens)?;
        let times = StageTimes {
            encode_text: start.elapsed(),
            total: start.elapsed(),
            ..Default::default()
        };
        let img = self.image_tensor(hwc)?;
        self.decide(&img, &l, times)
    }
}

/// Lets the caller keep a handle on the recording formula backend a `VarBuilder` owns.
struct SharedBackend(std::sync::Arc<crate::checkpoint::FormulaBackend>);

impl candle_nn::var_builder::SimpleBackend for SharedBackend {
    fn get(
        &self,
        s: candle_core::Shape,
        n: &str,
        h: candle_nn::Init,
        d: DType,
        dev: &Device,
    ) -> Result<Tensor> {
        self.0.get(s, n, h, d, dev)
    }
    fn get_unchecked(&self, n: &str, d: DType, dev: &Device) -> Result<Tensor> {
        self.0.get_unchecked(n, d, dev)
    }
    fn contains_tensor(&self, n: &str) -> bool {
        self.0.contains_tensor(n)
    }
}

/// Pick from logits `[H, W]`: the first maximum of the softmax → (pixel, probabilities,
/// confidence).
pub fn pick_from_logits(logits: &Tensor) -> Result<(Pixel, Vec<f32>, f32)> {
    let (_, w) = logits.dims2()?;
    let probs = softmax(&logits.flatten_all()?.to_vec1::<f32>()?);
    let i = argmax_first(probs.iter().copied());
    let conf = probs[i];
    Ok((Pixel::new(i / w, i % w), probs, conf))
}

/// Place from logits `[R, H, W]`: the first maximum in (row, col, rotation) order of the
/// softmax over everything → (pixel, rotation index, probabilities `[R, H, W]`, confidence).
pub fn place_from_logits(logits: &Tensor) -> Result<(Pixel, usize, Vec<f32>, f32)> {
    let (r, _, w) = logits.dims3()?;
    let probs = softmax(&logits.flatten_all()?.to_vec1::<f32>()?);
    let hw = probs.len() / r.max(1);
    let at = |i: usize| (i % r) * hw + i / r;
    let best = argmax_first((0..probs.len()).map(|i| probs[at(i)]));
    let flat = at(best);
    let (rot, pix) = (flat / hw, flat % hw);
    Ok((
        Pixel::new(pix / w, pix % w),
        rot,
        probs.clone(),
        probs[flat],
    ))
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
