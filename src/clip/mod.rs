//! The frozen CLIP of CLIPort's "what" pathway: tokenizer, RN50 image tower, text tower,
//! a ViT backbone adapter, text-feature cache and the ways of loading weights.

mod clean;
mod config;
mod error;
mod html_entities;
mod model;
mod resnet;
mod text;
mod tokenizer;

pub use clean::clean_prompt;
pub use config::ClipConfig;
pub use error::ClipError;
pub use model::Clip;
pub use tokenizer::{
    build_tokenizer_json, bytes_to_unicode, read_merges, ClipTokenizer, CONTEXT_LENGTH, EOT_TOKEN,
    SOT_TOKEN, VOCAB_SIZE,
};
