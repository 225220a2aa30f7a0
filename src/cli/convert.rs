//! `cliport convert`: an original CLIPort checkpoint → our safetensors file.

use anyhow::Context;
use std::path::PathBuf;

/// Convert a CLIPort checkpoint (the original's Lightning `.ckpt`, or a safetensors file) into
/// this program's safetensors layout. Every key and shape is checked against the preset first;
/// all problems are listed at once.
#[derive(clap::Args)]
pub struct ConvertArgs {
    /// Input weights: an original `.ckpt` (torch zip) or a `.safetensors` file.
    pub input: PathBuf,
    /// Output `.safetensors` path (written to a temporary file, then renamed).
    pub output: PathBuf,
    /// Store floating-point tensors as float16 (half the size; the f32 weights lose ~1e-3
    /// relative precision). Default: float32, exact.
    #[arg(long)]
    pub f16: bool,
    /// Preset to check against and state in the output (cliport, small, tiny, fast). Default:
    /// detected from the keys: the first preset they fit (`tiny` and `fast` have the same keys).
    #[arg(long)]
    pub preset: Option<String>,
}

pub fn run(args: &ConvertArgs) -> anyhow::Result<()> {
    let r = cliport::model::load::convert_weights(
        &args.input,
        &args.output,
        args.preset.as_deref(),
        args.f16,
    )
    .with_context(|| format!("converting {}", args.input.display()))?;
    println!(
        "wrote {} ({} tensors, {:.1} MiB, preset `{}`, {})",
        args.output.display(),
        r.tensors,
        r.bytes as f64 / (1 << 20) as f64,
        r.preset,
        if args.f16 { "float16" } else { "float32" }
    );
    Ok(())
}
