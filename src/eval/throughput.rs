//! Eval throughput for `cliport bench`: whole episodes per minute, per task.

use super::agent_spec::{build_agent, AgentSpec};
use super::error::EvalError;
use super::runner::EpisodeSource;
use super::sim_source::SimEpisodes;
use super::sweep::Job;
use crate::tasks::{split_seeds, Split};
use serde::Serialize;
use std::time::Instant;

/// Throughput of one task.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Throughput {
    pub task: String,
    pub agent: String,
    pub episodes: usize,
    pub wall_s: f64,
    pub episodes_per_minute: f64,
    pub mean_reward: f64,
}

/// Runs `episodes` test-split episodes of each task with `agent` (the task's own instruction)
/// and times them. Use it from `cliport bench`.
pub fn eval_throughput(
    tasks: &[String],
    episodes: usize,
    agent: &AgentSpec,
) -> Result<Vec<Throughput>, EvalError> {
    if episodes == 0 {
        return Err(EvalError::NoEpisodes(0));
    }
    let mut source = SimEpisodes::new(Split::Test, build_agent(agent)?, None);
    let mut out = Vec::new();
    for task in tasks {
        let started = Instant::now();
        let mut reward = 0.0;
        for (i, seed) in split_seeds(Split::Test, episodes, None)
            .into_iter()
            .enumerate()
        {
            let job = Job {
                index: i,
                task: task.clone(),
                template_index: 0,
                template: String::new(),
                from_prompts: false,
                seed,
            };
            reward += source.run(&job)?.total_reward;
        }
        let wall_s = started.elapsed().as_secs_f64();
        out.push(Throughput {
            task: task.clone(),
            agent: agent.name().to_string(),
            episodes,
            wall_s,
            episodes_per_minute: episodes as f64 * 60.0 / wall_s.max(1e-9),
            mean_reward: reward / episodes as f64,
        });
    }
    Ok(out)
}
