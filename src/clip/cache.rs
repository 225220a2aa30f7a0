//! Text features cached per prompt: an agent encodes the same instruction at every step.

use super::error::ClipError;
use super::model::Clip;
use super::tokenizer::ClipTokenizer;
use candle_core::{Device, Tensor};
use std::collections::HashMap;
use std::sync::Mutex;

/// The text tower's outputs for one prompt: sentence feature [1, embed_dim], per-token
/// `ln_final` output [1, 77, width], the 77 token ids.
#[derive(Clone, Debug)]
pub struct TextFeatures {
    pub feature: Tensor,
    pub tokens_emb: Tensor,
    pub ids: Vec<u32>,
}

/// A per-prompt cache in front of [`Clip::encode_text`] (keyed by the exact prompt string;
/// at most `capacity` prompts, the whole cache is dropped when full).
pub struct TextFeatureCache {
    map: Mutex<HashMap<String, TextFeatures>>,
    capacity: usize,
}

impl Default for TextFeatureCache {
    fn default() -> Self {
        Self::new(1024)
    }
}

impl TextFeatureCache {
    pub fn new(capacity: usize) -> Self {
        Self {
            map: Mutex::new(HashMap::new()),
            capacity: capacity.max(1),
        }
    }

    /// The features of `prompt`, computed once (a prompt over 77 tokens is
    /// [`ClipError::TooLong`], as in the reference; cut it first with
    /// [`ClipTokenizer::encode_truncated`] if that is wanted).
    pub fn get(
        &self,
        clip: &Clip,
        tokenizer: &ClipTokenizer,
        prompt: &str,
    ) -> Result<TextFeatures, ClipError> {
        if let Some(hit) = self.map.lock().ok().and_then(|m| m.get(prompt).cloned()) {
            return Ok(hit);
        }
        let ids = tokenizer.encode(prompt)?;
        let t = Tensor::from_vec(ids.clone(), (1, ids.len()), &Device::Cpu)?;
        let (feature, tokens_emb) = clip.encode_text(&t)?;
        let f = TextFeatures {
            feature,
            tokens_emb,
            ids,
        };
        if let Ok(mut m) = self.map.lock() {
            if m.len() >= self.capacity {
                m.clear();
            }
            m.insert(prompt.to_string(), f.clone());
        }
        Ok(f)
    }

    /// Prompts currently cached.
    pub fn len(&self) -> usize {
        self.map.lock().map(|m| m.len()).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
