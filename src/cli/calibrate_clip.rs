//! `cliport calibrate-clip`: a frozen CLIP's BatchNorm statistics recomputed on CLIPort's own
//! inputs (training observations as the semantic stream sees them).

use anyhow::{bail, Context, Result};
use clap::Args;
use cliport::clip::ClipConfig;
use cliport::data::Dataset;
use cliport::model::ModelConfig;
use cliport::train::clip_calibration::calibrate_on_observations;
use cliport::train::FrozenClip;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use std::path::PathBuf;

/// Recompute a frozen CLIP's BatchNorm running statistics on training observations.
///
/// A tabletop CLIP pretrained on object crops keeps the statistics of those crops; the
/// semantic streams feed it whole observations (padded to a square, on the network's grid).
/// This measures every BatchNorm's input over observations drawn (seeded) from `demos`
/// folders and writes the CLIP with those statistics, ready for `cliport train --clip`.
///
/// Example: cliport calibrate-clip --clip weights/tabletop-fast/model.safetensors
/// --data demos/pbp demos/bowl --out runs/clip-calibrated
#[derive(Args, Debug)]
pub struct CalibrateClipArgs {
    /// The CLIP: a `pretrain-clip` clip.safetensors (its clip.json beside it gives the config)
    /// or CLIPort weights holding one (a bundle's model.safetensors).
    #[arg(long, value_name = "FILE")]
    clip: PathBuf,
    /// `cliport demos` folders to draw observations from.
    #[arg(long, num_args = 1.., required = true, value_name = "DIR")]
    data: Vec<PathBuf>,
    /// Output folder: clip.safetensors and clip.json.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// The network whose grid the observations are seen on (and whose CLIP config applies
    /// when the file has no clip.json beside it).
    #[arg(long, default_value = "fast")]
    preset: String,
    /// Observations to measure.
    #[arg(long, default_value_t = 512, value_parser = clap::value_parser!(u64).range(2..))]
    observations: u64,
    /// Observations per forward pass.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=256))]
    batch: u64,
    /// Seed of the observations drawn.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn main(args: CalibrateClipArgs) -> Result<()> {
    let model = ModelConfig::preset(&args.preset).with_context(|| {
        format!(
            "unknown --preset `{}`; known: {}",
            args.preset,
            ModelConfig::preset_names().join(", ")
        )
    })?;
    if !args.clip.is_file() {
        bail!("cannot read --clip `{}`: no such file", args.clip.display());
    }
    let sidecar = args.clip.with_file_name("clip.json");
    let cfg: ClipConfig = if sidecar.is_file() {
        let text = std::fs::read_to_string(&sidecar)
            .with_context(|| format!("cannot read `{}`", sidecar.display()))?;
        serde_json::from_str(&text)
            .with_context(|| format!("`{}` is not a CLIP config", sidecar.display()))?
    } else {
        model.clip.clone()
    };
    let FrozenClip::Weights(state) = FrozenClip::from_file(&args.clip)
        .with_context(|| format!("--clip `{}`", args.clip.display()))?
    else {
        bail!("--clip `{}` holds no CLIP weights", args.clip.display());
    };
    // Every (folder, episode, record) address, then a seeded draw of them.
    let sets = args
        .data
        .iter()
        .map(|d| Dataset::open(d).with_context(|| format!("--data `{}`", d.display())))
        .collect::<Result<Vec<_>>>()?;
    let mut episodes: Vec<(usize, usize)> = Vec::new();
    for (i, s) in sets.iter().enumerate() {
        episodes.extend((0..s.len()).map(|e| (i, e)));
    }
    if episodes.is_empty() {
        bail!("the --data folders hold no episode");
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    episodes.shuffle(&mut rng);
    let want = args.observations as usize;
    let mut obs = Vec::with_capacity(want);
    for &(i, e) in &episodes {
        if obs.len() >= want {
            break;
        }
        let ep = sets[i].load(e)?;
        // The states the agent acts in (not the final one); one per episode until enough.
        let n = ep.steps();
        if n == 0 {
            continue;
        }
        let t = rand::Rng::random_range(&mut rng, 0..n);
        obs.push(ep.observations[t].clone());
    }
    let refs: Vec<_> = obs.iter().collect();
    eprintln!(
        "measuring {} observations from {} episodes on the `{}` grid",
        refs.len(),
        episodes.len(),
        model.name
    );
    let (state, n_bn) =
        calibrate_on_observations(&cfg, &state, &refs, model.obs_stride, args.batch as usize)?;
    // Written into a fresh folder beside the target, renamed into place at the end.
    let parent = match args.out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent)
        .with_context(|| format!("cannot create `{}`", parent.display()))?;
    if args.out.exists() {
        bail!("--out `{}` exists; choose a new folder", args.out.display());
    }
    let tmp = tempfile::Builder::new()
        .prefix(".calibrate-clip-")
        .tempdir_in(&parent)?;
    cliport::checkpoint::write_safetensors(
        &tmp.path().join("clip.safetensors"),
        &state,
        Default::default(),
    )?;
    cliport::atomic_file::atomic_write(
        &tmp.path().join("clip.json"),
        serde_json::to_string_pretty(&cfg)?.as_bytes(),
    )?;
    let kept = tmp.keep();
    std::fs::rename(&kept, &args.out)
        .with_context(|| format!("cannot move the result to `{}`", args.out.display()))?;
    eprintln!(
        "recalibrated {n_bn} BatchNorms; wrote `{}`",
        args.out.join("clip.safetensors").display()
    );
    Ok(())
}
