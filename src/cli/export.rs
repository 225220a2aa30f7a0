//! `cliport export`: a `cliport train` checkpoint folder → a self-contained weights folder
//! (`model.safetensors` with every tensor under the original key names, `config.json`).

use anyhow::Context;
use clap::Args;
use cliport::eval::{action_agreement, load_cliport_agent, BUNDLE_CONFIG, BUNDLE_WEIGHTS};
use cliport::tasks::Split;
use cliport::train::export::ExportReport;
use std::path::{Path, PathBuf};

/// The tasks the shipped bundle is evaluated on: the default of `--check-task`.
const BUNDLE_TASKS: &str = "packing-boxes-pairs-seen-colors,packing-boxes-pairs-unseen-colors,\
put-block-in-bowl-seen-colors,put-block-in-bowl-unseen-colors,packing-shapes";

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// Checkpoint folder written by `cliport train` (e.g. RUN/best or RUN/ckpt-0000300).
    #[arg(long)]
    checkpoint: PathBuf,
    /// More checkpoint folders of the same run to average with --checkpoint, element-wise
    /// (e.g. `--checkpoint RUN/ckpt-0005000 --average RUN/ckpt-0006000 RUN/ckpt-0007000`).
    #[arg(long, num_args = 1..)]
    average: Vec<PathBuf>,
    /// Weights folder to write (created if missing; its model.safetensors/config.json replaced).
    #[arg(long)]
    out: PathBuf,
    /// Store floats as f16 (half the size). With --check-agreement, only if the f16 weights
    /// choose the same actions as the f32 ones.
    #[arg(long)]
    f16: bool,
    /// With --f16: first run this many val-split episodes per --check-task with the f32
    /// weights acting, ask the f16 weights for their action on every observation too, and
    /// write nothing unless the share of equal picks-and-places reaches --min-agreement.
    #[arg(long, value_name = "EPISODES", requires = "f16")]
    check_agreement: Option<usize>,
    /// Tasks of the agreement check, comma-separated.
    #[arg(long = "check-task", default_value = BUNDLE_TASKS, value_delimiter = ',')]
    check_tasks: Vec<String>,
    /// The least share of equal actions that lets an f16 export through.
    #[arg(long, default_value_t = 0.99)]
    min_agreement: f64,
}

pub fn main(args: ExportArgs) -> anyhow::Result<()> {
    let mut ckpts = vec![args.checkpoint.as_path()];
    ckpts.extend(args.average.iter().map(PathBuf::as_path));
    let r = match args.check_agreement {
        // The checked f16 files are moved into place, not exported a third time.
        Some(episodes) => {
            let (checked, r) = check_f16(&ckpts, episodes, &args)?;
            for name in [BUNDLE_WEIGHTS, BUNDLE_CONFIG] {
                let (from, to) = (checked.path().join("f16").join(name), args.out.join(name));
                let bytes = std::fs::read(&from)
                    .with_context(|| format!("cannot read `{}`", from.display()))?;
                cliport::atomic_file::atomic_write(&to, &bytes)
                    .with_context(|| format!("cannot write `{}`", to.display()))?;
            }
            r
        }
        None => cliport::train::export::export_average(&ckpts, &args.out, args.f16)
            .with_context(|| format!("cannot export `{}`", args.checkpoint.display()))?,
    };
    if ckpts.len() > 1 {
        eprintln!("averaged the weights of {} checkpoints", ckpts.len());
    }
    eprintln!(
        "wrote {} tensors ({:.1} MB) of step {} to `{}`",
        r.tensors,
        r.bytes as f64 / 1e6,
        r.step,
        args.out.display()
    );
    Ok(())
}

/// Exports f32 and f16 copies into a temporary folder and fails unless the f16 agent agrees
/// with the f32 one on at least `--min-agreement` of the observations; returns the folder
/// (its `f16/` holds the checked export) and the f16 export's report.
fn check_f16(
    ckpts: &[&Path],
    episodes: usize,
    args: &ExportArgs,
) -> anyhow::Result<(tempfile::TempDir, ExportReport)> {
    if episodes == 0 {
        anyhow::bail!("--check-agreement needs at least 1 episode");
    }
    if !(0.0..=1.0).contains(&args.min_agreement) {
        anyhow::bail!("--min-agreement must be in [0, 1]");
    }
    let tmp = tempfile::tempdir().context("cannot create a temporary folder")?;
    let (f32_dir, f16_dir) = (tmp.path().join("f32"), tmp.path().join("f16"));
    let export = |dir: &Path, f16: bool| {
        cliport::train::export::export_average(ckpts, dir, f16)
            .with_context(|| format!("cannot export `{}`", args.checkpoint.display()))
    };
    export(&f32_dir, false)?;
    let report = export(&f16_dir, true)?;
    let mut reference = load_cliport_agent(&f32_dir.join(BUNDLE_WEIGHTS))?;
    let mut half = load_cliport_agent(&f16_dir.join(BUNDLE_WEIGHTS))?;
    let a = action_agreement(
        &mut reference,
        &mut half,
        &args.check_tasks,
        Split::Val,
        episodes,
    )?;
    let pct = |n: usize| 100.0 * n as f64 / a.actions.max(1) as f64;
    eprintln!(
        "f16 against f32 on {} val observations ({} episodes × {} tasks): same pick {:.1} %, \
         same place {:.1} %, both {:.1} %",
        a.actions,
        episodes,
        args.check_tasks.len(),
        pct(a.pick),
        pct(a.place),
        pct(a.both)
    );
    if a.rate() < args.min_agreement {
        anyhow::bail!(
            "the f16 weights choose another action on {:.1} % of the observations (allowed: \
             {:.1} %); nothing written: export without --f16",
            100.0 * (1.0 - a.rate()),
            100.0 * (1.0 - args.min_agreement)
        );
    }
    Ok((tmp, report))
}
