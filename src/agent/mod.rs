//! Agents: whatever turns an observation and an instruction into a pick-and-place action.

mod affordance;
mod cliport;
#[cfg(test)]
pub(crate) mod fixed;
mod observation_check;

pub use affordance::Affordances;
pub use cliport::{decision_to_action, CliportAgent, BUNDLE_TOKENIZER, BUNDLE_WEIGHTS};
pub use observation_check::{check_observation, MAX_ABS_HEIGHT};

use crate::vocab::{Action, Observation};

/// A policy acting from what it sees and what it is told.
///
/// The scripted expert is not an `Agent`: it reads the simulator's state, not the observation,
/// and is plugged into the episode loop by the tasks module.
pub trait Agent {
    /// A short name for tables and logs (`"cliport"`, …).
    fn name(&self) -> &str;
    /// Chooses the next pick and place.
    fn act(&mut self, obs: &Observation, instruction: &str) -> Result<Action, AgentError>;
    /// The affordance maps behind the last action, for whoever wants to draw them.
    fn affordances(&self) -> Option<&Affordances> {
        None
    }
}

/// Why an agent could not act.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    /// The network failed (a tensor operation); candle's error is kept as the source.
    #[error("model error: {0}")]
    Model(#[from] candle_core::Error),
    /// The instruction cannot be tokenized (empty after cleaning, or over CLIP's 77 tokens).
    #[error("bad instruction: {0}")]
    Instruction(#[source] crate::clip::ClipError),
    #[error("bad observation: {0}")]
    Observation(String),
}
