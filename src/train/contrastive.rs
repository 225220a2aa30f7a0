//! Contrastive pretraining of a small CLIP on tabletop renders (`cliport pretrain-clip`):
//! symmetric InfoNCE over a batch of (render, caption) pairs with CLIP's learned temperature
//! (`logit_scale`, clamped at ln 100 as OpenAI does), and zero-shot retrieval accuracy.
//!
//! The image tower trains with batch-statistics BatchNorms (as CLIP itself was trained; with the
//! folded eval-mode ones nothing renormalises a from-scratch tower and it barely learns: 18 %
//! colour × object retrieval after 300 steps). Their running statistics follow PyTorch's
//! update (momentum 0.1, unbiased variance) and are recomputed over the training renders by
//! [`ClipTrainer::calibrate_batch_norms`] before the tower is evaluated or saved frozen.

use super::adamw::{AdamW, AdamWParams};
use super::clip_data::{Render, Thing};
use super::params::ParamStore;
use super::TrainError;
use crate::clip::{BatchStats, BnBatchStat, Clip, ClipConfig, ClipTokenizer};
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
    stats: BatchStats,
}

/// PyTorch's BatchNorm momentum for the running statistics.
const BN_MOMENTUM: f64 = 0.1;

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
            stats: BatchStats::new(),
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

    fn training_model(&self) -> Result<Clip, TrainError> {
        Ok(Clip::new_training(
            &self.cfg,
            self.store.var_builder(),
            &self.stats,
        )?)
    }

    /// The slot rule's cosines ([`super::clip_slots`]) of the text tower as it is now.
    pub fn slot_cosines(&self) -> Result<Vec<super::clip_slots::SlotCosines>, TrainError> {
        Ok(super::clip_slots::slot_cosines(&self.model()?, &self.tok)?)
    }

    /// `running ← (1 − m)·running + m·batch` for every BatchNorm of one forward pass.
    fn update_running(&self, stats: Vec<BnBatchStat>, momentum: f64) -> Result<(), TrainError> {
        for s in stats {
            for (what, batch) in [("running_mean", &s.mean), ("running_var", &s.var)] {
                let name = format!("{}.{what}", s.prefix);
                let old = self.store.buffer(&name).ok_or_else(|| {
                    candle_core::Error::Msg(format!("{name}: no running statistic to update"))
                })?;
                let new = ((old * (1.0 - momentum))? + (batch * momentum)?)?;
                self.store.set_buffer(&name, new)?;
            }
        }
        Ok(())
    }

    /// Sets every BatchNorm's running statistics to the average of its batch statistics over
    /// `renders` in batches of `batch` (no update of the weights): the frozen tower then sees
    /// the statistics of its final weights, not a lagging average.
    pub fn calibrate_batch_norms(
        &mut self,
        renders: &[Render],
        batch: usize,
    ) -> Result<(), TrainError> {
        let clip = self.training_model()?;
        self.stats.take();
        let mut sums: Vec<(String, Tensor, Tensor, usize)> = Vec::new();
        let mut n = 0usize;
        for chunk in renders.chunks(batch.max(2)) {
            if chunk.len() < 2 {
                continue;
            }
            let refs: Vec<&Render> = chunk.iter().collect();
            clip.encode_image(&image_batch(&refs, self.cfg.image_resolution)?)?;
            let stats = self.stats.take();
            if sums.is_empty() {
                sums = stats
                    .into_iter()
                    .map(|s| (s.prefix, s.mean, s.var, s.count))
                    .collect();
            } else {
                for (acc, s) in sums.iter_mut().zip(stats) {
                    acc.1 = (&acc.1 + &s.mean)?;
                    acc.2 = (&acc.2 + &s.var)?;
                }
            }
            n += 1;
        }
        if n == 0 {
            return Ok(());
        }
        let mean_of = |t: &Tensor| t / n as f64;
        let averaged = sums
            .iter()
            .map(|(p, m, v, c)| {
                Ok(BnBatchStat {
                    prefix: p.clone(),
                    mean: mean_of(m)?,
                    var: mean_of(v)?,
                    count: *c,
                })
            })
            .collect::<candle_core::Result<Vec<_>>>()?;
        self.update_running(averaged, 1.0)
    }

    /// One update on renders and their captions; returns (loss, temperature scale).
    pub fn train_step(
        &mut self,
        renders: &[&Render],
        captions: &[String],
    ) -> Result<(f32, f32), TrainError> {
        let clip = self.training_model()?;
        self.stats.take();
        let img = clip.encode_image(&image_batch(renders, self.cfg.image_resolution)?)?;
        let stats = self.stats.take();
        let (txt, _) = clip.encode_text(&token_batch(&self.tok, captions)?)?;
        let (loss, scale) = info_nce(&img, &txt, clip.logit_scale())?;
        self.opt.step(&loss.backward()?)?;
        self.update_running(stats, BN_MOMENTUM)?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::clip_data::render;

    fn small_cfg() -> ClipConfig {
        ClipConfig {
            image_resolution: 32,
            ..ClipConfig::tiny()
        }
    }

    fn renders(n: usize) -> Vec<Render> {
        Thing::all()
            .into_iter()
            .take(n)
            .enumerate()
            .map(|(i, t)| render(&t, i as u64, 32, 1))
            .collect()
    }

    #[test]
    fn calibrated_frozen_tower_equals_the_training_tower_on_its_batch() {
        let mut t = ClipTrainer::new(small_cfg(), 3, AdamWParams::default()).unwrap();
        let rs = renders(6);
        let refs: Vec<&Render> = rs.iter().collect();
        // A few updates so that γ, β and the weights are not at their initial values.
        let caps: Vec<String> = rs.iter().map(|r| r.thing.caption()).collect();
        for _ in 0..3 {
            t.train_step(&refs, &caps).unwrap();
        }
        t.calibrate_batch_norms(&rs, rs.len()).unwrap();
        let train = t.training_model().unwrap();
        let img = image_batch(&refs, 32).unwrap();
        let want = train.encode_image(&img).unwrap();
        let stats = t.stats.take();
        assert!(
            !stats.is_empty(),
            "the training tower reports its BatchNorms"
        );
        // Running variances are unbiased (PyTorch); the batch normalised with the biased one.
        for s in &stats {
            let name = format!("{}.running_var", s.prefix);
            let biased =
                (t.store.buffer(&name).unwrap() * ((s.count - 1) as f64 / s.count as f64)).unwrap();
            t.store.set_buffer(&name, biased).unwrap();
        }
        let got = t.model().unwrap().encode_image(&img).unwrap();
        let d = crate::nn::compare::max_rel_diff(&got, &want).unwrap();
        assert!(
            d < 1e-4,
            "folded eval tower differs from the training tower by {d}"
        );
    }

    #[test]
    fn updates_lower_the_loss_and_move_the_running_statistics() {
        let mut t = ClipTrainer::new(
            small_cfg(),
            1,
            AdamWParams {
                lr: 2e-3,
                ..Default::default()
            },
        )
        .unwrap();
        let rs = renders(8);
        let refs: Vec<&Render> = rs.iter().collect();
        let caps: Vec<String> = rs.iter().map(|r| r.thing.caption()).collect();
        let (first, _) = t.train_step(&refs, &caps).unwrap();
        let name = "visual.bn1.running_mean";
        let after_one = t.store.buffer(name).unwrap();
        assert!(
            after_one
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
                > 0.0,
            "momentum update of the running mean"
        );
        let mut last = first;
        for _ in 0..25 {
            last = t.train_step(&refs, &caps).unwrap().0;
        }
        assert!(last < 0.7 * first, "loss {first} → {last}");
    }
}
