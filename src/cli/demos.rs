//! `cliport demos`: scripted-expert demonstrations, one safetensors file per successful episode;
//! with `--relabel`, a learned agent's rollouts labelled by the expert (DAgger).

use anyhow::{bail, Context};
use clap::Args;
use cliport::data::{episode_file_name, write_episode, EpisodeData};
use cliport::episode::{run_episode_with, EpisodeOptions, Policy, StepRecord};
use cliport::eval::{build_agent, AgentSpec};
use cliport::tasks::{make_task_in, task_names, Split};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct DemosArgs {
    /// Task variant, e.g. packing-boxes-pairs-seen-colors (see `cliport demos --task list`).
    #[arg(long)]
    task: String,
    /// Split: train (seeds 0, 2, 4, …), val (1, 3, 5, …) or test (10001, 10003, …). It also picks
    /// the colours/shapes of unseen variants (train colours for train, eval colours otherwise).
    #[arg(long, value_parser = parse_split)]
    split: Split,
    /// Number of episodes to store: successful ones (failed seeds are skipped, as in the
    /// original); with --relabel, every rollout.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    n: u64,
    /// Folder for the episode files `NNNNNN-SEED.safetensors` (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// First seed instead of the split's own (following seeds step by 2).
    #[arg(long)]
    first_seed: Option<u64>,
    /// DAgger-style relabelling: a learned agent (a bundle folder such as weights/tabletop-fast,
    /// or a weight file) acts, and the expert labels every state it reaches; those labels are
    /// what the files store. Every episode is kept, solved or not. After a pick that held
    /// nothing the expert acts once (the unchanged scene would repeat), and that repeated
    /// state is stored only once. Train on the folder beside the plain demos.
    #[arg(long, value_name = "WEIGHTS")]
    relabel: Option<PathBuf>,
    // The observations stored (and, with --relabel, the ones the agent acts on).
    #[command(flatten)]
    observation: super::observation_arg::ObservationArg,
}

fn parse_split(s: &str) -> Result<Split, String> {
    s.parse::<Split>().map_err(|e| e.to_string())
}

/// Seeds tried per requested episode before giving up (the expert normally solves > 97 %).
const MAX_TRIES_PER_EPISODE: u64 = 5;

pub fn main(args: DemosArgs) -> anyhow::Result<()> {
    if args.task == "list" {
        println!("{}", task_names().join("\n"));
        return Ok(());
    }
    let mut task = make_task_in(&args.task, args.split)?;
    let mut agent = match &args.relabel {
        Some(path) => {
            // A folder or a weight file: `resolve_weights` takes either as `weights`.
            let spec = AgentSpec::Cliport {
                weights: Some(path.clone()),
                checkpoint: None,
            };
            super::prefer_threads_for(&spec);
            build_agent(&spec)?
        }
        None => {
            cliport::threads::fix_op_threads(None);
            None
        }
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create the output folder `{}`", args.out.display()))?;
    // Fail before the first episode if the folder is not writable.
    tempfile::Builder::new()
        .prefix(".cliport-write-test-")
        .tempfile_in(&args.out)
        .with_context(|| {
            format!(
                "the output folder `{}` is not writable; choose another --out",
                args.out.display()
            )
        })?;

    let bar = ProgressBar::new(args.n);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} episodes  {msg}  [{elapsed_precise}, eta {eta}]",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let first = args.first_seed.unwrap_or_else(|| args.split.first_seed());
    let opts = EpisodeOptions {
        observation: args.observation.observation,
        ..Default::default()
    };
    let (mut saved, mut tried) = (0u64, 0u64);
    let mut total_reward = 0.0;
    while saved < args.n {
        if tried >= args.n * MAX_TRIES_PER_EPISODE {
            bar.abandon();
            bail!(
                "only {saved} of {tried} `{}` episodes were solved (or, with --relabel, labelled); stored {saved} of the {} asked for in `{}`",
                args.task,
                args.n,
                args.out.display()
            );
        }
        let seed = first + 2 * tried;
        tried += 1;
        let mut steps: Vec<StepRecord> = Vec::new();
        let policy = match agent.as_mut() {
            Some(a) => Policy::Relabel(a.as_mut()),
            None => Policy::Oracle,
        };
        let result = run_episode_with(task.as_mut(), seed, policy, &opts, &mut |s, _| {
            steps.push(s.clone())
        })
        .with_context(|| format!("episode with seed {seed}"))?;
        let episode = match agent {
            Some(_) => Some(EpisodeData::from_relabelled_run(
                args.split.as_str(),
                steps,
                &result,
            ))
            .filter(|ep| ep.steps() > 0),
            None => result
                .success
                .then(|| EpisodeData::from_run(args.split.as_str(), steps, &result)),
        };
        if let Some(ep) = episode {
            let path = args.out.join(episode_file_name(saved as usize, seed));
            write_episode(&path, &ep)?;
            saved += 1;
            bar.inc(1);
        }
        total_reward += result.total_reward;
        bar.set_message(match agent {
            Some(_) => format!(
                "seed {seed}, mean reward of the rollouts {:.3}",
                total_reward / tried as f64
            ),
            None => format!("seed {seed}, {saved} solved of {tried}"),
        });
    }
    bar.finish();
    eprintln!(
        "stored {saved} `{}` {} episodes in `{}` ({} seeds tried)",
        args.task,
        args.split,
        args.out.display(),
        tried
    );
    Ok(())
}
