//! The shape of an OpenAI-style CLIP with a modified-ResNet image tower: every width and depth
//! the code uses comes from here, so a smaller CLIP of the same family runs through the same code.
//! Field names are those of OpenAI's `build_model` (and of the `config.json` a local CLIP
//! directory holds).

use serde::{Deserialize, Serialize};

/// Widths and depths of a CLIP (modified ResNet + causal text transformer).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClipConfig {
    /// Joint embedding size (sentence feature width; attention-pool output).
    pub embed_dim: usize,
    /// Input size the attention pool's positional embedding was made for (224 → 7²+1 rows).
    pub image_resolution: usize,
    /// Bottleneck blocks per stage (RN50: 3, 4, 6, 3).
    pub vision_layers: Vec<usize>,
    /// Stem output width; stage `i` has `width·2^i` planes and `4·width·2^i` output channels.
    pub vision_width: usize,
    /// Attention-pool heads (OpenAI: `vision_width · 32 / 64`).
    pub vision_heads: usize,
    /// Tokens per prompt.
    pub context_length: usize,
    /// Token-embedding rows.
    pub vocab_size: usize,
    /// Text transformer width.
    pub transformer_width: usize,
    /// Text transformer heads.
    pub transformer_heads: usize,
    /// Text transformer blocks.
    pub transformer_layers: usize,
}

impl ClipConfig {
    /// OpenAI's RN50 CLIP (the one CLIPort freezes).
    pub fn rn50() -> Self {
        Self {
            embed_dim: 1024,
            image_resolution: 224,
            vision_layers: vec![3, 4, 6, 3],
            vision_width: 64,
            vision_heads: 32,
            context_length: 77,
            vocab_size: 49408,
            transformer_width: 512,
            transformer_heads: 8,
            transformer_layers: 12,
        }
    }

    /// OpenAI's RN101 CLIP (same family, deeper third stage).
    pub fn rn101() -> Self {
        Self {
            embed_dim: 512,
            vision_layers: vec![3, 4, 23, 3],
            ..Self::rn50()
        }
    }

    /// A tiny CLIP of the same family for tests (real vocabulary and context, tiny widths).
    pub fn tiny() -> Self {
        Self {
            embed_dim: 16,
            image_resolution: 64,
            vision_layers: vec![1, 2, 1, 1],
            vision_width: 8,
            vision_heads: 2,
            context_length: 77,
            vocab_size: 49408,
            transformer_width: 16,
            transformer_heads: 2,
            transformer_layers: 2,
        }
    }

    /// Output channels of the image tower (`vision_width · 32`, 2048 for RN50).
    pub fn vision_out_channels(&self) -> usize {
        self.vision_width * 8 * 4
    }

    /// Output channels of each of the 8 prepool maps (stem ×3, stem pool, stages 1-4).
    pub fn prepool_channels(&self) -> [usize; 8] {
        let w = self.vision_width;
        [w / 2, w / 2, w, w, 4 * w, 8 * w, 16 * w, 32 * w]
    }

    /// Check the numbers fit together; the message says which do not.
    pub fn validate(&self) -> Result<(), String> {
        let mut bad = Vec::new();
        if self.vision_layers.len() != 4 || self.vision_layers.contains(&0) {
            bad.push(format!(
                "vision_layers must be 4 non-zero block counts, found {:?}",
                self.vision_layers
            ));
        }
        if self.vision_width < 2 || !self.vision_width.is_multiple_of(2) {
            bad.push(format!(
                "vision_width must be even and ≥ 2, found {}",
                self.vision_width
            ));
        }
        if self.vision_heads == 0 || !self.vision_out_channels().is_multiple_of(self.vision_heads) {
            bad.push(format!(
                "vision_heads ({}) must divide {}",
                self.vision_heads,
                self.vision_out_channels()
            ));
        }
        if self.transformer_heads == 0
            || !self
                .transformer_width
                .is_multiple_of(self.transformer_heads)
        {
            bad.push(format!(
                "transformer_heads ({}) must divide transformer_width ({})",
                self.transformer_heads, self.transformer_width
            ));
        }
        if self.context_length == 0 || self.vocab_size == 0 || self.embed_dim == 0 {
            bad.push("context_length, vocab_size and embed_dim must be positive".into());
        }
        if self.image_resolution < 32 || !self.image_resolution.is_multiple_of(32) {
            bad.push(format!(
                "image_resolution must be a positive multiple of 32, found {}",
                self.image_resolution
            ));
        }
        if bad.is_empty() {
            Ok(())
        } else {
            Err(bad.join("; "))
        }
    }

    /// Every state-dict key of this CLIP with its shape, in OpenAI's `state_dict()` order
    /// (BatchNorm `num_batches_tracked` included, shape `[]`), for key/shape checks.
    pub fn state_dict_keys(&self) -> Vec<(String, Vec<usize>)> {
        let mut keys: Vec<(String, Vec<usize>)> = Vec::new();
        let mut add = |k: String, s: Vec<usize>| keys.push((k, s));
        let bn = |add: &mut dyn FnMut(String, Vec<usize>), p: &str, c: usize| {
            for n in ["weight", "bias", "running_mean", "running_var"] {
                add(format!("{p}.{n}"), vec![c]);
            }
            add(format!("{p}.num_batches_tracked"), vec![]);
        };
        let (tw, cl) = (self.transformer_width, self.context_length);
        add("positional_embedding".into(), vec![cl, tw]);
        add("text_projection".into(), vec![tw, self.embed_dim]);
        add("logit_scale".into(), vec![]);
        let w = self.vision_width;
        let stem = [(3, w / 2), (w / 2, w / 2), (w / 2, w)];
        for (i, (cin, cout)) in stem.iter().enumerate() {
            add(
                format!("visual.conv{}.weight", i + 1),
                vec![*cout, *cin, 3, 3],
            );
            bn(&mut add, &format!("visual.bn{}", i + 1), *cout);
        }
        let mut inplanes = w;
        for (li, &blocks) in self.vision_layers.iter().enumerate() {
            let planes = w << li;
            for b in 0..blocks {
                let p = format!("visual.layer{}.{b}", li + 1);
                add(format!("{p}.conv1.weight"), vec![planes, inplanes, 1, 1]);
                bn(&mut add, &format!("{p}.bn1"), planes);
                add(format!("{p}.conv2.weight"), vec![planes, planes, 3, 3]);
                bn(&mut add, &format!("{p}.bn2"), planes);
                add(format!("{p}.conv3.weight"), vec![planes * 4, planes, 1, 1]);
                bn(&mut add, &format!("{p}.bn3"), planes * 4);
                let stride = if b == 0 && li > 0 { 2 } else { 1 };
                if b == 0 && (stride > 1 || inplanes != planes * 4) {
                    add(
                        format!("{p}.downsample.0.weight"),
                        vec![planes * 4, inplanes, 1, 1],
                    );
                    bn(&mut add, &format!("{p}.downsample.1"), planes * 4);
                }
                inplanes = planes * 4;
            }
        }
        let e = self.vision_out_channels();
        let grid = self.image_resolution / 32;
        add(
            "visual.attnpool.positional_embedding".into(),
            vec![grid * grid + 1, e],
        );
        for n in ["k_proj", "q_proj", "v_proj"] {
            add(format!("visual.attnpool.{n}.weight"), vec![e, e]);
            add(format!("visual.attnpool.{n}.bias"), vec![e]);
        }
        add(
            "visual.attnpool.c_proj.weight".into(),
            vec![self.embed_dim, e],
        );
        add("visual.attnpool.c_proj.bias".into(), vec![self.embed_dim]);
        for l in 0..self.transformer_layers {
            let p = format!("transformer.resblocks.{l}");
            add(format!("{p}.attn.in_proj_weight"), vec![3 * tw, tw]);
            add(format!("{p}.attn.in_proj_bias"), vec![3 * tw]);
            add(format!("{p}.attn.out_proj.weight"), vec![tw, tw]);
            add(format!("{p}.attn.out_proj.bias"), vec![tw]);
            add(format!("{p}.ln_1.weight"), vec![tw]);
            add(format!("{p}.ln_1.bias"), vec![tw]);
            add(format!("{p}.mlp.c_fc.weight"), vec![4 * tw, tw]);
            add(format!("{p}.mlp.c_fc.bias"), vec![4 * tw]);
            add(format!("{p}.mlp.c_proj.weight"), vec![tw, 4 * tw]);
            add(format!("{p}.mlp.c_proj.bias"), vec![tw]);
            add(format!("{p}.ln_2.weight"), vec![tw]);
            add(format!("{p}.ln_2.bias"), vec![tw]);
        }
        add("token_embedding.weight".into(), vec![self.vocab_size, tw]);
        add("ln_final.weight".into(), vec![tw]);
        add("ln_final.bias".into(), vec![tw]);
        keys
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid() {
        for c in [ClipConfig::rn50(), ClipConfig::rn101(), ClipConfig::tiny()] {
            assert_eq!(c.validate(), Ok(()));
        }
        let bad = ClipConfig {
            vision_layers: vec![1, 2],
            transformer_heads: 3,
            ..ClipConfig::tiny()
        };
        let msg = bad.validate().unwrap_err();
        assert!(msg.contains("vision_layers") && msg.contains("transformer_heads"));
    }

    #[test]
    fn rn50_has_489_keys() {
        // keys.tsv lists 489 keys under each clip_rn50 prefix.
        assert_eq!(ClipConfig::rn50().state_dict_keys().len(), 489);
    }
}
