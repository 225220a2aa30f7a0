//! Errors of the tasks module.

/// Why a task could not be made or reset.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    #[error("unknown task `{name}`; valid tasks are: {}", valid.join(", "))]
    UnknownTask { name: String, valid: Vec<String> },
    #[error("task file `{file}` is invalid: {message}")]
    Config { file: String, message: String },
    #[error("could not build a `{task}` scene for seed {seed}: {reason}")]
    Scene {
        task: String,
        seed: u64,
        reason: String,
    },
    #[error("template `{template}` names the slot `{{{slot}}}`, but the goal only has: {}", available.join(", "))]
    MissingSlot {
        template: String,
        slot: String,
        available: Vec<String>,
    },
    #[error("template `{template}` is malformed: {reason}")]
    Template { template: String, reason: String },
    #[error("unknown split `{0}`; expected train, val or test")]
    UnknownSplit(String),
}
