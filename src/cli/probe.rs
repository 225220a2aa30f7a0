//! `cliport probe`: the grounding probe — does the learned pick follow the instruction?

use super::eval::SplitArg;
use anyhow::{Context, Result};
use clap::Args;
use cliport::eval::{load_cliport_agent, probe_table, run_probe, ProbeRequest};
use cliport::tasks::Split;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

/// Measure whether the learned agent's pick follows the instruction.
///
/// On the scripted expert's states of each task's episodes, the pick network is asked with the
/// instruction as given and with its pick slot (the colours, or the shape) exchanged for other
/// colours or shapes present in the scene. It reports the share of picks on an object the
/// given instruction names, the share on the newly named objects after the exchange (a network
/// that ignores the language stays on the old ones), and how much the exchange changes each
/// stage of the semantic stream (rms change over the spread). Tasks whose instructions name no
/// pick colour or shape (separating-piles, align-rope) have no exchanged share.
///
/// Example: cliport probe --task packing-boxes-pairs-seen-colors,put-block-in-bowl-seen-colors
/// --episodes 40 --split val --json probe.json
#[derive(Args, Debug)]
pub struct ProbeArgs {
    /// Task(s): one name or a comma-separated list.
    #[arg(
        long = "task",
        visible_alias = "tasks",
        value_delimiter = ',',
        required = true,
        value_name = "NAME[,NAME…]"
    )]
    tasks: Vec<String>,
    /// Expert episodes (seeds) per task.
    #[arg(long, default_value_t = 40, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: u64,
    /// Which seeds (and, for unseen variants, which colours and shapes).
    #[arg(long, value_enum, default_value = "val")]
    split: SplitArg,
    /// First seed instead of the split's (seeds then go up by 2).
    #[arg(long, value_name = "S")]
    first_seed: Option<u64>,
    #[command(flatten)]
    weights: super::weights_args::WeightsArgs,
    /// Write the rows as JSON (one object per task: named_share, exchanged_share, …).
    #[arg(long, value_name = "PATH")]
    json: Option<PathBuf>,
}

pub fn main(args: ProbeArgs) -> Result<()> {
    let split = match args.split {
        SplitArg::Val => Split::Val,
        SplitArg::Test => Split::Test,
    };
    if let Some(p) = &args.json {
        super::eval::check_writable(p, "--json")?;
    }
    super::prefer_threads_for(&args.weights.spec());
    let path = args.weights.resolve()?;
    let mut agent = load_cliport_agent(&path)?;
    let req = ProbeRequest {
        tasks: args.tasks.clone(),
        episodes: usize::try_from(args.episodes).context("--episodes is too large")?,
        split,
        first_seed: args.first_seed,
    };
    let bar = ProgressBar::new(args.episodes * args.tasks.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} episodes  [{elapsed_precise}, eta {eta}]",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let rows = run_probe(&mut agent, &req, &mut || bar.inc(1))?;
    bar.finish_and_clear();
    println!("weights: {}", path.display());
    print!("{}", probe_table(&rows));
    if let Some(p) = &args.json {
        let json = serde_json::json!({
            "weights": path.display().to_string(),
            "split": format!("{split:?}").to_lowercase(),
            "episodes": args.episodes,
            "first_seed": args.first_seed,
            "rows": rows,
        });
        cliport::atomic_file::atomic_write(p, serde_json::to_string_pretty(&json)?.as_bytes())
            .with_context(|| format!("cannot write `{}`", p.display()))?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}
