//! Runs the episodes of a sweep (or of one shard), resuming from `--out`, with a progress bar.

use super::error::EvalError;
use super::meta::{self, Meta};
use super::record::{EpisodeOutcome, EpisodeRecord};
use super::report::SweepReport;
use super::shard::Shard;
use super::store::EpisodeStore;
use super::sweep::{Job, SweepDef};
use indicatif::{ProgressBar, ProgressStyle};
use std::time::Instant;

/// Whatever plays one episode of a job: the simulator with a task and an agent in the
/// program, a stand-in in tests.
pub trait EpisodeSource {
    fn run(&mut self, job: &Job) -> Result<EpisodeOutcome, EvalError>;
}

/// How to run a sweep (nothing here changes its results).
#[derive(Debug, Clone, Default)]
pub struct RunOptions<'a> {
    /// Only this slice of the jobs.
    pub shard: Option<Shard>,
    /// Reuse and keep finished episodes here.
    pub store: Option<&'a EpisodeStore>,
    /// Stop after running this many new episodes (the report then says `complete: false`).
    pub max_new_episodes: Option<usize>,
}

/// A progress bar for `len` episodes: done/total, mean reward so far, ETA.
pub fn progress_bar(len: usize) -> ProgressBar {
    let bar = ProgressBar::new(len as u64);
    let style = ProgressStyle::with_template(
        "{elapsed_precise} [{bar:30.cyan/blue}] {pos}/{len} episodes · {msg} · ETA {eta}",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar())
    .progress_chars("=> ");
    bar.set_style(style);
    bar
}

/// Runs the jobs of `def` that `opts.shard` owns (all without a shard), skipping those already
/// in `opts.store`, and returns the report of every finished one.
pub fn run_sweep(
    def: &SweepDef,
    source: &mut dyn EpisodeSource,
    opts: &RunOptions,
    progress: &ProgressBar,
) -> Result<SweepReport, EvalError> {
    let jobs: Vec<Job> = def
        .jobs()
        .into_iter()
        .filter(|j| opts.shard.is_none_or(|s| s.owns(j.index)))
        .collect();
    progress.set_length(jobs.len() as u64);
    let started = Instant::now();
    let mut records = Vec::with_capacity(jobs.len());
    let mut reward_sum = 0.0;
    let mut new_episodes = 0usize;
    for job in &jobs {
        let stored = match opts.store {
            Some(store) => store.get(job)?,
            None => None,
        };
        let rec = match stored {
            Some(rec) => rec,
            None => {
                if opts.max_new_episodes.is_some_and(|m| new_episodes >= m) {
                    break;
                }
                progress.set_message(format!(
                    "mean reward {} · {} seed {}",
                    mean_text(reward_sum, records.len()),
                    job.task,
                    job.seed
                ));
                let rec = EpisodeRecord::new(job, source.run(job)?);
                if let Some(store) = opts.store {
                    store.put(&rec)?;
                }
                new_episodes += 1;
                rec
            }
        };
        reward_sum += rec.total_reward;
        records.push(rec);
        progress.set_message(format!(
            "mean reward {}",
            mean_text(reward_sum, records.len())
        ));
        progress.inc(1);
    }
    progress.finish();
    let meta = Meta {
        weights: def.weights.clone(),
        version: meta::version(),
        git_revision: meta::git_revision(),
        machine: meta::machine(),
        wall_time_s: (started.elapsed().as_secs_f64() * 1000.0).round() / 1000.0,
        agent: def.agent.clone(),
        split: def.split.clone(),
        sweep_id: def.id(),
        shard: opts.shard,
        planned_episodes: def.len(),
        finished_episodes: records.len(),
        complete: records.len() == jobs.len(),
        sweep: def.clone(),
    };
    Ok(SweepReport::new(records, meta))
}

fn mean_text(sum: f64, n: usize) -> String {
    if n == 0 {
        "–".to_string()
    } else {
        format!("{:.3}", sum / n as f64)
    }
}
