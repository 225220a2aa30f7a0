//! The one owner of the weight folders' layout: bundles, training checkpoints and loose weight
//! files — how to recognise and describe them, and which file a request names. Knows files,
//! not tensors: the model reads what this finds.

mod layout;
mod resolve;

pub use layout::{
    describe, is_checkpoint_folder, recognise, FolderKind, BUNDLE_CONFIG, BUNDLE_MANIFEST,
    BUNDLE_TOKENIZER, BUNDLE_WEIGHTS, CHECKPOINT_MODEL, CHECKPOINT_OPTIMIZER, CHECKPOINT_STATE,
};
pub use resolve::{default_bundle, resolve_weights, BundleError, DEFAULT_BUNDLE, WEIGHTS_ENV};
