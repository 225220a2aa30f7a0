//! Why a picture could not be made or saved.

#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("cannot write {path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
    #[error("cannot encode {what}: {detail}")]
    Encode { what: &'static str, detail: String },
    #[error("cannot draw {what}: {detail}")]
    Draw { what: &'static str, detail: String },
}
