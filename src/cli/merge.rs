//! `cliport merge`: join the `--json` reports of a sweep's shards into one report.

use super::eval::{check_writable, emit};
use anyhow::Result;
use clap::Args;
use cliport::eval::{merge_reports, SweepReport};
use std::path::PathBuf;

/// Join the shard reports of one sweep into one report (same schema) and print its table.
///
/// The inputs are `cliport eval --shard i/n --json …` files of one sweep.
///
/// Example: cliport merge shard-1.json shard-2.json shard-3.json --json all.json --csv all.csv
///
/// Reports of different sweeps (other tasks, prompts, episodes, split, seeds or agent) are
/// refused, and so is an episode present in two inputs.
#[derive(Args, Debug)]
pub struct MergeArgs {
    /// Shard reports to join.
    #[arg(required = true, value_name = "REPORT.json")]
    inputs: Vec<PathBuf>,
    /// Where to write the merged report.
    #[arg(long, value_name = "PATH")]
    json: PathBuf,
    /// Also write the merged summary as CSV.
    #[arg(long, value_name = "PATH")]
    csv: Option<PathBuf>,
    /// Also write the bar chart (SVG, or PNG for a .png path).
    #[arg(long, value_name = "PATH")]
    chart: Option<PathBuf>,
}

pub fn run(args: MergeArgs) -> Result<()> {
    let mut reports = Vec::new();
    for p in &args.inputs {
        reports.push((p.display().to_string(), SweepReport::read_json(p)?));
    }
    check_writable(&args.json, "--json")?;
    let merged = merge_reports(&reports)?;
    emit(
        &merged,
        Some(&args.json),
        args.csv.as_deref(),
        args.chart.as_deref(),
    )?;
    if !merged.meta.complete {
        eprintln!(
            "warning: the merged report holds {} of the sweep's {} episodes (a shard is missing or unfinished)",
            merged.meta.finished_episodes, merged.meta.planned_episodes
        );
    }
    Ok(())
}
