//! CLIP's causal text transformer, written here on candle tensor ops with OpenAI's parameter
//! names (`transformer.resblocks.N.attn.in_proj_weight`, `mlp.c_fc`, `ln_1`, `ln_final`,
//! `text_projection`, ...). candle-transformers' `clip::text_model` was not used: it expects
//! Hugging Face names and separate q/k/v projections, and it returns only the pooled output
//! without the per-token `ln_final` states CLIPort's semantic stream also reads; the layer is
//! small enough that an adapter would be longer than the layer.

use super::config::ClipConfig;
use candle_core::{DType, Device, Module, Result, Tensor, D};
use candle_nn::{Linear, VarBuilder};

const LN_EPS: f64 = 1e-5;

/// LayerNorm through `candle_nn::ops::layer_norm_slow` (tensor ops): candle's fused LayerNorm
/// has no backward pass, and the tabletop CLIP is trained through this tower
/// (`cliport pretrain-clip`, see `shared/spec/crates.md`).
struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
}

impl LayerNorm {
    fn new(width: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            weight: vb.get(width, "weight")?,
            bias: vb.get(width, "bias")?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        candle_nn::ops::layer_norm_slow(x, &self.weight, &self.bias, LN_EPS as f32)
    }
}

/// `nn.MultiheadAttention` as OpenAI's text tower uses it (fused input projection).
struct SelfAttention {
    in_proj: Linear,
    out_proj: Linear,
    heads: usize,
}

impl SelfAttention {
    fn new(width: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        let w = vb.get((3 * width, width), "in_proj_weight")?;
        let b = vb.get(3 * width, "in_proj_bias")?;
        Ok(Self {
            in_proj: Linear::new(w, Some(b)),
            out_proj: candle_nn::linear(width, width, vb.pp("out_proj"))?,
            heads,
        })
    }

    /// x [B, L, D], mask [L, L] additive → [B, L, D].
    fn forward(&self, x: &Tensor, mask: &Tensor) -> Result<Tensor> {
        let (b, l, d) = x.dims3()?;
        let hd = d / self.heads;
        let qkv = self.in_proj.forward(x)?;
        let split = |i: usize| -> Result<Tensor> {
            qkv.narrow(D::Minus1, i * d, d)?
                .reshape((b, l, self.heads, hd))?
                .transpose(1, 2)?
                .contiguous()
        };
        let q = (split(0)? * (1.0 / (hd as f64).sqrt()))?;
        let k = split(1)?;
        let v = split(2)?;
        let scores = q.matmul(&k.t()?)?.broadcast_add(mask)?;
        // The generic softmax (not the fused `softmax_last_dim`) has a backward pass.
        let probs = candle_nn::ops::softmax(&scores, D::Minus1)?;
        let out = probs
            .matmul(&v)?
            .transpose(1, 2)?
            .contiguous()?
            .reshape((b, l, d))?;
        self.out_proj.forward(&out)
    }
}

/// One pre-norm residual block: `x + attn(ln_1(x))`, then `x + c_proj(QuickGELU(c_fc(ln_2(x))))`.
struct ResidualBlock {
    ln_1: LayerNorm,
    attn: SelfAttention,
    ln_2: LayerNorm,
    c_fc: Linear,
    c_proj: Linear,
}

impl ResidualBlock {
    fn new(width: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            attn: SelfAttention::new(width, heads, vb.pp("attn"))?,
            ln_1: LayerNorm::new(width, vb.pp("ln_1"))?,
            c_fc: candle_nn::linear(width, 4 * width, vb.pp("mlp").pp("c_fc"))?,
            c_proj: candle_nn::linear(4 * width, width, vb.pp("mlp").pp("c_proj"))?,
            ln_2: LayerNorm::new(width, vb.pp("ln_2"))?,
        })
    }

    fn forward(&self, x: &Tensor, mask: &Tensor) -> Result<Tensor> {
        let x = (x + self.attn.forward(&self.ln_1.forward(x)?, mask)?)?;
        let h = self.c_fc.forward(&self.ln_2.forward(&x)?)?;
        let h = quick_gelu(&h)?;
        x + self.c_proj.forward(&h)?
    }
}

/// `z · sigmoid(1.702 z)`.
fn quick_gelu(z: &Tensor) -> Result<Tensor> {
    z * candle_nn::ops::sigmoid(&(z * 1.702)?)?
}

/// Token embedding, positional embedding, the residual blocks, `ln_final`, `text_projection`.
pub struct TextTower {
    token_embedding: Tensor,
    positional_embedding: Tensor,
    blocks: Vec<ResidualBlock>,
    ln_final: LayerNorm,
    text_projection: Tensor,
    mask: Tensor,
    context_length: usize,
}

impl TextTower {
    /// Parameters under `vb` with OpenAI's names (`vb` is the CLIP root).
    pub fn new(cfg: &ClipConfig, vb: VarBuilder) -> Result<Self> {
        let (w, ctx) = (cfg.transformer_width, cfg.context_length);
        let blocks = (0..cfg.transformer_layers)
            .map(|i| {
                ResidualBlock::new(
                    w,
                    cfg.transformer_heads,
                    vb.pp("transformer").pp("resblocks").pp(i),
                )
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            token_embedding: vb.get((cfg.vocab_size, w), "token_embedding.weight")?,
            positional_embedding: vb.get((ctx, w), "positional_embedding")?,
            blocks,
            ln_final: LayerNorm::new(w, vb.pp("ln_final"))?,
            text_projection: vb.get((w, cfg.embed_dim), "text_projection")?,
            mask: causal_mask(ctx, vb.dtype(), vb.device())?,
            context_length: ctx,
        })
    }

    /// tokens [B, context] (any integer dtype) → (sentence feature [B, embed_dim] read at the
    /// first end-of-text token, `ln_final` output [B, context, width]).
    pub fn forward(&self, tokens: &Tensor) -> Result<(Tensor, Tensor)> {
        let ids = self.check_ids(tokens)?;
        let l = ids.dim(1)?;
        self.run(&ids, l)
    }

    /// Only the sentence feature [B, embed_dim]. The mask is causal, so positions after the
    /// last end token cannot change it: the tower runs on the first `max(eot) + 1` positions
    /// only (13 of 77 for a typical instruction).
    pub fn sentence_feature(&self, tokens: &Tensor) -> Result<Tensor> {
        let ids = self.check_ids(tokens)?;
        let used = first_argmax(&ids)?.into_iter().max().unwrap_or(0) as usize + 1;
        Ok(self.run(&ids, used)?.0)
    }

    fn check_ids(&self, tokens: &Tensor) -> Result<Tensor> {
        let (_, l) = tokens.dims2()?;
        if l != self.context_length {
            candle_core::bail!(
                "text tokens must be [B, {}], found {:?}",
                self.context_length,
                tokens.dims()
            );
        }
        let ids = tokens.to_dtype(DType::U32)?;
        let vocab = self.token_embedding.dim(0)?;
        let max = ids.flatten_all()?.max(0)?.to_scalar::<u32>()? as usize;
        if max >= vocab {
            candle_core::bail!("token id {max} is outside the vocabulary of {vocab}");
        }
        Ok(ids)
    }

    /// The tower on the first `l` positions of `ids` [B, context] (u32).
    fn run(&self, ids: &Tensor, l: usize) -> Result<(Tensor, Tensor)> {
        let b = ids.dim(0)?;
        let ids = ids.narrow(1, 0, l)?.contiguous()?;
        let mask = self.mask.narrow(0, 0, l)?.narrow(1, 0, l)?.contiguous()?;
        let pos = self.positional_embedding.narrow(0, 0, l)?;
        let x = self
            .token_embedding
            .index_select(&ids.flatten_all()?, 0)?
            .reshape((b, l, ()))?;
        let mut x = x.broadcast_add(&pos)?;
        for block in &self.blocks {
            x = block.forward(&x, &mask)?;
        }
        let emb = self.ln_final.forward(&x)?;
        // The end token has the largest id, so argmax finds it (first maximum, as torch).
        let eot = first_argmax(&ids)?;
        let eot = Tensor::from_vec(eot, b, ids.device())?;
        let pooled = (0..b)
            .map(|i| emb.get(i)?.index_select(&eot.narrow(0, i, 1)?, 0))
            .collect::<Result<Vec<_>>>()?;
        let pooled = Tensor::cat(&pooled, 0)?;
        let feat = pooled.matmul(&self.text_projection)?;
        Ok((feat, emb))
    }
}

/// Position of the first maximum of each row of [B, L] u32 ids.
fn first_argmax(ids: &Tensor) -> Result<Vec<u32>> {
    let rows = ids.to_vec2::<u32>()?;
    Ok(rows
        .iter()
        .map(|r| {
            let mut best = 0;
            for (i, &v) in r.iter().enumerate() {
                if v > r[best] {
                    best = i;
                }
            }
            best as u32
        })
        .collect())
}

/// −∞ strictly above the diagonal, 0 elsewhere.
fn causal_mask(n: usize, dtype: DType, dev: &Device) -> Result<Tensor> {
    let v: Vec<f32> = (0..n * n)
        .map(|i| {
            if i % n > i / n {
                f32::NEG_INFINITY
            } else {
                0.0
            }
        })
        .collect();
    Tensor::from_vec(v, (n, n), dev)?.to_dtype(dtype)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mask_and_argmax() -> Result<()> {
        let m = causal_mask(3, DType::F32, &Device::Cpu)?.to_vec2::<f32>()?;
        assert_eq!(m[0][1], f32::NEG_INFINITY);
        assert_eq!(m[1][0], 0.0);
        assert_eq!(m[2][2], 0.0);
        let ids = Tensor::new(&[[5u32, 9, 9, 0], [1, 2, 3, 4]], &Device::Cpu)?;
        assert_eq!(first_argmax(&ids)?, vec![1, 3]);
        // Ids beyond the vocabulary and wrong lengths are errors, not panics.
        let cfg = ClipConfig::tiny();
        let vb = VarBuilder::from_backend(
            Box::new(crate::checkpoint::FormulaBackend::new()),
            DType::F32,
            Device::Cpu,
        );
        let tower = TextTower::new(&cfg, vb)?;
        let mut bad = vec![0u32; 77];
        bad[1] = 60000;
        assert!(tower
            .forward(&Tensor::from_vec(bad, (1, 77), &Device::Cpu)?)
            .is_err());
        assert!(tower
            .forward(&Tensor::zeros((1, 5), DType::U32, &Device::Cpu)?)
            .is_err());
        Ok(())
    }
}
