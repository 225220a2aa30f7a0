//! The frozen CLIP of CLIPort's "what" pathway: tokenizer, RN50 image tower, text tower,
//! a ViT backbone adapter and the ways of loading weights.

mod clean;
mod config;
mod error;
mod html_entities;
mod model;
mod resnet;
mod source;
mod text;
mod tokenizer;
mod vit;

pub use clean::clean_prompt;
pub use config::ClipConfig;
pub use error::ClipError;
pub use model::Clip;
pub use resnet::{BatchStats, BnBatchStat};
pub use source::{build, read_config, ClipSource, LoadedClip, CLIP_FILES, DEFAULT_CKPT_PREFIX};
pub use tokenizer::{
    build_tokenizer_json, bytes_to_unicode, read_merges, ClipTokenizer, CONTEXT_LENGTH, EOT_TOKEN,
    SOT_TOKEN, VOCAB_SIZE,
};
pub use vit::{read_hf_vision_config, ClipVit};
