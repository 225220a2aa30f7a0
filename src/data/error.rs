//! Errors of the data module.

use std::path::PathBuf;

/// Why an episode file or a dataset folder could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("cannot write `{path}`: {source} (is the folder writable and the disk not full?)")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot read `{path}`: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("`{path}` is not a cliport episode file: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error("`{path}` holds no episode files (*.safetensors); create some with `cliport demos --out {path}`")]
    Empty { path: PathBuf },
    #[error("episode has {observations} observations for {actions} actions; expected one more observation than actions")]
    Inconsistent { observations: usize, actions: usize },
}
