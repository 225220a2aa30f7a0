//! `cliport::Error`: one error type for programs that embed the library. Each variant wraps a
//! module's own error and keeps it as the source (candle's errors stay candle errors inside
//! [`AgentError::Model`] and [`LoadError`]), so `?` works across modules and nothing is
//! flattened into text.

use crate::agent::AgentError;
use crate::bundle::BundleError;
use crate::checkpoint::CheckpointError;
use crate::clip::ClipError;
use crate::data::DataError;
use crate::episode::EpisodeError;
use crate::model::LoadError;
use crate::render::picture::PictureError;
use crate::sim::SimError;
use crate::tasks::{TaskError, TemplateError};

/// Each variant boxes its module's error (so a `Result<T, Error>` stays small) and reports it
/// transparently, with its source chain.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Task(Box<TaskError>),
    #[error(transparent)]
    Template(Box<TemplateError>),
    #[error(transparent)]
    Sim(Box<SimError>),
    #[error(transparent)]
    Episode(Box<EpisodeError>),
    #[error(transparent)]
    Agent(Box<AgentError>),
    #[error(transparent)]
    Load(Box<LoadError>),
    #[error(transparent)]
    Bundle(Box<BundleError>),
    #[error(transparent)]
    Clip(Box<ClipError>),
    #[error(transparent)]
    Checkpoint(Box<CheckpointError>),
    #[error(transparent)]
    Data(Box<DataError>),
    #[error(transparent)]
    Picture(Box<PictureError>),
    #[error(transparent)]
    Candle(Box<candle_core::Error>),
    #[cfg(feature = "eval")]
    #[error(transparent)]
    Eval(Box<crate::eval::EvalError>),
    #[cfg(feature = "train")]
    #[error(transparent)]
    Train(Box<crate::train::TrainError>),
    #[cfg(feature = "pictures")]
    #[error(transparent)]
    Viz(Box<crate::viz::VizError>),
}

impl From<TaskError> for Error {
    fn from(e: TaskError) -> Self {
        Self::Task(Box::new(e))
    }
}

impl From<TemplateError> for Error {
    fn from(e: TemplateError) -> Self {
        Self::Template(Box::new(e))
    }
}

impl From<SimError> for Error {
    fn from(e: SimError) -> Self {
        Self::Sim(Box::new(e))
    }
}

impl From<EpisodeError> for Error {
    fn from(e: EpisodeError) -> Self {
        Self::Episode(Box::new(e))
    }
}

impl From<AgentError> for Error {
    fn from(e: AgentError) -> Self {
        Self::Agent(Box::new(e))
    }
}

impl From<LoadError> for Error {
    fn from(e: LoadError) -> Self {
        Self::Load(Box::new(e))
    }
}

impl From<BundleError> for Error {
    fn from(e: BundleError) -> Self {
        Self::Bundle(Box::new(e))
    }
}

impl From<ClipError> for Error {
    fn from(e: ClipError) -> Self {
        Self::Clip(Box::new(e))
    }
}

impl From<CheckpointError> for Error {
    fn from(e: CheckpointError) -> Self {
        Self::Checkpoint(Box::new(e))
    }
}

impl From<DataError> for Error {
    fn from(e: DataError) -> Self {
        Self::Data(Box::new(e))
    }
}

impl From<PictureError> for Error {
    fn from(e: PictureError) -> Self {
        Self::Picture(Box::new(e))
    }
}

impl From<candle_core::Error> for Error {
    fn from(e: candle_core::Error) -> Self {
        Self::Candle(Box::new(e))
    }
}

#[cfg(feature = "eval")]
impl From<crate::eval::EvalError> for Error {
    fn from(e: crate::eval::EvalError) -> Self {
        Self::Eval(Box::new(e))
    }
}

#[cfg(feature = "train")]
impl From<crate::train::TrainError> for Error {
    fn from(e: crate::train::TrainError) -> Self {
        Self::Train(Box::new(e))
    }
}

#[cfg(feature = "pictures")]
impl From<crate::viz::VizError> for Error {
    fn from(e: crate::viz::VizError) -> Self {
        Self::Viz(Box::new(e))
    }
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    #[test]
    fn module_errors_convert_and_keep_their_source() {
        let e: Error = crate::tasks::make_task_in("no-such-task", crate::tasks::Split::Test)
            .map(|_| ())
            .unwrap_err()
            .into();
        assert!(matches!(e, Error::Task(_)));
        assert!(e.to_string().contains("no-such-task"), "{e}");
        let candle = candle_core::Error::Msg("shape mismatch".into());
        let e: Error = AgentError::from(candle).into();
        let Error::Agent(agent) = &e else {
            panic!("{e:?}")
        };
        let AgentError::Model(inner) = agent.as_ref() else {
            panic!("{e:?}")
        };
        assert!(matches!(inner, candle_core::Error::Msg(_)));
        assert!(e.to_string().contains("shape mismatch"));
        // A tokenizer failure stays a ClipError under the agent's error.
        let e = AgentError::Instruction(ClipError::Tokenizer { what: "x".into() });
        assert!(e
            .source()
            .is_some_and(|s| s.downcast_ref::<ClipError>().is_some()));
    }
}
