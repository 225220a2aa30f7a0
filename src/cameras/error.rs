//! Why a camera set, a capture folder or a fusion was refused.

use std::path::PathBuf;

/// Errors of [`super`]: each names the file (or the camera set) at fault.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// A file could not be read (missing, unreadable).
    #[error("cannot read `{}`: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A camera set that does not parse or does not make sense (a non-unit quaternion, bounds
    /// holding no cell, …). `origin` is the file, or `built-in …` for the shipped set.
    #[error("camera set `{origin}`: {detail}")]
    Config { origin: String, detail: String },
    /// A camera listed in the set whose colour or depth image is not in the capture folder.
    #[error("camera `{camera}`: {detail}")]
    MissingImage { camera: String, detail: String },
    /// An image (colour PNG, depth PNG or depth .npy) that cannot be decoded, has the wrong
    /// pixel type or size, or holds an impossible value (NaN depth).
    #[error("`{}`: {detail}", path.display())]
    Image { path: PathBuf, detail: String },
    /// Frames handed to [`super::fuse`] that disagree with the camera set.
    #[error("camera `{camera}`: {detail}")]
    Frame { camera: String, detail: String },
    /// Fused maps that are not the agent's observation grid.
    #[error("{0}")]
    Grid(String),
    /// The fused observation could not be written.
    #[error("cannot write `{}`: {detail}", path.display())]
    Write { path: PathBuf, detail: String },
}
