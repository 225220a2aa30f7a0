//! `cliport fuse DIR --out OBS.safetensors`: fuse an RGB-D capture folder into CLIPort's
//! top-down observation.

use anyhow::{Context, Result};
use clap::Args;
use cliport::cameras::{observation_bytes, CameraSet, Capture};
use cliport::viz::{heat_color, step_picture};
use cliport::vocab::Observation;
use image::RgbImage;
use std::path::{Path, PathBuf};

/// Fuse an RGB-D capture folder into the agent's top-down observation.
///
/// DIR holds cameras.json (bounds, pixel_size and the cameras: name, image_size [h, w],
/// intrinsics (3×3 row-major), position, rotation_xyzw (camera to world), zrange; the layout
/// of the shipped cameras/ravens-d415.json) and, per camera, <name>-color.png (8-bit RGB) and
/// <name>-depth.png (16-bit, millimetres along the optical axis) or <name>-depth.npy (float32
/// metres). Every pixel is back-projected into the world; per camera the highest point of each
/// 3.125 mm cell wins; the views are fused: the highest height, the mean of the colours that
/// are not black. The output holds `color` u8 [320, 160, 3] and `height` f32 [320, 160] (metres
/// above the table), the frames of an episode file without their time axis. Nothing is
/// written when the capture is refused.
///
/// Example: cliport fuse tests/fixtures/cameras/packing-boxes-pairs-seed0 --out obs.safetensors
/// --save-dir pics
#[derive(Args, Debug)]
pub struct FuseArgs {
    /// The capture folder.
    dir: PathBuf,
    /// The observation file to write (safetensors).
    #[arg(long, value_name = "OBS.safetensors")]
    out: PathBuf,
    /// Also write color.png (the fused colour map) and height.png (the heights, dark = table,
    /// bright = the top of the bounds) into this folder.
    #[arg(long, value_name = "DIR")]
    save_dir: Option<PathBuf>,
}

/// Reads and fuses `dir`; the camera set comes with the observation.
pub(crate) fn fused(dir: &Path) -> Result<(CameraSet, Observation)> {
    let capture = Capture::read(dir)?;
    let obs = capture
        .observation()
        .with_context(|| format!("fusing the capture in `{}`", dir.display()))?;
    Ok((capture.set, obs))
}

/// The colour map and a picture of the heights (0 → dark, the top of the bounds → bright),
/// at the scale of the other pictures.
pub(crate) fn map_pictures(set: &CameraSet, obs: &Observation) -> Result<Vec<(String, RgbImage)>> {
    let top = (set.bounds[2][1] - set.bounds[2][0]) as f32;
    let heights = Observation {
        color: obs
            .height
            .iter()
            .flat_map(|&h| heat_color(h / top))
            .collect(),
        height: obs.height.clone(),
    };
    Ok(vec![
        (
            "color.png".to_string(),
            step_picture(obs, None, None, None)?,
        ),
        (
            "height.png".to_string(),
            step_picture(&heights, None, None, None)?,
        ),
    ])
}

/// Writes each picture into `dir` (atomically).
pub(crate) fn write_pictures(dir: &Path, pictures: &[(String, RgbImage)]) -> Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("--save-dir {}: cannot create the folder", dir.display()))?;
    for (name, img) in pictures {
        cliport::viz::write_png(&dir.join(name), img)?;
    }
    Ok(())
}

pub fn main(args: FuseArgs) -> Result<()> {
    let (set, obs) = fused(&args.dir)?;
    let meta = [("source", args.dir.display().to_string())];
    let bytes = observation_bytes(&obs, &meta)?;
    // Everything that can be refused is decided before the first write.
    let pictures = match &args.save_dir {
        Some(_) => map_pictures(&set, &obs)?,
        None => Vec::new(),
    };
    cliport::atomic_file::atomic_write(&args.out, &bytes)
        .with_context(|| format!("cannot write `{}`", args.out.display()))?;
    let seen = obs
        .height
        .iter()
        .zip(obs.color.chunks_exact(3))
        .filter(|(h, c)| **h > 0.0 || *c != [0, 0, 0])
        .count();
    println!(
        "fused {} camera(s) into {}: {} of {} cells seen, highest {:.3} m",
        set.cameras.len(),
        args.out.display(),
        seen,
        obs.height.len(),
        obs.height.iter().copied().fold(0.0f32, f32::max)
    );
    if let Some(dir) = &args.save_dir {
        write_pictures(dir, &pictures)?;
        eprintln!("pictures: {}", dir.display());
    }
    Ok(())
}
