//! The real episode source: the simulator, a task per job and the chosen agent, through the
//! one episode loop (`crate::episode`). Optionally saves pictures of every episode.

use super::error::EvalError;
use super::record::EpisodeOutcome;
use super::runner::EpisodeSource;
use super::sweep::Job;
use crate::agent::Agent;
use crate::episode::{run_episode_with, EpisodeOptions, Policy};
use crate::render::ObservationSource;
use crate::tasks::{make_task_in, Split, Task};
use crate::viz::EpisodeRecorder;
use std::collections::btree_map::{BTreeMap, Entry};
use std::path::{Path, PathBuf};

/// Plays sweep jobs in the simulator.
pub struct SimEpisodes {
    split: Split,
    tasks: BTreeMap<String, Box<dyn Task>>,
    agent: Option<Box<dyn Agent>>,
    save_dir: Option<PathBuf>,
    observation: ObservationSource,
}

impl SimEpisodes {
    /// `agent: None` = the scripted expert. With `save_dir`, each episode's pictures go to
    /// `save_dir/<task>/t<template>-s<seed>/`.
    pub fn new(split: Split, agent: Option<Box<dyn Agent>>, save_dir: Option<&Path>) -> Self {
        Self {
            split,
            tasks: BTreeMap::new(),
            agent,
            save_dir: save_dir.map(Path::to_path_buf),
            observation: ObservationSource::TopDown,
        }
    }

    /// The same source with the agent seeing `observation` (default: the top-down maps).
    pub fn with_observation(mut self, observation: ObservationSource) -> Self {
        self.observation = observation;
        self
    }

    /// Where the pictures of `job` go (when saving).
    pub fn picture_dir(save_dir: &Path, job: &Job) -> PathBuf {
        save_dir
            .join(&job.task)
            .join(format!("t{:02}-s{}", job.template_index, job.seed))
    }
}

impl EpisodeSource for SimEpisodes {
    fn run(&mut self, job: &Job) -> Result<EpisodeOutcome, EvalError> {
        let fail = |message: String| EvalError::Episode {
            task: job.task.clone(),
            seed: job.seed,
            message,
        };
        let task = match self.tasks.entry(job.task.clone()) {
            Entry::Occupied(e) => e.into_mut(),
            Entry::Vacant(e) => {
                e.insert(make_task_in(&job.task, self.split).map_err(|e| fail(e.to_string()))?)
            }
        };
        let opts = EpisodeOptions {
            max_steps: None,
            template: job.from_prompts.then(|| job.template.clone()),
            observation: self.observation,
            keep_camera_frames: false,
        };
        let policy = match self.agent.as_mut() {
            Some(a) => Policy::Agent(a.as_mut()),
            None => Policy::Oracle,
        };
        let mut recorder = self
            .save_dir
            .as_deref()
            .map(|d| EpisodeRecorder::new(&Self::picture_dir(d, job)));
        let result = run_episode_with(task.as_mut(), job.seed, policy, &opts, &mut |step, aff| {
            if let Some(r) = recorder.as_mut() {
                r.on_step(
                    step.index,
                    &step.obs,
                    &step.instruction,
                    &step.action,
                    aff,
                    step.reward,
                );
            }
        })
        .map_err(|e| fail(e.to_string()))?;
        if let Some(mut r) = recorder {
            r.on_final(
                &result.final_observation,
                &result.instruction,
                result.steps,
                result.total_reward,
            );
            r.finish().map_err(|e| EvalError::Viz(e.to_string()))?;
        }
        Ok(EpisodeOutcome {
            instruction: result.instruction,
            rewards: result.rewards,
            total_reward: result.total_reward,
            steps: result.steps,
            success: result.success,
            missed_picks: result.missed_picks,
            picked_goal: result.picked_goal,
            picked_other: result.picked_other,
            picked_nothing: result.missed_picks,
        })
    }
}
