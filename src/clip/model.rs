//! `Clip`: the frozen CLIP CLIPort's semantic stream reads (RN50 image tower + text tower),
//! with OpenAI's state-dict names under the given `VarBuilder`.

use super::config::ClipConfig;
use super::resnet::{BatchStats, ModifiedResNet};
use super::text::TextTower;
use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

/// A CLIP of the modified-ResNet family (RN50 for CLIPort).
pub struct Clip {
    cfg: ClipConfig,
    visual: ModifiedResNet,
    text: TextTower,
    logit_scale: Tensor,
}

impl Clip {
    /// Build from `vb` (the CLIP root: `visual.…`, `transformer.resblocks.N.…`,
    /// `token_embedding.weight`, `positional_embedding`, `ln_final.…`, `text_projection`,
    /// `logit_scale`). BatchNorm `num_batches_tracked` entries are not read.
    pub fn new(cfg: &ClipConfig, vb: VarBuilder) -> Result<Self> {
        Self::build(cfg, vb, None)
    }

    /// The same CLIP with the image tower's BatchNorms in training mode (batch statistics,
    /// reported to `stats`): what contrastive pretraining from scratch trains through.
    pub fn new_training(cfg: &ClipConfig, vb: VarBuilder, stats: &BatchStats) -> Result<Self> {
        Self::build(cfg, vb, Some(stats))
    }

    fn build(cfg: &ClipConfig, vb: VarBuilder, train: Option<&BatchStats>) -> Result<Self> {
        if let Err(why) = cfg.validate() {
            candle_core::bail!("invalid CLIP config: {why}");
        }
        let visual = match train {
            Some(stats) => ModifiedResNet::new_training(cfg, vb.pp("visual"), stats)?,
            None => ModifiedResNet::new(cfg, vb.pp("visual"))?,
        };
        Ok(Self {
            cfg: cfg.clone(),
            visual,
            text: TextTower::new(cfg, vb.clone())?,
            logit_scale: vb.get((), "logit_scale")?,
        })
    }

    /// The configuration it was built with.
    pub fn config(&self) -> &ClipConfig {
        &self.cfg
    }

    /// tokens [B,77] (u32, i64 or i32) → (sentence feature [B, embed_dim], per-token `ln_final`
    /// output [B, 77, width]).
    pub fn encode_text(&self, tokens: &Tensor) -> Result<(Tensor, Tensor)> {
        self.text.forward(tokens)
    }

    /// Only the sentence feature [B, embed_dim] of [`Self::encode_text`], computed on the
    /// positions up to the end token (the causal mask makes the rest irrelevant): ~5× less work.
    pub fn encode_text_feature(&self, tokens: &Tensor) -> Result<Tensor> {
        self.text.sentence_feature(tokens)
    }

    /// CLIP-normalised RGB [B,3,H,W] → (final map [B, 2048, H/32, W/32], the 8 intermediates
    /// of the fixture in order: stem relu1, relu2, relu3, stem avgpool, layer1..layer4; the last
    /// one is the final map again).
    pub fn prepool(&self, image: &Tensor) -> Result<(Tensor, Vec<Tensor>)> {
        self.visual.prepool(image)
    }

    /// The pooled image embedding [B, embed_dim] (input of size `image_resolution`); CLIPort
    /// itself never calls it.
    pub fn encode_image(&self, image: &Tensor) -> Result<Tensor> {
        self.visual.encode_image(image)
    }

    /// `logit_scale` (a 0-d tensor, log of the softmax temperature).
    pub fn logit_scale(&self) -> &Tensor {
        &self.logit_scale
    }
}
