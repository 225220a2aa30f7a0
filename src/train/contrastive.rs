//! Contrastive pretraining of a small CLIP on tabletop renders (`cliport pretrain-clip`):
//! symmetric InfoNCE over a batch of (render, caption) pairs with CLIP's learned temperature
//! (`logit_scale`, clamped at ln 100 as OpenAI does), and zero-shot retrieval accuracy.

use super::adamw::{AdamW, AdamWParams};
use super::clip_data::{Render, Thing};
use super::params::ParamStore;
use super::TrainError;
use crate::clip::{Clip, ClipConfig, ClipTokenizer};
use crate::model::preprocess::{CLIP_MEAN, CLIP_STD};
use candle_core::{Device, Tensor, D};
use std::collections::HashMap;

/// CLIP-normalised images `[B, 3, S, S]` from renders.
pub fn image_batch(renders: &[&Render], size: usize) -> Result<Tensor, TrainError> {
    let mut v = Vec::with_capacity(renders.len() * 3 * size * size);
    for r in renders {
        for ch in 0..3 {
            v.extend(
                r.rgb[ch * size * size..(ch + 1) * size * size]
                    .iter()
                    .map(|x| (x - CLIP_MEAN[ch]) / CLIP_STD[ch]),
            );
        }
    }
    Ok(Tensor::from_vec(
        v,
        (renders.len(), 3, size, size),
        &Device::Cpu,
    )?)
}

/// Token ids `[B, 77]` of captions.
pub fn token_batch(tok: &ClipTokenizer, texts: &[String]) -> Result<Tensor, TrainError> {
    let mut ids = Vec::new();
    for t in texts {
        ids.extend(tok.encode(t)?);
    }
    let n = ids.len() / texts.len().max(1);
    Ok(Tensor::from_vec(ids, (texts.len(), n), &Device::Cpu)?)
}

fn l2_normalise(x: &Tensor) -> candle_core::Result<Tensor> {
    x.broadcast_div(&(x.sqr()?.sum_keepdim(D::Minus1)? + 1e-12)?.sqrt()?)
}

/// Symmetric InfoNCE: image i matches text i. Returns (loss, temperature scale used).
pub fn info_nce(
    img: &Tensor,
    txt: &Tensor,
    logit_scale: &Tensor,
) -> candle_core::Result<(Tensor, f32)> {
    let (i, t) = (l2_normalise(img)?, l2_normalise(txt)?);
    let scale = logit_scale.clamp(0.0, 100f32.ln())?.exp()?;
    let logits = i.matmul(&t.t()?)?.broadcast_mul(&scale)?;
    let b = logits.dim(0)?;
    let labels = Tensor::arange(0u32, b as u32, logits.device())?;
    let li = candle_nn::loss::cross_entropy(&logits, &labels)?;
    let lt = candle_nn::loss::cross_entropy(&logits.t()?.contiguous()?, &labels)?;
    Ok((((li + lt)? * 0.5)?, scale.to_scalar::<f32>()?))
}

/// A CLIP under contrastive training.
pub struct ClipTrainer {
    pub cfg: ClipConfig,
    store: ParamStore,
    opt: AdamW,
    tok: ClipTokenizer,
    step: u64,
}

impl ClipTrainer {
    pub fn new(cfg: ClipConfig, seed: u64, optim: AdamWParams) -> Result<Self, TrainError> {
        let store = ParamStore::clip(seed);
        Clip::new(&cfg, store.var_builder())?;
        let opt = AdamW::new(store.vars(), optim)?;
        Ok(Self {
            cfg,
            store,
            opt,
            tok: ClipTokenizer::bundled()?,
            step: 0,
        })
    }

    pub fn step(&self) -> u64 {
        self.step
    }

    pub fn trainable_count(&self) -> usize {
        self.store.trainable_count()
    }

    fn model(&self) -> Result<Clip, TrainError> {
        // Rebuilt after every update: the image tower folds its BatchNorms at build time.
        Ok(Clip::new(&self.cfg, self.store.var_builder())?)
    }

    /// One update on renders and their captions; returns (loss, temperature scale).
    pub fn train_step(
        &mut self,
        renders: &[&Render],
        captions: &[String],
    ) -> Result<(f32, f32), TrainError> {
        let clip = self.model()?;
        let img = clip.encode_image(&image_batch(renders, self.cfg.image_resolution)?)?;
        let (txt, _) = clip.encode_text(&token_batch(&self.tok, captions)?)?;
        let (loss, scale) = info_nce(&img, &txt, clip.logit_scale())?;
        self.opt.step(&loss.backward()?)?;
        self.step += 1;
        Ok((loss.to_scalar()?, scale))
    }

    /// Top-1 zero-shot retrieval: each render against the canonical captions of `classes`;
    /// returns the fraction whose own class scores highest.
    pub fn retrieval_accuracy(
        &self,
        renders: &[Render],
        classes: &[Thing],
    ) -> Result<f64, TrainError> {
        let clip = self.model()?;
        let captions: Vec<String> = classes.iter().map(|c| c.caption()).collect();
        let txt = l2_normalise(
            &clip
                .encode_text(&token_batch(&self.tok, &captions)?)?
                .0
                .detach(),
        )?;
        let index: HashMap<&Thing, usize> =
            classes.iter().enumerate().map(|(i, c)| (c, i)).collect();
        let mut correct = 0usize;
        for chunk in renders.chunks(64) {
            let refs: Vec<&Render> = chunk.iter().collect();
            let img = l2_normalise(
                &clip
                    .encode_image(&image_batch(&refs, self.cfg.image_resolution)?)?
                    .detach(),
            )?;
            let best = img.matmul(&txt.t()?)?.argmax(D::Minus1)?.to_vec1::<u32>()?;
            for (r, b) in chunk.iter().zip(best) {
                if index.get(&r.thing) == Some(&(b as usize)) {
                    correct += 1;
                }
            }
        }
        Ok(correct as f64 / renders.len().max(1) as f64)
    }

    /// The CLIP's tensors under OpenAI names (what `cliport train --clip` reads).
    pub fn state(&self) -> Result<HashMap<String, Tensor>, TrainError> {
        Ok(self.store.full_state()?.into_iter().collect())
    }
}
