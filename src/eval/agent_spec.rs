//! Which agent a sweep (or `cliport run`) uses, and the one function that builds it.

use super::error::EvalError;
use crate::agent::Agent;
use std::path::PathBuf;

/// The agent asked for on the command line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AgentSpec {
    /// The scripted expert: reads the simulator state, needs no weights.
    Oracle,
    /// The learned CLIPort agent, from a weights folder or a checkpoint file (or the build's
    /// default weights when both are `None`).
    Cliport {
        weights: Option<PathBuf>,
        checkpoint: Option<PathBuf>,
    },
}

impl AgentSpec {
    /// `"oracle"` or `"cliport"` (the `agent` field of reports).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Oracle => "oracle",
            Self::Cliport { .. } => "cliport",
        }
    }

    /// Where the weights come from, as written in reports (`None` for the oracle).
    pub fn weights_label(&self) -> Option<String> {
        match self {
            Self::Oracle => None,
            Self::Cliport {
                weights: Some(w), ..
            } => Some(w.display().to_string()),
            Self::Cliport {
                checkpoint: Some(c),
                ..
            } => Some(c.display().to_string()),
            Self::Cliport { .. } => Some("default".to_string()),
        }
    }
}

/// Builds the agent for `spec`; `None` stands for the scripted expert (the episode loop's
/// `Policy::Oracle`). This is the single place where the learned agent is constructed for
/// `eval` (and `run`): connect `CliportAgent` here.
pub fn build_agent(spec: &AgentSpec) -> Result<Option<Box<dyn Agent>>, EvalError> {
    match spec {
        AgentSpec::Oracle => Ok(None),
        AgentSpec::Cliport {
            weights,
            checkpoint,
        } => {
            let from = match (weights, checkpoint) {
                (Some(w), _) => format!(" (asked for weights in {})", w.display()),
                (_, Some(c)) => format!(" (asked for checkpoint {})", c.display()),
                _ => String::new(),
            };
            Err(EvalError::ModelUnavailable { detail: from })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn oracle_needs_nothing_and_names_itself() {
        assert!(build_agent(&AgentSpec::Oracle).unwrap().is_none());
        assert_eq!(AgentSpec::Oracle.name(), "oracle");
        assert_eq!(AgentSpec::Oracle.weights_label(), None);
    }

    #[test]
    fn labels_say_where_weights_come_from() {
        let s = AgentSpec::Cliport {
            weights: None,
            checkpoint: Some("m.ckpt".into()),
        };
        assert_eq!(s.name(), "cliport");
        assert_eq!(s.weights_label().as_deref(), Some("m.ckpt"));
    }
}
