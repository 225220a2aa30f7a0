//! The whole CLIPort network: `attention` (pick) + `transport` (place), the instruction
//! encoding shared by an act, and the act() decision rule (spec §10).

use super::attention::Attention;
use super::config::ModelConfig;
use super::input_grid;
use super::meter::{Meter, Readings, Unmetered};
use super::transport::{Transport, TransportFeatures};
use crate::vocab::{Observation, Pixel, RotIndex, Rotations, OBS_CHANNELS};
use candle_core::{DType, Device, Result, Tensor};
use candle_nn::VarBuilder;

/// (key, shape) pairs, in request or state-dict order.
pub type KeyShapes = Vec<(String, Vec<usize>)>;

/// The two modules, parameters under `attention.` and `transport.`.
pub struct Cliport {
    cfg: ModelConfig,
    /// Where the weights live; inputs are made there.
    device: Device,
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

/// What act() decides, in observation pixels (the model's grid mapped back by
/// [`super::input_grid`] where a preset subsamples the observation).
#[derive(Debug, Clone)]
pub struct Decision {
    pub pick: Pixel,
    pub place: Pixel,
    pub rot: RotIndex,
    pub pick_confidence: f32,
    pub place_confidence: f32,
    /// Pick probabilities, row-major `[OBS_H, OBS_W]`.
    pub pick_probs: Vec<f32>,
    /// Place probabilities of the chosen rotation `rot`, `[OBS_H, OBS_W]` (its slice of the
    /// softmax over all rotations and cells).
    pub place_map: Vec<f32>,
}

impl Cliport {
    pub fn new(cfg: &ModelConfig, vb: VarBuilder) -> Result<Self> {
        let attention = Attention::load(vb.pp("attention"), cfg)?;
        let transport = Transport::load(vb.pp("transport"), cfg)?;
        Ok(Self {
            cfg: cfg.clone(),
            device: vb.device().clone(),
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

    pub fn device(&self) -> &Device {
        &self.device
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

    /// The network input of an observation: `[1, 6, H, W]` (RGB 0..255 + heights) on the
    /// model's grid ([`super::input_grid`]) and device.
    pub fn input(&self, obs: &Observation) -> Result<Tensor> {
        let hwc = obs.to_input_hwc();
        let grid = input_grid::model_input(&hwc, self.cfg.obs_stride)?;
        self.image_tensor(&grid)
    }

    /// Raw HWC image (`[H][W][6]` f32, RGB 0..255 + heights) on the model's grid →
    /// `[1, 6, H, W]` on the model's device.
    pub fn image_tensor(&self, hwc: &[f32]) -> Result<Tensor> {
        let (h, w) = self.cfg.in_shape;
        if hwc.len() != h * w * OBS_CHANNELS {
            candle_core::bail!(
                "image has {} values, expected {h}×{w}×{OBS_CHANNELS} = {}",
                hwc.len(),
                h * w * OBS_CHANNELS
            );
        }
        Tensor::from_slice(hwc, (h, w, OBS_CHANNELS), &self.device)?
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

    /// One act() on a network input ([`Self::input`]): pick = argmax of the pick softmax,
    /// place = argmax over (row, col, rotation) of the place softmax, first maximum in that
    /// order on ties; answered in observation pixels.
    pub fn decide(&self, img: &Tensor, l: &EncodedInstruction) -> Result<Decision> {
        Ok(self.decide_metered::<Unmetered>(img, l)?.0)
    }

    /// One act() on an observation.
    pub fn act(&self, obs: &Observation, l: &EncodedInstruction) -> Result<Decision> {
        self.decide(&self.input(obs)?, l)
    }

    /// [`Self::decide`], with each stage measured by `M` (the profiler's meter reads clocks and
    /// multiply-add counters; [`Unmetered`] reads nothing). The same operations either way.
    pub fn decide_metered<M: Meter>(
        &self,
        img: &Tensor,
        l: &EncodedInstruction,
    ) -> Result<(Decision, Readings<M::Reading>)> {
        let mut r = Readings::<M::Reading>::default();
        let bn = self.cfg.bn_mode;
        let tr = &self.transport;
        let (padded, m) = M::measure(|| tr.padded(img));
        r.padding = m;
        let padded = padded?;
        // The key stream does not depend on the pick: it runs on a second thread beside the
        // attention and query streams (the same operations, so the same numbers), its kernels
        // on that one thread. The other streams' kernels keep every thread: while the key runs
        // they share the cores with it, and once it is done they have them all (the key is
        // the shorter of the two paths).
        let (picked, kernel, key) = std::thread::scope(|scope| {
            let key_job = scope.spawn(|| {
                crate::threads::with_kernel_threads(1, || {
                    M::measure(|| tr.key(&padded, &l.key, bn))
                })
            });
            let picked = (|| {
                let (pick_logits, m) = M::measure(|| self.pick_logits(img, l));
                r.attention = m;
                let (picked, m) = M::measure(|| pick_from_logits(&pick_logits?));
                r.pick_softmax = m;
                let picked = picked?;
                let (crops, m) = M::measure(|| tr.crops(&padded, picked.0));
                r.crops = m;
                let (kernel, m) = M::measure(|| tr.kernel(&crops?, &l.query, bn));
                r.query = m;
                Ok::<_, candle_core::Error>((picked, kernel?))
            })();
            let (key, m) = key_job
                .join()
                .map_err(|_| candle_core::Error::Msg("the key stream thread panicked".into()))?;
            r.key = m;
            let (picked, kernel) = picked?;
            Ok::<_, candle_core::Error>((picked, kernel, key?))
        })?;
        let (pick, pick_probs, pick_confidence) = picked;
        let (place_logits, m) = M::measure(|| tr.correlate(&TransportFeatures { key, kernel }));
        r.correlation = m;
        let (placed, m) = M::measure(|| place_from_logits(&place_logits?));
        r.place_softmax = m;
        let (place, rot_index, place_probs, place_confidence) = placed?;
        let stride = self.cfg.obs_stride;
        let place_map = rotation_slice(&place_probs, rot_index, pick_probs.len());
        let decision = Decision {
            pick: input_grid::to_observation(pick, stride),
            place: input_grid::to_observation(place, stride),
            rot: Rotations::new(tr.n_rotations()).index(rot_index),
            pick_confidence,
            place_confidence,
            pick_probs: input_grid::to_observation_map(pick_probs, stride),
            place_map: input_grid::to_observation_map(place_map, stride),
        };
        Ok((decision, r))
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
    let confidence = probs[flat];
    Ok((Pixel::new(pix / w, pix % w), rot, probs, confidence))
}

/// Rotation `k`'s map `[H, W]` (`hw = H·W` cells) of place probabilities `[R, H, W]`.
fn rotation_slice(probs: &[f32], k: usize, hw: usize) -> Vec<f32> {
    probs
        .get(k * hw..(k + 1) * hw)
        .map(<[f32]>::to_vec)
        .unwrap_or_default()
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
