//! What a program that embeds cliport needs, in one `use cliport::prelude::*;`: the
//! environment and its tasks, the vocabulary of observations and actions, the agents and the
//! one episode loop.
//!
//! ```no_run
//! use cliport::prelude::*;
//!
//! let mut agent = CliportAgent::load(&default_weights()?, None)?;
//! let mut task = make_task_in("put-block-in-bowl-seen-colors", Split::Test)?;
//! let result = run_episode(task.as_mut(), 10001, Policy::Agent(&mut agent), &EpisodeOptions::default())?;
//! println!("score {:.3}", result.total_reward);
//! # Ok::<(), cliport::Error>(())
//! ```

pub use crate::agent::{Agent, AgentError, CliportAgent};
pub use crate::bundle::resolve_weights;
pub use crate::env::{Env, StepOutcome};
pub use crate::episode::{
    run_episode, run_episode_with, EpisodeOptions, EpisodeResult, Policy, StepRecord,
};
pub use crate::error::{Error, Result};
pub use crate::model::ModelConfig;
pub use crate::render::ObservationSource;
pub use crate::tasks::{make_task_in, task_names, Split, Task};
pub use crate::vocab::{Action, Observation, Pixel, Pose, RotIndex, Rotations};

/// The shipped bundle's weight file (`weights/tabletop-fast/model.safetensors`, or
/// `$CLIPORT_WEIGHTS`; see [`crate::bundle::default_bundle`]).
pub fn default_weights() -> Result<std::path::PathBuf> {
    Ok(resolve_weights(None, None)?)
}
