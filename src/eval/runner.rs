//! Runs the episodes of a sweep (or of one shard), resuming from `--out`, reporting progress.

use super::error::EvalError;
use super::meta::{self, Meta};
use super::record::{EpisodeOutcome, EpisodeRecord};
use super::report::SweepReport;
use super::shard::Shard;
use super::store::EpisodeStore;
use super::sweep::{Job, SweepDef};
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

/// What a sweep reports as it goes (the command line draws a progress bar with it).
pub trait Progress {
    /// The sweep will run `total` episodes.
    fn start(&self, _total: usize) {}
    /// A line about the episode running now, or the mean so far.
    fn message(&self, _text: String) {}
    /// Episodes read back from `--out` took no time: estimates should restart from new ones.
    fn restart_estimate(&self) {}
    /// One more episode finished.
    fn advance(&self) {}
    fn finish(&self) {}
}

/// Reports nothing.
pub struct Silent;

impl Progress for Silent {}

/// Runs the jobs of `def` that `opts.shard` owns (all without a shard), skipping those already
/// in `opts.store`, and returns the report of every finished one.
pub fn run_sweep(
    def: &SweepDef,
    source: &mut dyn EpisodeSource,
    opts: &RunOptions,
    progress: &dyn Progress,
) -> Result<SweepReport, EvalError> {
    let jobs: Vec<Job> = def
        .jobs()
        .into_iter()
        .filter(|j| opts.shard.is_none_or(|s| s.owns(j.index)))
        .collect();
    progress.start(jobs.len());
    let started = Instant::now();
    let mut records = Vec::with_capacity(jobs.len());
    let mut reward_sum = 0.0;
    let mut new_episodes = 0usize;
    let mut resumed_since_new = false;
    for job in &jobs {
        let stored = match opts.store {
            Some(store) => store.get(job)?,
            None => None,
        };
        let rec = match stored {
            Some(rec) => {
                resumed_since_new = true;
                rec
            }
            None => {
                if opts.max_new_episodes.is_some_and(|m| new_episodes >= m) {
                    break;
                }
                if resumed_since_new {
                    // Episodes read back from --out took no time: estimate from new ones only.
                    progress.restart_estimate();
                    resumed_since_new = false;
                }
                progress.message(format!(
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
        progress.message(format!(
            "mean reward {}",
            mean_text(reward_sum, records.len())
        ));
        progress.advance();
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

#[cfg(test)]
mod tests {
    use super::super::sweep::tests::def;
    use super::*;

    /// Scores each job by its position, counting the episodes it is asked to play.
    struct Fake {
        played: Vec<usize>,
    }

    impl EpisodeSource for Fake {
        fn run(&mut self, job: &Job) -> Result<EpisodeOutcome, EvalError> {
            self.played.push(job.index);
            let r = (job.index % 4) as f64 / 3.0;
            Ok(EpisodeOutcome {
                instruction: job.template.clone(),
                rewards: vec![r],
                total_reward: r,
                steps: 1,
                success: r >= 1.0,
                missed_picks: 0,
                picked_goal: 1,
                picked_other: 0,
                picked_nothing: 0,
            })
        }
    }

    #[test]
    fn resumed_run_plays_only_missing_episodes() {
        let dir = tempfile::tempdir().unwrap();
        let store = EpisodeStore::open(dir.path(), &def()).unwrap();
        let bar = Silent;
        let mut fake = Fake { played: vec![] };
        let opts = RunOptions {
            store: Some(&store),
            max_new_episodes: Some(4),
            ..Default::default()
        };
        let part = run_sweep(&def(), &mut fake, &opts, &bar).unwrap();
        assert_eq!(fake.played, vec![0, 1, 2, 3]);
        assert!(!part.meta.complete);
        let mut fake = Fake { played: vec![] };
        let opts = RunOptions {
            store: Some(&store),
            ..Default::default()
        };
        let rest = run_sweep(&def(), &mut fake, &opts, &bar).unwrap();
        assert_eq!(fake.played, (4..9).collect::<Vec<_>>());
        assert!(rest.meta.complete);
        let whole = run_sweep(
            &def(),
            &mut Fake { played: vec![] },
            &RunOptions::default(),
            &bar,
        )
        .unwrap();
        assert_eq!(
            (&rest.summary, &rest.episodes),
            (&whole.summary, &whole.episodes)
        );
    }

    #[test]
    fn shards_sharing_one_folder_complete_the_sweep() {
        let dir = tempfile::tempdir().unwrap();
        let store = EpisodeStore::open(dir.path(), &def()).unwrap();
        let bar = Silent;
        for index in 1..=2 {
            let opts = RunOptions {
                shard: Some(Shard { index, count: 2 }),
                store: Some(&store),
                ..Default::default()
            };
            run_sweep(&def(), &mut Fake { played: vec![] }, &opts, &bar).unwrap();
        }
        let mut fake = Fake { played: vec![] };
        let opts = RunOptions {
            store: Some(&store),
            ..Default::default()
        };
        let all = run_sweep(&def(), &mut fake, &opts, &bar).unwrap();
        assert!(fake.played.is_empty(), "{:?}", fake.played);
        assert!(all.meta.complete && all.episodes.len() == 9);
    }

    #[test]
    fn shard_plays_its_slice() {
        let bar = Silent;
        let mut fake = Fake { played: vec![] };
        let opts = RunOptions {
            shard: Some(Shard { index: 2, count: 3 }),
            ..Default::default()
        };
        let r = run_sweep(&def(), &mut fake, &opts, &bar).unwrap();
        assert_eq!(fake.played, vec![1, 4, 7]);
        assert_eq!(r.meta.finished_episodes, 3);
        assert_eq!(r.meta.planned_episodes, 9);
        assert!(r.meta.complete);
    }

    #[test]
    fn failing_episode_stops_the_sweep_with_its_error() {
        struct Broken;
        impl EpisodeSource for Broken {
            fn run(&mut self, job: &Job) -> Result<EpisodeOutcome, EvalError> {
                Err(EvalError::Episode {
                    task: job.task.clone(),
                    seed: job.seed,
                    message: "boom".into(),
                })
            }
        }
        let err = run_sweep(&def(), &mut Broken, &RunOptions::default(), &Silent).unwrap_err();
        assert_eq!(err.to_string(), "task a, seed 10001: boom");
    }
}
