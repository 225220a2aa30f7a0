//! Evaluation sweeps: tasks × instruction templates × seeds, resumable (`--out`), shardable
//! (`--shard i/n`) and mergeable, with JSON / Markdown / CSV reports.
//!
//! The flow: [`PromptSet`] (templates per task family) → [`SweepDef`] (what to run, with a
//! stable id) → [`run_sweep`] over an [`EpisodeSource`] (the simulator, or a stand-in) →
//! [`SweepReport`] → [`merge_reports`] for shards.

mod agent_spec;
mod agreement;
mod error;
mod merge;
mod meta;
mod plan;
#[cfg(feature = "diagnostics")]
mod probe;
mod prompts;
mod record;
mod report;
mod runner;
mod shard;
mod sim_source;
mod store;
mod summary;
mod sweep;
mod throughput;

pub use crate::tasks::{Template, TemplateError};
pub use agent_spec::{
    build_agent, default_bundle, load_cliport_agent, preferred_op_threads, resolve_weights,
    AgentSpec, BUNDLE_CONFIG, BUNDLE_TOKENIZER, BUNDLE_WEIGHTS, DEFAULT_BUNDLE, WEIGHTS_ENV,
};
pub use agreement::{action_agreement, Agreement};
pub use error::EvalError;
pub use merge::{merge_reports, MergeError};
pub use meta::Meta;
pub use plan::{plan_sweep, SweepRequest};
#[cfg(feature = "diagnostics")]
pub use probe::{
    exchange_instruction, probe_table, probe_task, run_probe, Exchange, ProbeRequest, ProbeRow,
    PROBE_STAGES,
};
pub use prompts::{PromptError, PromptFile, PromptLine, PromptSet};
pub use record::{quantize, EpisodeOutcome, EpisodeRecord};
pub use report::{ReportError, SweepReport};
pub use runner::{run_sweep, EpisodeSource, Progress, RunOptions, Silent};
pub use shard::{Shard, ShardError};
pub use sim_source::SimEpisodes;
pub use store::{EpisodeStore, StoreError};
pub use summary::{summarize, SummaryRow};
pub use sweep::{Job, SweepDef, TaskTemplates};
pub use throughput::{eval_throughput, Throughput};
