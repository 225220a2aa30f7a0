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
    /// Weights folder to write (created if missing; its model.safetensors/config.json replaced).
    #[arg(long)]
    out: PathBuf,
    /// Store floats as f16 (half the size; check argmax agreement before shipping it).
    #[arg(long)]
    f16: bool,
}

pub fn main(args: ExportArgs) -> anyhow::Result<()> {
    let r = cliport::train::export::export(&args.checkpoint, &args.out, args.f16)
        .with_context(|| format!("cannot export `{}`", args.checkpoint.display()))?;
    eprintln!(
        "wrote {} tensors ({:.1} MB) of step {} to `{}`",
        r.tensors,
        r.bytes as f64 / 1e6,
        r.step,
        args.out.display()
    );
    Ok(())
}
