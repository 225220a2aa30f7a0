//! Errors of training.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("training data: {0}")]
    Data(String),
    #[error(transparent)]
    Episodes(#[from] crate::data::DataError),
    #[error(transparent)]
    Checkpoint(#[from] crate::checkpoint::CheckpointError),
    #[error(transparent)]
    Clip(#[from] crate::clip::ClipError),
    #[error(transparent)]
    Task(#[from] crate::tasks::TaskError),
    #[error(transparent)]
    Episode(#[from] crate::episode::EpisodeError),
    #[error("`{path}`: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// Writing a checkpoint's tensors failed (a full disk, …); candle's error is the source.
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: candle_core::Error,
    },
    #[error("`{path}` is not a training checkpoint: {why}")]
    BadCheckpoint { path: PathBuf, why: String },
    #[error("model: {0}")]
    Candle(#[from] candle_core::Error),
}

impl TrainError {
    pub fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
