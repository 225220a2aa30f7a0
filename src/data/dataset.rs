//! A folder of episode files.

use super::{read_episode, DataError, EpisodeData};
use std::path::{Path, PathBuf};

/// The episode files of one folder, in name order (`000000-…`, `000001-…`).
#[derive(Debug, Clone)]
pub struct Dataset {
    dir: PathBuf,
    files: Vec<PathBuf>,
}

impl Dataset {
    /// Lists `dir`'s `*.safetensors` files; a missing or empty folder is an error.
    pub fn open(dir: &Path) -> Result<Self, DataError> {
        let rd = std::fs::read_dir(dir).map_err(|source| DataError::Read {
            path: dir.to_path_buf(),
            source,
        })?;
        let mut files: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(DataError::Empty {
                path: dir.to_path_buf(),
            });
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            files,
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn len(&self) -> usize {
        self.files.len()
    }

    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }

    pub fn paths(&self) -> &[PathBuf] {
        &self.files
    }

    /// Reads episode `i` (0-based, name order).
    pub fn load(&self, i: usize) -> Result<EpisodeData, DataError> {
        let path = self.files.get(i).ok_or_else(|| DataError::Format {
            path: self.dir.clone(),
            reason: format!(
                "episode {i} requested, the folder holds {}",
                self.files.len()
            ),
        })?;
        read_episode(path)
    }
}
