//! What can go wrong when reading weights.

use std::path::PathBuf;

/// A tensor whose shape differs from the one the model needs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WrongShape {
    pub key: String,
    pub expected: Vec<usize>,
    pub found: Vec<usize>,
}

/// Errors of the `checkpoint` module.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The file is not what it should be (not a zip, truncated, corrupt pickle, bad header...).
    #[error("{path} is not a readable {expected}: {what}")]
    Format {
        path: PathBuf,
        expected: &'static str,
        what: String,
    },
    /// The file breaks one rule of its format (safetensors header, torch-zip pickle limits):
    /// the message names the file, the rule and what broke it.
    #[error("{path} is not a valid {format}: it breaks the rule \"{rule}\" ({detail})")]
    Rule {
        path: PathBuf,
        format: &'static str,
        rule: &'static str,
        detail: String,
    },
    /// The named entry (for example `state_dict`) or prefix is not in the file.
    #[error("{path}: {what}")]
    NotFound { path: PathBuf, what: String },
    /// Keys and shapes do not match what the model needs: every problem at once.
    #[error("{}", mismatch_message(.source_name, .missing, .unexpected, .wrong_shape))]
    Mismatch {
        source_name: String,
        missing: Vec<(String, Vec<usize>)>,
        unexpected: Vec<String>,
        wrong_shape: Vec<WrongShape>,
    },
    /// A tensor operation failed.
    #[error("tensor: {0}")]
    Candle(#[from] candle_core::Error),
}

fn mismatch_message(
    source_name: &str,
    missing: &[(String, Vec<usize>)],
    unexpected: &[String],
    wrong: &[WrongShape],
) -> String {
    let mut s = format!(
        "the weights in {source_name} do not fit the model: {} missing, {} unexpected, {} of the wrong shape",
        missing.len(),
        unexpected.len(),
        wrong.len()
    );
    for (k, shape) in missing {
        s.push_str(&format!("\n  missing     {k} {shape:?}"));
    }
    for k in unexpected {
        s.push_str(&format!("\n  unexpected  {k}"));
    }
    for w in wrong {
        s.push_str(&format!(
            "\n  wrong shape {} expected {:?} found {:?}",
            w.key, w.expected, w.found
        ));
    }
    s.push_str("\n(is it a checkpoint of this configuration? pick the right preset or prefix)");
    s
}
