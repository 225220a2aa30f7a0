//! `cliport eval`: a sweep over tasks × instruction templates × seeds.

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use cliport::eval::{
    build_agent, plan_sweep, run_sweep, AgentSpec, EpisodeStore, RunOptions, Shard, SimEpisodes,
    SweepReport, SweepRequest,
};
use cliport::tasks::Split;
use cliport::viz::{write_reward_chart, Bar};
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum SplitArg {
    /// Validation seeds 1, 3, 5, … (unseen colours and shapes).
    Val,
    /// Test seeds 10001, 10003, … (unseen colours and shapes).
    Test,
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum AgentArg {
    /// The scripted expert (reads the simulator; ignores the instruction).
    Oracle,
    /// The learned CLIPort agent (--weights DIR or --checkpoint FILE; default: the shipped
    /// bundle in weights/tabletop-fast, or $CLIPORT_WEIGHTS).
    Cliport,
}

/// Evaluate an agent over tasks × instruction templates × seeds.
///
/// Example: cliport eval --task packing-shapes,put-block-in-bowl-unseen-colors --prompts prompts/
/// --episodes 100 --split test --json results.json --csv results.csv --chart results.svg
///
/// Every template of a prompt set is checked against each task before anything runs. The
/// Markdown table goes to stdout, the progress bar to stderr. With --out DIR each finished
/// episode is kept, so an interrupted sweep continues where it stopped when run again with
/// the same arguments; --shard i/n runs a slice that `cliport merge` joins later.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Task(s): one name or a comma-separated list (see the error message for valid names).
    #[arg(
        long = "task",
        visible_alias = "tasks",
        value_delimiter = ',',
        required = true,
        value_name = "NAME[,NAME…]"
    )]
    tasks: Vec<String>,
    /// Instruction templates: a prompt file (used for every task) or a folder of family files
    /// such as prompts/. Without it each task uses its own template.
    #[arg(long, value_name = "FILE|DIR")]
    prompts: Option<PathBuf>,
    /// Episodes (seeds) per task and template.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: u64,
    /// Which seeds (and, for unseen variants, which colours and shapes).
    #[arg(long, value_enum, default_value = "test")]
    split: SplitArg,
    /// First seed instead of the split's (seeds then go up by 2).
    #[arg(long, value_name = "S")]
    first_seed: Option<u64>,
    /// Who acts.
    #[arg(long, value_enum, default_value = "oracle")]
    agent: AgentArg,
    // With --agent cliport.
    #[command(flatten)]
    weights: super::weights_args::WeightsArgs,
    /// Write the full report (summary, episodes, meta) as JSON.
    #[arg(long, value_name = "PATH")]
    json: Option<PathBuf>,
    /// Write the summary table as CSV.
    #[arg(long, value_name = "PATH")]
    csv: Option<PathBuf>,
    /// Write a bar chart of mean reward per task and template (SVG, or PNG for a .png path).
    #[arg(long, value_name = "PATH")]
    chart: Option<PathBuf>,
    /// Keep one record per finished episode here and skip episodes already there (resume).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Run only slice i of n (1 ≤ i ≤ n) of the episodes; join the shards' --json files with
    /// `cliport merge`.
    #[arg(long, value_name = "i/n")]
    shard: Option<Shard>,
    /// Save pictures: a PNG per step and a GIF per episode under DIR/<task>/t<template>-s<seed>/,
    /// and the chart as DIR/rewards.svg.
    #[arg(long, value_name = "DIR")]
    save_dir: Option<PathBuf>,
    /// Stop after this many newly run episodes (with --out, run again to continue).
    #[arg(long, value_name = "N")]
    max_episodes: Option<usize>,
    #[command(flatten)]
    observation: super::observation_arg::ObservationArg,
}

/// Fails now, not after the sweep, if `path` cannot be written.
pub(crate) fn check_writable(path: &Path, flag: &str) -> Result<()> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).with_context(|| {
        format!(
            "{flag} {}: cannot create folder {}",
            path.display(),
            dir.display()
        )
    })?;
    tempfile::Builder::new()
        .prefix(".cliport-write-test-")
        .tempfile_in(&dir)
        .with_context(|| {
            format!(
                "{flag} {}: folder {} is not writable",
                path.display(),
                dir.display()
            )
        })?;
    if path.is_dir() {
        bail!(
            "{flag} {}: is a folder, expected a file path",
            path.display()
        );
    }
    Ok(())
}

/// The bars of a report's chart.
pub(crate) fn chart_bars(report: &SweepReport) -> Vec<Bar> {
    report
        .summary
        .iter()
        .map(|r| Bar {
            group: r.task.clone(),
            series: r.template_index,
            value: r.mean_reward,
            error: r.ci95,
        })
        .collect()
}

/// Writes the outputs a report asks for and prints the table.
pub(crate) fn emit(
    report: &SweepReport,
    json: Option<&Path>,
    csv: Option<&Path>,
    chart: Option<&Path>,
) -> Result<()> {
    print!("{}", report.to_markdown());
    if let Some(p) = json {
        report.write_json(p)?;
        eprintln!("wrote {}", p.display());
    }
    if let Some(p) = csv {
        report.write_csv(p)?;
        eprintln!("wrote {}", p.display());
    }
    if let Some(p) = chart {
        let title = format!(
            "mean reward per template · {} · {} split",
            report.meta.agent, report.meta.split
        );
        write_reward_chart(p, &chart_bars(report), &title)?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}

pub fn run(args: EvalArgs) -> Result<()> {
    let agent = match args.agent {
        AgentArg::Oracle => {
            if args.weights.given() {
                bail!("--weights/--checkpoint only apply to --agent cliport (the oracle needs no weights)");
            }
            AgentSpec::Oracle
        }
        AgentArg::Cliport => args.weights.spec(),
    };
    let split = match args.split {
        SplitArg::Val => Split::Val,
        SplitArg::Test => Split::Test,
    };
    let request = SweepRequest {
        tasks: args.tasks.clone(),
        prompts: args.prompts.clone(),
        episodes: usize::try_from(args.episodes).context("--episodes is too large")?,
        split,
        first_seed: args.first_seed,
        agent: agent.clone(),
        observation: args.observation.observation,
    };
    let def = plan_sweep(&request)?;
    let chart = args
        .chart
        .clone()
        .or_else(|| args.save_dir.as_ref().map(|d| d.join("rewards.svg")));
    for (p, flag) in [
        (&args.json, "--json"),
        (&args.csv, "--csv"),
        (&chart, "--chart"),
    ] {
        if let Some(p) = p {
            check_writable(p, flag)?;
        }
    }
    super::prefer_threads_for(&agent);
    let agent_impl = build_agent(&agent)?;
    let store = args
        .out
        .as_deref()
        .map(|d| EpisodeStore::open(d, &def))
        .transpose()?;
    let mut source = SimEpisodes::new(split, agent_impl, args.save_dir.as_deref())
        .with_observation(args.observation.observation);
    let opts = RunOptions {
        shard: args.shard,
        store: store.as_ref(),
        max_new_episodes: args.max_episodes,
    };
    let bar = super::progress::SweepBar::new(def.len());
    let report = run_sweep(&def, &mut source, &opts, &bar)?;
    emit(
        &report,
        args.json.as_deref(),
        args.csv.as_deref(),
        chart.as_deref(),
    )?;
    let planned = match args.shard {
        Some(s) => (0..def.len()).filter(|&p| s.owns(p)).count(),
        None => def.len(),
    };
    let shard = args
        .shard
        .map(|s| format!(" of shard {s}"))
        .unwrap_or_default();
    eprintln!(
        "{}/{planned} episodes{shard} in {:.1} s · sweep {}",
        report.meta.finished_episodes, report.meta.wall_time_s, report.meta.sweep_id
    );
    if !report.meta.complete {
        eprintln!("warning: the sweep stopped early (--max-episodes); run the same command again{} to continue", if args.out.is_some() { "" } else { " with --out DIR" });
    }
    Ok(())
}
