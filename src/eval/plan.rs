//! From what the user asked (`--task`, `--prompts`, `--episodes`, `--split`, `--first-seed`,
//! `--agent`) to a checked [`SweepDef`]: unknown tasks and bad templates are refused here,
//! before any episode runs.

use super::agent_spec::AgentSpec;
use super::error::EvalError;
use super::prompts::PromptSet;
use super::sweep::{SweepDef, TaskTemplates};
use crate::render::ObservationSource;
use crate::sim::World;
use crate::tasks::Template;
use crate::tasks::{make_task_in, split_seeds, task_names, Split, TaskError};
use std::collections::BTreeSet;
use std::path::PathBuf;

/// A sweep as asked for on the command line.
#[derive(Debug, Clone)]
pub struct SweepRequest {
    /// Task names (duplicates are dropped, order kept).
    pub tasks: Vec<String>,
    /// A prompt file or folder; `None` = each task's own template.
    pub prompts: Option<PathBuf>,
    pub episodes: usize,
    pub split: Split,
    pub first_seed: Option<u64>,
    pub agent: AgentSpec,
    /// What the agent sees (top-down maps or fused camera renders).
    pub observation: ObservationSource,
}

fn task_error(name: &str, e: TaskError) -> EvalError {
    match e {
        TaskError::UnknownTask { name, valid } => EvalError::UnknownTask {
            name,
            valid: valid.join(", "),
        },
        other => EvalError::Task {
            task: name.to_string(),
            message: other.to_string(),
        },
    }
}

/// Checks the request and returns the sweep it defines.
pub fn plan_sweep(req: &SweepRequest) -> Result<SweepDef, EvalError> {
    let mut names: Vec<String> = Vec::new();
    for t in &req.tasks {
        let t = t.trim();
        if !t.is_empty() && !names.iter().any(|n| n == t) {
            names.push(t.to_string());
        }
    }
    if names.is_empty() {
        return Err(EvalError::NoTasks {
            valid: task_names().join(", "),
        });
    }
    if req.episodes == 0 {
        return Err(EvalError::NoEpisodes(0));
    }
    let first = req.first_seed.unwrap_or_else(|| req.split.first_seed());
    if first.checked_add(2 * (req.episodes as u64 - 1)).is_none() {
        return Err(EvalError::SeedOverflow {
            first,
            episodes: req.episodes,
        });
    }
    let seeds = split_seeds(req.split, req.episodes, req.first_seed);
    let prompts = req.prompts.as_deref().map(PromptSet::load).transpose()?;
    let mut tasks = Vec::new();
    for name in &names {
        let mut task = make_task_in(name, req.split).map_err(|e| task_error(name, e))?;
        let default = task.default_template();
        let Some(set) = &prompts else {
            tasks.push(TaskTemplates {
                task: name.clone(),
                templates: vec![default],
                from_prompts: false,
            });
            continue;
        };
        let file = set.for_task(name)?;
        // The slot names are fixed per task; one scene tells them.
        let mut world = World::new();
        task.reset(&mut world, seeds[0])
            .map_err(|e| task_error(name, e))?;
        let allowed: BTreeSet<String> = task.slots().into_keys().collect();
        let required: BTreeSet<String> = Template::parse(&default)
            .map(|t| t.placeholders().iter().cloned().collect())
            .unwrap_or_default();
        file.check(name, &allowed, &required, &default)?;
        tasks.push(TaskTemplates {
            task: name.clone(),
            templates: file.texts(),
            from_prompts: true,
        });
    }
    Ok(SweepDef {
        tasks,
        split: req.split.as_str().to_string(),
        seeds,
        agent: req.agent.name().to_string(),
        weights: req.agent.weights_label(),
        observation: match req.observation {
            ObservationSource::TopDown => None,
            other => Some(other.to_string()),
        },
    })
}
