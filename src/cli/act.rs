//! `cliport act DIR "<instruction>"`: fuse an RGB-D capture folder and let the learned agent
//! choose one pick and place.

use anyhow::{Context, Result};
use clap::Args;
use cliport::agent::Agent;
use cliport::eval::load_cliport_agent;
use cliport::viz::step_picture;
use cliport::vocab::{Action, Pose};
use std::path::PathBuf;

/// Fuse an RGB-D capture folder and print the learned agent's pick and place for an
/// instruction.
///
/// The capture folder is the one `cliport fuse` reads (cameras.json and per camera
/// <name>-color.png and <name>-depth.png or <name>-depth.npy). The agent acts once on the fused
/// observation; the pick and place are printed as world poses (x, y, z in metres, yaw in
/// degrees), as observation pixels (row along y, column along x), with the place rotation and
/// the network's confidences.
///
/// Example: cliport act tests/fixtures/cameras/packing-boxes-pairs-seed0 "pack all the brown and
/// gray blocks into the brown box" --json action.json --save-dir pics
#[derive(Args, Debug)]
pub struct ActArgs {
    /// The capture folder.
    dir: PathBuf,
    /// What to do, e.g. "pack all the brown and gray blocks into the brown box".
    instruction: String,
    #[command(flatten)]
    weights: super::weights_args::WeightsArgs,
    /// Also write the action as JSON (poses with their quaternions, pixels, rotation,
    /// confidences).
    #[arg(long, value_name = "PATH")]
    json: Option<PathBuf>,
    /// Write pictures into this folder: color.png, height.png and act.png (the colour map with
    /// the pick and place, beside the agent's pick and place heatmaps).
    #[arg(long, value_name = "DIR")]
    save_dir: Option<PathBuf>,
}

fn pose_line(p: &Pose) -> String {
    format!(
        "x {:.3} m, y {:.3} m, z {:.3} m, yaw {:.1}°",
        p.position[0],
        p.position[1],
        p.position[2],
        p.yaw().to_degrees()
    )
}

fn pose_json(p: &Pose, px: cliport::vocab::Pixel, confidence: f32) -> serde_json::Value {
    serde_json::json!({
        "position": p.position,
        "rotation_xyzw": p.rotation,
        "yaw_deg": p.yaw().to_degrees(),
        "pixel": { "row": px.row, "col": px.col },
        "confidence": confidence,
    })
}

pub(crate) fn action_json(a: &Action, instruction: &str, weights: &str) -> serde_json::Value {
    serde_json::json!({
        "instruction": instruction,
        "weights": weights,
        "pick": pose_json(&a.pick, a.pick_px, a.pick_confidence),
        "place": pose_json(&a.place, a.place_px, a.place_confidence),
        "rotation": { "index": a.rot.k, "of": a.rot.of.n, "deg": a.rot.angle().to_degrees() },
    })
}

pub fn main(args: ActArgs) -> Result<()> {
    let instruction = super::run::checked_instruction(&args.instruction)?;
    let (set, obs) = super::fuse::fused(&args.dir)?;
    super::prefer_threads_for(&args.weights.spec());
    let path = args.weights.resolve()?;
    let mut agent = load_cliport_agent(&path)?;
    let action = agent
        .act(&obs, &instruction)
        .with_context(|| format!("the agent could not act on `{}`", args.dir.display()))?;
    let weights = path.display().to_string();
    println!("weights: {weights}");
    println!("instruction: {instruction}");
    println!(
        "pick:  {} | pixel (row {}, col {}) | confidence {:.3}",
        pose_line(&action.pick),
        action.pick_px.row,
        action.pick_px.col,
        action.pick_confidence
    );
    println!(
        "place: {} | pixel (row {}, col {}) | rotation {} of {} | confidence {:.3}",
        pose_line(&action.place),
        action.place_px.row,
        action.place_px.col,
        action.rot.k,
        action.rot.of.n,
        action.place_confidence
    );
    if let Some(p) = &args.json {
        let json = action_json(&action, &instruction, &weights);
        cliport::atomic_file::atomic_write(p, serde_json::to_string_pretty(&json)?.as_bytes())
            .with_context(|| format!("cannot write `{}`", p.display()))?;
        eprintln!("wrote {}", p.display());
    }
    if let Some(dir) = &args.save_dir {
        let mut pictures = super::fuse::map_pictures(&set, &obs)?;
        pictures.push((
            "act.png".to_string(),
            step_picture(&obs, Some(&action), agent.affordances(), None)?,
        ));
        super::fuse::write_pictures(dir, &pictures)?;
        eprintln!("pictures: {}", dir.display());
    }
    Ok(())
}
