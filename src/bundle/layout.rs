//! What the folders hold: a **bundle** (what `cliport export` writes and `weights/` ships:
//! `model.safetensors`, `config.json`, `tokenizer.json`, a MANIFEST), a training
//! **checkpoint** (`cliport train --save-every`: the trained streams, the optimiser and
//! `state.json`, without the frozen CLIP), or a folder with loose weight files.

use std::path::{Path, PathBuf};

/// The weights of a bundle.
pub const BUNDLE_WEIGHTS: &str = "model.safetensors";
/// The model configuration beside [`BUNDLE_WEIGHTS`] in a bundle folder.
pub const BUNDLE_CONFIG: &str = "config.json";
/// The CLIP tokenizer of a bundle folder (the bundled one is used when it is absent).
pub const BUNDLE_TOKENIZER: &str = "tokenizer.json";
/// How the bundle was made: the command, data seeds, steps and evaluation.
pub const BUNDLE_MANIFEST: &str = "MANIFEST";

/// A training checkpoint's trained streams (safetensors).
pub const CHECKPOINT_MODEL: &str = "model.safetensors";
/// A training checkpoint's optimiser state (safetensors).
pub const CHECKPOINT_OPTIMIZER: &str = "optimizer.safetensors";
/// A training checkpoint's settings, step and sample count (JSON).
pub const CHECKPOINT_STATE: &str = "state.json";

/// What a folder is, as far as weights go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FolderKind {
    /// A training checkpoint (`state.json` and `optimizer.safetensors`).
    Checkpoint,
    /// A bundle: `model.safetensors` (with or without its config and tokenizer).
    Bundle,
    /// Loose weight files (`.safetensors`, `.ckpt`), sorted by name.
    WeightFiles(Vec<PathBuf>),
    /// None of these (or not a readable folder).
    Other,
}

/// Recognises a folder; a checkpoint is recognised first (it also holds `model.safetensors`).
pub fn recognise(dir: &Path) -> FolderKind {
    if is_checkpoint_folder(dir) {
        return FolderKind::Checkpoint;
    }
    if dir.join(BUNDLE_WEIGHTS).is_file() {
        return FolderKind::Bundle;
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return FolderKind::Other;
    };
    let mut found: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension()
                    .is_some_and(|x| x == "safetensors" || x == "ckpt")
        })
        .collect();
    found.sort();
    if found.is_empty() {
        FolderKind::Other
    } else {
        FolderKind::WeightFiles(found)
    }
}

/// Whether `dir` is a training checkpoint folder.
pub fn is_checkpoint_folder(dir: &Path) -> bool {
    dir.join(CHECKPOINT_STATE).is_file() && dir.join(CHECKPOINT_OPTIMIZER).is_file()
}

/// One line on what a folder holds, for messages and `cliport inspect`.
pub fn describe(dir: &Path) -> String {
    match recognise(dir) {
        FolderKind::Checkpoint => format!(
            "{}: a training checkpoint (trained streams and optimiser, without the frozen CLIP)",
            dir.display()
        ),
        FolderKind::Bundle => {
            let has = |f: &str| dir.join(f).is_file();
            let extras: Vec<&str> = [BUNDLE_CONFIG, BUNDLE_TOKENIZER, BUNDLE_MANIFEST]
                .into_iter()
                .filter(|f| has(f))
                .collect();
            format!(
                "{}: a bundle ({BUNDLE_WEIGHTS}{})",
                dir.display(),
                extras.iter().map(|e| format!(", {e}")).collect::<String>()
            )
        }
        FolderKind::WeightFiles(files) => format!(
            "{}: {} weight file(s), no {BUNDLE_WEIGHTS}",
            dir.display(),
            files.len()
        ),
        FolderKind::Other => format!("{}: no weights", dir.display()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folders_are_told_apart() {
        let d = tempfile::tempdir().unwrap();
        assert_eq!(recognise(d.path()), FolderKind::Other);
        std::fs::write(d.path().join("a.ckpt"), b"x").unwrap();
        assert_eq!(
            recognise(d.path()),
            FolderKind::WeightFiles(vec![d.path().join("a.ckpt")])
        );
        std::fs::write(d.path().join(BUNDLE_WEIGHTS), b"x").unwrap();
        assert_eq!(recognise(d.path()), FolderKind::Bundle);
        assert!(describe(d.path()).contains("a bundle"));
        std::fs::write(d.path().join(CHECKPOINT_STATE), b"{}").unwrap();
        assert_eq!(recognise(d.path()), FolderKind::Bundle, "state.json alone");
        std::fs::write(d.path().join(CHECKPOINT_OPTIMIZER), b"x").unwrap();
        assert_eq!(recognise(d.path()), FolderKind::Checkpoint);
        assert!(recognise(&d.path().join("missing")) == FolderKind::Other);
    }
}
