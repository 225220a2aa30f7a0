//! One configuration type for every CLIPort size: the original `cliport` and smaller presets of
//! the same code (width multiplier, small CLIP) for training and tests.

use super::fusion::StreamFusionKind;
use super::lingunet::DecoderDims;
use super::spatial::SpatialWidths;
use crate::clip::ClipConfig;
use crate::nn::layers::norm::BnMode;
use crate::nn::ops::correlation::CorrelationMethod;
use serde::{Deserialize, Serialize};

/// Everything that fixes the network's shapes and its inference behaviour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Preset name (`cliport`, `small`, `tiny`) or a free label.
    pub name: String,
    /// Input image (rows, cols); channels are always 6 (RGB + height ×3).
    pub in_shape: (usize, usize),
    /// Place rotations (the pick network always uses one).
    pub n_rotations: usize,
    /// Side of the square place crop (pad = crop/2).
    pub crop_size: usize,
    /// Multiplier of the spatial-stream and decoder widths (1.0 = original).
    pub width_mult: f64,
    /// The frozen CLIP of each semantic stream.
    pub clip: ClipConfig,
    pub attn_fusion: StreamFusionKind,
    pub trans_fusion: StreamFusionKind,
    /// Output channels of the transport streams (the correlation's feature depth).
    pub trans_out_dim: usize,
    /// Statistics of the semantic streams' `Up` BatchNorms at inference.
    pub bn_mode: BnMode,
    /// How the transport correlation is computed.
    pub correlation: CorrelationMethod,
    /// The observation is seen subsampled by this stride (1 = as the original: `in_shape` is
    /// the 320×160 observation); see [`super::input_grid`].
    #[serde(default = "one")]
    pub obs_stride: usize,
    /// The fewest channels any layer of the trainable streams keeps after `width_mult` scales
    /// it: the spatial stream (and so its laterals), the decoder and the stream heads. 1 leaves
    /// the scaled widths as they are (the original's proportions, down to 1-channel layers);
    /// the `fast8` preset's 8 keeps the language-conditioned channels from being outnumbered
    /// and cut off in the narrow decoder layers. Configurations from before this field: 1.
    #[serde(default = "one")]
    pub channel_floor: usize,
}

fn one() -> usize {
    1
}

impl ModelConfig {
    /// The original CLIPort "cliport" configuration (spec `model.md` §0).
    pub fn cliport() -> Self {
        Self {
            name: "cliport".into(),
            in_shape: (320, 160),
            n_rotations: 36,
            crop_size: 64,
            width_mult: 1.0,
            clip: ClipConfig::rn50(),
            attn_fusion: StreamFusionKind::Add,
            trans_fusion: StreamFusionKind::Conv,
            trans_out_dim: 3,
            bn_mode: BnMode::Batch,
            correlation: CorrelationMethod::Fft,
            obs_stride: 1,
            channel_floor: 1,
        }
    }

    /// A quarter-width transporter on CLIP RN50: the same CLIP as the original (so released
    /// CLIP weights fit), a network ~10× cheaper to train.
    pub fn small() -> Self {
        Self {
            name: "small".into(),
            width_mult: 0.25,
            ..Self::cliport()
        }
    }

    /// A tiny transporter on a tiny CLIP, for tests and smoke training.
    pub fn tiny() -> Self {
        Self {
            name: "tiny".into(),
            width_mult: 0.0625,
            clip: ClipConfig::tiny(),
            ..Self::cliport()
        }
    }

    /// The `tiny` network on the observation subsampled 2× (160×80 cells of 6.25 mm, crop 32)
    /// with 12 place rotations: the size a CPU trains and runs quickly.
    pub fn fast() -> Self {
        Self {
            name: "fast".into(),
            in_shape: (160, 80),
            crop_size: 32,
            n_rotations: 12,
            obs_stride: 2,
            ..Self::tiny()
        }
    }

    /// The `fast` network with at least 8 channels in every trainable layer (see
    /// [`Self::channel_floor`]): the same architecture and grid, the 1–4-channel layers of
    /// `fast`'s decoder, laterals and heads widened to 8.
    pub fn fast8() -> Self {
        Self {
            name: "fast8".into(),
            channel_floor: 8,
            ..Self::fast()
        }
    }

    /// The preset names [`Self::preset`] knows.
    pub fn preset_names() -> &'static [&'static str] {
        &["cliport", "small", "tiny", "fast", "fast8"]
    }

    /// A preset by name; `None` for an unknown name (see [`Self::preset_names`]).
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "cliport" => Some(Self::cliport()),
            "small" => Some(Self::small()),
            "tiny" => Some(Self::tiny()),
            "fast" => Some(Self::fast()),
            "fast8" => Some(Self::fast8()),
            _ => None,
        }
    }

    pub fn spatial_widths(&self) -> SpatialWidths {
        SpatialWidths::scaled(self.width_mult, self.channel_floor)
    }

    /// The decoder's channel counts for this CLIP and width.
    pub fn decoder_dims(&self) -> DecoderDims {
        let p = self.clip.prepool_channels();
        let s = |c: usize| scale_width(c, self.width_mult, self.channel_floor);
        DecoderDims {
            clip: [p[4], p[5], p[6], p[7]],
            lang: self.clip.embed_dim,
            dec: [512, 256, 128, 64, 32, 16].map(s),
            lat: self.spatial_widths().laterals(),
        }
    }

    /// Threads per tensor operation this network acts fastest with, where that differs from
    /// "every core". The `fast` network (1/16 width on the 2× coarser grid) splits its short
    /// operations badly: on 2 cores its act() took 86 ms with 1 thread per operation (the two
    /// streams already run side by side) and 144 ms with 2. Wider or full-grid networks gain from
    /// more threads, so they get `None`.
    pub fn preferred_op_threads(&self) -> Option<usize> {
        (self.width_mult <= 0.0625 && self.obs_stride >= 2).then_some(1)
    }

    /// Half the crop: the transport's padding on every side.
    pub fn pad_size(&self) -> usize {
        self.crop_size / 2
    }
}

/// A layer's width `c` of the original scaled by `mult`, rounded, and at least `floor` (and 1).
pub fn scale_width(c: usize, mult: f64, floor: usize) -> usize {
    ((c as f64 * mult).round() as usize).max(floor.max(1))
}

#[cfg(test)]
mod tests {
    use super::ModelConfig;

    #[test]
    fn the_channel_floor_widens_only_the_narrow_layers() {
        let (fast, floor) = (ModelConfig::fast(), ModelConfig::fast8());
        assert_eq!(fast.decoder_dims().dec, [32, 16, 8, 4, 2, 1]);
        assert_eq!(floor.decoder_dims().dec, [32, 16, 8, 8, 8, 8]);
        assert_eq!(fast.decoder_dims().lat, [64, 32, 16, 8, 4, 2]);
        assert_eq!(floor.decoder_dims().lat, [64, 32, 16, 8, 8, 8]);
        assert_eq!(fast.spatial_widths().head_mid, 1);
        assert_eq!(floor.spatial_widths().head_mid, 8);
        assert_eq!(floor.spatial_widths().layers[4], 64);
        // The full network is untouched by a floor below its narrowest layer.
        let full = ModelConfig::cliport();
        let floored = ModelConfig {
            channel_floor: 16,
            ..ModelConfig::cliport()
        };
        assert_eq!(full.decoder_dims(), floored.decoder_dims());
        assert_eq!(full.spatial_widths(), floored.spatial_widths());
    }

    #[test]
    fn a_config_without_the_floor_field_reads_as_floor_one() {
        let mut v = serde_json::to_value(ModelConfig::fast()).unwrap();
        v.as_object_mut().unwrap().remove("channel_floor");
        let back: ModelConfig = serde_json::from_value(v).unwrap();
        assert_eq!(back, ModelConfig::fast());
    }

    #[test]
    fn only_the_fast_network_prefers_one_thread_per_operation() {
        assert_eq!(ModelConfig::fast().preferred_op_threads(), Some(1));
        for name in ["cliport", "small", "tiny"] {
            let cfg = ModelConfig::preset(name).expect("a preset");
            assert_eq!(cfg.preferred_op_threads(), None, "{name}");
        }
        let wider = ModelConfig {
            width_mult: 0.125,
            ..ModelConfig::fast()
        };
        assert_eq!(wider.preferred_op_threads(), None);
    }
}
