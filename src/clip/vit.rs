//! A Hugging Face-format CLIP ViT (e.g. `openai/clip-vit-base-patch32`) as an alternative
//! backbone for the semantic stream: patch tokens of chosen layers become spatial feature maps.
//!
//! The transformer layers are candle-transformers' (`clip::text_model::ClipEncoder`, the encoder
//! inside its `ClipVisionTransformer`, Hugging Face names under `vision_model.`). The embeddings
//! are done here because the crate's only run at the configured `image_size`: for another input
//! size the patch grid's position embeddings are resized with PyTorch's bicubic interpolation
//! (`align_corners=False`, A = −0.75), as Hugging Face's `interpolate_pos_encoding` does.

use super::error::ClipError;
use candle_core::{DType, Device, Module, Result, Tensor, D};
use candle_nn::{Conv2d, Conv2dConfig, LayerNorm, VarBuilder};
use candle_transformers::models::clip::text_model::{Activation, ClipEncoder};
use candle_transformers::models::clip::vision_model::ClipVisionConfig;
use candle_transformers::models::clip::EncoderConfig;
use std::path::Path;

/// The vision tower of a Hugging Face CLIP with interpolated position embeddings.
pub struct ClipVit {
    cfg: ClipVisionConfig,
    patch_embedding: Conv2d,
    class_embedding: Tensor,
    position_embedding: Tensor,
    pre_layer_norm: LayerNorm,
    encoder: ClipEncoder,
}

impl ClipVit {
    /// Parameters under `vb` = the `vision_model` prefix (`embeddings.…`, `pre_layrnorm`,
    /// `encoder.layers.N.…`). The class embedding is read from `vb` (never drawn at random).
    pub fn new(cfg: &ClipVisionConfig, vb: VarBuilder) -> Result<Self> {
        let e = vb.pp("embeddings");
        let grid = cfg.image_size / cfg.patch_size;
        let patch_embedding = candle_nn::conv2d_no_bias(
            cfg.num_channels,
            cfg.embed_dim,
            cfg.patch_size,
            Conv2dConfig {
                stride: cfg.patch_size,
                ..Default::default()
            },
            e.pp("patch_embedding"),
        )?;
        Ok(Self {
            cfg: cfg.clone(),
            patch_embedding,
            class_embedding: e.get(cfg.embed_dim, "class_embedding")?,
            position_embedding: e.get(
                (grid * grid + 1, cfg.embed_dim),
                "position_embedding.weight",
            )?,
            pre_layer_norm: candle_nn::layer_norm(cfg.embed_dim, 1e-5, vb.pp("pre_layrnorm"))?,
            encoder: ClipEncoder::new(vb.pp("encoder"), &EncoderConfig::Vision(cfg.clone()))?,
        })
    }

    /// A Hugging Face CLIP directory (`config.json` with `vision_config`, `model.safetensors`).
    pub fn from_hf_dir(dir: &Path, device: &Device) -> std::result::Result<Self, ClipError> {
        let cfg = read_hf_vision_config(&dir.join("config.json"))?;
        let sd = crate::checkpoint::read_weights(&dir.join("model.safetensors"))?;
        let sd = sd.with_prefix("vision_model")?;
        let vb = sd.into_var_builder(DType::F32, device);
        Ok(Self::new(&cfg, vb)?)
    }

    pub fn config(&self) -> &ClipVisionConfig {
        &self.cfg
    }

    /// Position embeddings [1 + gh·gw, D] for a gh×gw patch grid.
    pub fn position_embedding_for(&self, gh: usize, gw: usize) -> Result<Tensor> {
        let grid = self.cfg.image_size / self.cfg.patch_size;
        if gh == grid && gw == grid {
            return Ok(self.position_embedding.clone());
        }
        let d = self.cfg.embed_dim;
        let cls = self.position_embedding.narrow(0, 0, 1)?;
        let patches = self.position_embedding.narrow(0, 1, grid * grid)?; // [g·g, D]
        let data = patches.to_dtype(DType::F32)?.to_vec2::<f32>()?;
        let resized = bicubic_resize(&data, grid, grid, gh, gw);
        let flat: Vec<f32> = resized.into_iter().flatten().collect();
        let patches = Tensor::from_vec(flat, (gh * gw, d), patches.device())?
            .to_dtype(self.position_embedding.dtype())?;
        Tensor::cat(&[&cls, &patches], 0)
    }

    /// Hidden states after every encoder layer, [B, 1 + gh·gw, D] each, for an image
    /// [B, C, H, W] with H, W multiples of the patch size.
    pub fn hidden_states(&self, image: &Tensor) -> Result<Vec<Tensor>> {
        let (b, _, h, w) = image.dims4()?;
        let p = self.cfg.patch_size;
        if h % p != 0 || w % p != 0 || h == 0 || w == 0 {
            candle_core::bail!(
                "ViT input {h}×{w} must be a positive multiple of the patch size {p}"
            );
        }
        let patches = self
            .patch_embedding
            .forward(image)?
            .flatten_from(2)?
            .transpose(1, 2)?;
        let cls = self
            .class_embedding
            .reshape((1, 1, self.cfg.embed_dim))?
            .expand((b, 1, self.cfg.embed_dim))?;
        let x = Tensor::cat(&[&cls, &patches], 1)?
            .broadcast_add(&self.position_embedding_for(h / p, w / p)?)?;
        let x = self.pre_layer_norm.forward(&x)?;
        self.encoder.output_hidden_states(&x, None)
    }

    /// Patch tokens of the chosen layers (0-based encoder layer indices) as spatial maps
    /// [B, D, H/patch, W/patch], in the order asked.
    pub fn feature_maps(&self, image: &Tensor, layers: &[usize]) -> Result<Vec<Tensor>> {
        let (b, _, h, w) = image.dims4()?;
        let (gh, gw) = (h / self.cfg.patch_size, w / self.cfg.patch_size);
        let states = self.hidden_states(image)?;
        layers
            .iter()
            .map(|&l| {
                let s = states.get(l).ok_or_else(|| {
                    candle_core::Error::Msg(format!(
                        "layer {l} asked, the ViT has {} layers",
                        states.len()
                    ))
                })?;
                s.narrow(1, 1, gh * gw)?
                    .transpose(1, 2)?
                    .reshape((b, s.dim(D::Minus1)?, gh, gw))
            })
            .collect()
    }
}

/// The `vision_config` of a Hugging Face CLIP `config.json`.
pub fn read_hf_vision_config(path: &Path) -> std::result::Result<ClipVisionConfig, ClipError> {
    let cerr = |what: String| ClipError::Config {
        path: path.to_path_buf(),
        what,
    };
    let text = std::fs::read_to_string(path).map_err(|e| ClipError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| cerr(format!("not JSON: {e}")))?;
    let vc = v
        .get("vision_config")
        .ok_or_else(|| cerr("no `vision_config`: not a Hugging Face CLIP config".into()))?;
    let num = |k: &str, default: Option<usize>| -> std::result::Result<usize, ClipError> {
        match vc.get(k).and_then(|x| x.as_u64()) {
            Some(n) => Ok(n as usize),
            None => default.ok_or_else(|| cerr(format!("vision_config.{k} is missing"))),
        }
    };
    if let Some(act) = vc.get("hidden_act").and_then(|a| a.as_str()) {
        if act != "quick_gelu" {
            return Err(cerr(format!(
                "vision_config.hidden_act is {act:?}; only \"quick_gelu\" (OpenAI CLIP) is supported"
            )));
        }
    }
    let cfg = ClipVisionConfig {
        embed_dim: num("hidden_size", Some(768))?,
        activation: Activation::QuickGelu,
        intermediate_size: num("intermediate_size", Some(3072))?,
        num_hidden_layers: num("num_hidden_layers", Some(12))?,
        num_attention_heads: num("num_attention_heads", Some(12))?,
        projection_dim: v
            .get("projection_dim")
            .and_then(|x| x.as_u64())
            .unwrap_or(512) as usize,
        num_channels: num("num_channels", Some(3))?,
        image_size: num("image_size", Some(224))?,
        patch_size: num("patch_size", Some(32))?,
    };
    if cfg.patch_size == 0
        || !cfg.image_size.is_multiple_of(cfg.patch_size)
        || cfg.num_attention_heads == 0
        || !cfg.embed_dim.is_multiple_of(cfg.num_attention_heads)
    {
        return Err(cerr(format!(
            "inconsistent vision_config: image_size {} / patch_size {}, hidden_size {} / heads {}",
            cfg.image_size, cfg.patch_size, cfg.embed_dim, cfg.num_attention_heads
        )));
    }
    Ok(cfg)
}

/// PyTorch's cubic convolution weights (A = −0.75) for fractional offset `t`.
fn cubic_weights(t: f64) -> [f64; 4] {
    const A: f64 = -0.75;
    let near = |x: f64| ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
    let far = |x: f64| ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A;
    [far(t + 1.0), near(t), near(1.0 - t), far(2.0 - t)]
}

/// Bicubic resize (`F.interpolate(mode="bicubic", align_corners=False)`) of an
/// [h·w, C] grid (row-major) to [oh·ow, C]; taps beyond the border are clamped.
fn bicubic_resize(src: &[Vec<f32>], h: usize, w: usize, oh: usize, ow: usize) -> Vec<Vec<f32>> {
    let c = src.first().map_or(0, |r| r.len());
    let taps = |out: usize, n: usize, o: usize| -> ([usize; 4], [f64; 4]) {
        let scale = n as f64 / out as f64;
        let s = (o as f64 + 0.5) * scale - 0.5;
        let i0 = s.floor();
        let wts = cubic_weights(s - i0);
        let idx = [-1i64, 0, 1, 2].map(|k| (i0 as i64 + k).clamp(0, n as i64 - 1) as usize);
        (idx, wts)
    };
    let mut out = vec![vec![0f32; c]; oh * ow];
    for oy in 0..oh {
        let (ys, wy) = taps(oh, h, oy);
        for ox in 0..ow {
            let (xs, wx) = taps(ow, w, ox);
            let dst = &mut out[oy * ow + ox];
            for ch in 0..c {
                let mut acc = 0f64;
                for (a, &y) in ys.iter().enumerate() {
                    for (b, &x) in xs.iter().enumerate() {
                        acc += wy[a] * wx[b] * src[y * w + x][ch] as f64;
                    }
                }
                dst[ch] = acc as f32;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bicubic_basics() {
        // Same size: identity.
        let g: Vec<Vec<f32>> = (0..9).map(|i| vec![i as f32, (i * i) as f32]).collect();
        assert_eq!(bicubic_resize(&g, 3, 3, 3, 3), g);
        // A constant stays constant at any size.
        let k = vec![vec![2.5f32]; 16];
        for v in bicubic_resize(&k, 4, 4, 7, 3) {
            assert!((v[0] - 2.5).abs() < 1e-6);
        }
        // 1×2 → 1×4 of [0, 1], worked by hand with PyTorch's algorithm (clamped taps, A = −0.75).
        let r: Vec<f32> = bicubic_resize(&[vec![0.0], vec![1.0]], 1, 2, 1, 4)
            .into_iter()
            .map(|v| v[0])
            .collect();
        assert_eq!(
            r,
            vec![-0.10546875, 0.2265625, 0.7734375, 1.0 + 27.0 / 256.0]
        );
        // Weights sum to one.
        let w = cubic_weights(0.3);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    fn tiny() -> ClipVisionConfig {
        ClipVisionConfig {
            embed_dim: 16,
            activation: Activation::QuickGelu,
            intermediate_size: 32,
            num_hidden_layers: 2,
            num_attention_heads: 2,
            projection_dim: 8,
            num_channels: 3,
            image_size: 32,
            patch_size: 8,
        }
    }

    fn vb() -> VarBuilder<'static> {
        VarBuilder::from_backend(
            Box::new(crate::checkpoint::FormulaBackend::new()),
            DType::F32,
            Device::Cpu,
        )
        .pp("vision_model")
    }

    #[test]
    fn matches_candle_transformers_and_runs_other_sizes() -> Result<()> {
        let cfg = tiny();
        let ours = ClipVit::new(&cfg, vb())?;
        let theirs = candle_transformers::models::clip::vision_model::ClipVisionTransformer::new(
            vb(),
            &cfg,
        )?;
        let img = Tensor::arange(0f32, 3.0 * 32.0 * 32.0, &Device::Cpu)?
            .reshape((1, 3, 32, 32))?
            .affine(1.0 / 3072.0, -0.5)?;
        let a = ours.hidden_states(&img)?;
        let b = theirs.output_hidden_states(&img)?;
        let diff = (&a[1] - &b[1])?
            .abs()?
            .flatten_all()?
            .max(0)?
            .to_scalar::<f32>()?;
        assert_eq!(diff, 0.0);
        // A 48×64 input: 6×8 patch grid from interpolated position embeddings.
        let img = Tensor::ones((2, 3, 48, 64), DType::F32, &Device::Cpu)?;
        let maps = ours.feature_maps(&img, &[0, 1])?;
        assert_eq!(maps.len(), 2);
        assert_eq!(maps[1].dims(), &[2, 16, 6, 8]);
        assert!(ours.feature_maps(&img, &[5]).is_err());
        assert!(ours
            .hidden_states(&Tensor::ones((1, 3, 30, 32), DType::F32, &Device::Cpu)?)
            .is_err());
        Ok(())
    }
}
