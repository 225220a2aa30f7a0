//! Validation as the original selects checkpoints: mean episode reward of the learned agent
//! (no oracle) on the first val-split episodes of each task.

use super::TrainError;
use crate::agent::CliportAgent;
use crate::clip::ClipTokenizer;
use crate::episode::{run_episode, EpisodeOptions, Policy};
use crate::model::Cliport;
use crate::tasks::{make_task_in, split_seeds, Split};
use serde::Serialize;

/// Mean reward per task and over tasks.
#[derive(Debug, Clone, Serialize)]
pub struct ValReport {
    pub per_task: Vec<(String, f64)>,
    pub mean: f64,
    pub episodes: usize,
}

/// Runs `episodes` val-split episodes of every task with the agent of `model`.
pub fn validate(
    model: Cliport,
    tasks: &[String],
    episodes: usize,
    max_steps: Option<usize>,
) -> Result<ValReport, TrainError> {
    let mut agent = CliportAgent::new(model, ClipTokenizer::bundled()?);
    let opts = EpisodeOptions {
        max_steps,
        ..Default::default()
    };
    let mut per_task = Vec::new();
    for name in tasks {
        let mut task = make_task_in(name, Split::Val)?;
        let mut total = 0.0;
        for seed in split_seeds(Split::Val, episodes, None) {
            let r = run_episode(task.as_mut(), seed, Policy::Agent(&mut agent), &opts)?;
            total += r.total_reward;
        }
        per_task.push((name.clone(), total / episodes.max(1) as f64));
    }
    let mean = per_task.iter().map(|(_, m)| m).sum::<f64>() / per_task.len().max(1) as f64;
    Ok(ValReport {
        per_task,
        mean,
        episodes,
    })
}
