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

/// Declares [`Error`] with one boxed, transparent variant per module error, and the `From`
/// that boxes it (so a `Result<T, Error>` stays small and `?` works across modules).
macro_rules! module_errors {
    ($($(#[$cfg:meta])* $variant:ident($ty:ty),)*) => {
        /// Each variant boxes its module's error and reports it transparently, with its source
        /// chain.
        #[derive(Debug, thiserror::Error)]
        pub enum Error {
            $($(#[$cfg])* #[error(transparent)] $variant(Box<$ty>),)*
        }

        $($(#[$cfg])* impl From<$ty> for Error {
            fn from(e: $ty) -> Self {
                Self::$variant(Box::new(e))
            }
        })*
    };
}

module_errors! {
    Task(TaskError),
    Template(TemplateError),
    Sim(SimError),
    Episode(EpisodeError),
    Agent(AgentError),
    Load(LoadError),
    Bundle(BundleError),
    Clip(ClipError),
    Checkpoint(CheckpointError),
    Data(DataError),
    Picture(PictureError),
    Candle(candle_core::Error),
    #[cfg(feature = "eval")]
    Eval(crate::eval::EvalError),
    #[cfg(feature = "train")]
    Train(crate::train::TrainError),
    #[cfg(feature = "pictures")]
    Viz(crate::viz::VizError),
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
