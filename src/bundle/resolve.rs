//! Which weight file a request names: `--weights DIR`, `--checkpoint FILE`, or the shipped
//! bundle when neither is given.

use super::layout::{recognise, FolderKind, BUNDLE_WEIGHTS};
use std::path::{Path, PathBuf};

/// The folder under `weights/` that holds the shipped bundle (what `cliport run` uses when no
/// weights are named).
pub const DEFAULT_BUNDLE: &str = "tabletop-fast";
/// Names another default bundle folder (it must hold `model.safetensors`).
pub const WEIGHTS_ENV: &str = "CLIPORT_WEIGHTS";

#[derive(Debug, thiserror::Error)]
pub enum BundleError {
    #[error("--agent cliport needs weights and no bundle was found in weights/tabletop-fast: give --weights DIR (a bundle folder holding model.safetensors), --checkpoint FILE (an original .ckpt or a .safetensors file) or set $CLIPORT_WEIGHTS")]
    NoWeights,
    #[error("{path}: {message}")]
    Weights { path: PathBuf, message: String },
}

fn weights_error(path: &Path, message: impl Into<String>) -> BundleError {
    BundleError::Weights {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// The shipped bundle: `$CLIPORT_WEIGHTS` when set (an error if it holds no weights), else
/// `weights/tabletop-fast` under the current folder, else under a folder above the running
/// program (a `cargo run`, test or example binary lies in `target/` of the source tree).
/// `None` when none holds a `model.safetensors`.
pub fn default_bundle() -> Result<Option<PathBuf>, BundleError> {
    if let Some(dir) = std::env::var_os(WEIGHTS_ENV) {
        let dir = PathBuf::from(dir);
        if !dir.join(BUNDLE_WEIGHTS).is_file() {
            return Err(weights_error(
                &dir,
                format!("${WEIGHTS_ENV} names a folder without {BUNDLE_WEIGHTS}"),
            ));
        }
        return Ok(Some(dir));
    }
    let beside_program = std::env::current_exe().ok().into_iter().flat_map(|exe| {
        exe.ancestors()
            .skip(1)
            .map(|d| d.join("weights").join(DEFAULT_BUNDLE))
            .collect::<Vec<_>>()
    });
    Ok(
        std::iter::once(PathBuf::from("weights").join(DEFAULT_BUNDLE))
            .chain(beside_program)
            .find(|d| d.join(BUNDLE_WEIGHTS).is_file()),
    )
}

/// The weight file `--weights DIR` / `--checkpoint FILE` point to: the checkpoint as given;
/// for a folder its `model.safetensors`, else its only `.safetensors` / `.ckpt` file; with
/// neither, the shipped bundle's ([`default_bundle`]). A training checkpoint folder is refused
/// with the `cliport export` command that turns it into weights: it holds the trained streams
/// without the frozen CLIP.
pub fn resolve_weights(
    weights: Option<&Path>,
    checkpoint: Option<&Path>,
) -> Result<PathBuf, BundleError> {
    let file = locate_weights(weights, checkpoint)?;
    match file.parent() {
        Some(dir) if recognise(dir) == FolderKind::Checkpoint => Err(weights_error(
            dir,
            format!(
                "this is a training checkpoint (the trained streams and the optimiser, without the frozen CLIP); make it weights first: cliport export --checkpoint {} --out DIR",
                dir.display()
            ),
        )),
        _ => Ok(file),
    }
}

fn locate_weights(
    weights: Option<&Path>,
    checkpoint: Option<&Path>,
) -> Result<PathBuf, BundleError> {
    match (weights, checkpoint) {
        (_, Some(file)) => {
            if file.is_file() {
                Ok(file.to_path_buf())
            } else {
                Err(weights_error(
                    file,
                    "no such checkpoint file (expected an original .ckpt or a .safetensors file)",
                ))
            }
        }
        (Some(dir), None) if dir.is_file() => Ok(dir.to_path_buf()),
        (Some(dir), None) => {
            if !dir.is_dir() {
                return Err(weights_error(dir, "no such weights folder"));
            }
            if let Err(e) = std::fs::read_dir(dir) {
                return Err(weights_error(dir, e.to_string()));
            }
            match recognise(dir) {
                FolderKind::Bundle | FolderKind::Checkpoint => Ok(dir.join(BUNDLE_WEIGHTS)),
                FolderKind::WeightFiles(mut found) if found.len() == 1 => Ok(found.remove(0)),
                FolderKind::WeightFiles(found) => Err(weights_error(
                    dir,
                    format!(
                        "the folder holds no {BUNDLE_WEIGHTS} but several weight files ({}); pick one with --checkpoint FILE",
                        found.iter().filter_map(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned()).collect::<Vec<_>>().join(", ")
                    ),
                )),
                FolderKind::Other => Err(weights_error(dir, format!("the folder holds no {BUNDLE_WEIGHTS} (nor any .safetensors or .ckpt file)"))),
            }
        }
        (None, None) => match default_bundle()? {
            Some(dir) => Ok(dir.join(BUNDLE_WEIGHTS)),
            None => Err(BundleError::NoWeights),
        },
    }
}
