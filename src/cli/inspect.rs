//! `cliport inspect`: what a weight file holds and which preset it fits.

use anyhow::Context;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// List the tensors of a weight file (`.ckpt` or `.safetensors`) and say which model preset
/// they match (or, for the closest preset, every missing / unexpected / wrong-shape key).
#[derive(clap::Args)]
pub struct InspectArgs {
    /// The weight file.
    pub file: PathBuf,
    /// Print only the summary, not one line per tensor.
    #[arg(long)]
    pub summary: bool,
}

pub fn run(args: &InspectArgs) -> anyhow::Result<()> {
    let sd = cliport::checkpoint::read_raw(&args.file)
        .with_context(|| format!("reading {}", args.file.display()))?;
    let mut by_dtype: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for (k, t) in sd.iter() {
        let e = by_dtype
            .entry(format!("{:?}", t.dtype()).to_lowercase())
            .or_default();
        e.0 += 1;
        e.1 += t.elem_count();
        if !args.summary {
            println!("{k}\t{:?}\t{:?}", t.dtype(), t.dims());
        }
    }
    println!("{}: {} tensors", args.file.display(), sd.len());
    for (d, (n, e)) in &by_dtype {
        println!("  {d}: {n} tensors, {e} values");
    }
    println!("  top-level prefixes: {}", sd.prefixes(2).join(", "));
    // A file that states its network (an export, a conversion) is that network: keys cannot
    // tell presets apart that differ only in the input grid or the rotation count.
    match cliport::model::stated_config(&args.file) {
        Ok(Some(cfg)) => {
            let fits = cliport::model::load::without_counters(&sd)
                .check(&cliport::model::load::expected_keys(&cfg));
            println!(
                "states network `{}`: {}×{} input grid (observation stride {}), {} rotations; {}",
                cfg.name,
                cfg.in_shape.0,
                cfg.in_shape.1,
                cfg.obs_stride,
                cfg.n_rotations,
                match &fits {
                    Ok(()) => "its tensors fit it".to_string(),
                    Err(e) => format!("its tensors do NOT fit it: {e}"),
                }
            );
            return Ok(());
        }
        Ok(None) => {}
        Err(e) => println!("states a broken config: {e}"),
    }
    match cliport::model::load::detect_preset(&sd) {
        Ok(cfg) => println!("matches preset `{}`", cfg.name),
        Err((closest, why)) => {
            let lines: Vec<&str> = why.lines().collect();
            println!("matches no preset; closest is `{closest}`:");
            for l in lines.iter().take(40) {
                println!("{l}");
            }
            if lines.len() > 40 {
                println!("  … and {} more lines", lines.len() - 40);
            }
        }
    }
    Ok(())
}
