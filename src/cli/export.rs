//! `cliport export`: a `cliport train` checkpoint folder → a self-contained weights folder
//! (`model.safetensors` with every tensor under the original key names, `config.json`).

use anyhow::Context;
use clap::Args;
use std::path::PathBuf;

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
    /// Store floats as f16 (half the size; check argmax agreement before shipping it).
    #[arg(long)]
    f16: bool,
}

pub fn main(args: ExportArgs) -> anyhow::Result<()> {
    let mut ckpts = vec![args.checkpoint.as_path()];
    ckpts.extend(args.average.iter().map(PathBuf::as_path));
    let r = cliport::train::export::export_average(&ckpts, &args.out, args.f16)
        .with_context(|| format!("cannot export `{}`", args.checkpoint.display()))?;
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
