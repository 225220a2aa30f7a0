//! Everything that can stop a sweep, each saying what to do about it.

use super::merge::MergeError;
use super::prompts::PromptError;
use super::report::ReportError;
use super::shard::ShardError;
use super::store::StoreError;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Prompt(#[from] PromptError),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Report(#[from] ReportError),
    #[error(transparent)]
    Shard(#[from] ShardError),
    #[error(transparent)]
    Merge(#[from] MergeError),
    #[error("unknown task {name:?}; valid tasks: {valid}")]
    UnknownTask { name: String, valid: String },
    #[error("no tasks given: pass --task NAME[,NAME…] (valid tasks: {valid})")]
    NoTasks { valid: String },
    #[error("--episodes must be at least 1 (found {0})")]
    NoEpisodes(usize),
    #[error("--first-seed {first} with {episodes} episodes runs past the largest seed; choose a smaller first seed")]
    SeedOverflow { first: u64, episodes: usize },
    #[error(transparent)]
    Bundle(#[from] crate::bundle::BundleError),
    #[error("cannot load the CLIPort agent from {path}: {source}")]
    ModelLoad {
        path: std::path::PathBuf,
        source: Box<crate::model::LoadError>,
    },
    #[error("task {task}: {message}")]
    Task { task: String, message: String },
    #[error("task {task}, seed {seed}: {message}")]
    Episode {
        task: String,
        seed: u64,
        message: String,
    },
    #[error("pictures: {0}")]
    Viz(String),
    #[error("the agent failed: {0}")]
    Agent(#[from] crate::agent::AgentError),
    #[error("the network failed: {0}")]
    Model(#[from] candle_core::Error),
}
