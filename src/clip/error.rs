//! What can go wrong when tokenizing, building or loading CLIP.

use std::path::PathBuf;

/// Errors of the `clip` module; each says what was expected, what was found and what to do.
#[derive(Debug, thiserror::Error)]
pub enum ClipError {
    /// The prompt needs more tokens than CLIP's context holds (the reference raises too).
    #[error(
        "the prompt {prompt:?}... needs {tokens} tokens, more than CLIP's context of {max}; \
         shorten it (the command-line tools cut it to {max} tokens and warn)"
    )]
    TooLong {
        tokens: usize,
        max: usize,
        prompt: String,
    },
    /// A tokenizer file could not be built, parsed or used.
    #[error("tokenizer: {what}")]
    Tokenizer { what: String },
    /// Reading a file failed.
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A `config.json` is missing fields or is not JSON.
    #[error("CLIP config {path}: {what}")]
    Config { path: PathBuf, what: String },
    /// A local CLIP directory lacks a file.
    #[error(
        "{dir} is not a CLIP directory: {missing} is missing \
         (expected config.json, model.safetensors and tokenizer.json)"
    )]
    MissingFile { dir: PathBuf, missing: String },
    /// The hub could not provide a model (offline, unknown id, no `hub` feature).
    #[error(
        "cannot fetch CLIP {id:?} from the Hugging Face hub: {why}. \
         Download it once (config.json, model.safetensors, tokenizer.json) and pass the \
         directory instead, e.g. `--clip /path/to/clip-dir`"
    )]
    Hub { id: String, why: String },
    /// Weights did not match the model (one error lists every problem).
    #[error(transparent)]
    Checkpoint(#[from] crate::checkpoint::CheckpointError),
    /// The tensor computation failed (wrong input shape, ...).
    #[error("CLIP computation: {0}")]
    Candle(#[from] candle_core::Error),
}
