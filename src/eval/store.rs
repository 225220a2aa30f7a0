//! `--out DIR`: one file per finished episode, so an interrupted sweep resumes where it stopped.
//!
//! Layout: `DIR/sweep.json` (the sweep definition and its id) and `DIR/episodes/NNNNNNN.json`
//! (one [`EpisodeRecord`] per finished job, named by its sweep position). Every file is written
//! atomically, so a kill leaves only whole records. Shards of one sweep may share a folder.

use super::record::EpisodeRecord;
use super::sweep::{Job, SweepDef};
use crate::atomic_file::atomic_write;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, Serialize, Deserialize)]
struct Manifest {
    sweep_id: String,
    sweep: SweepDef,
}

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{dir} holds episodes of another sweep (id {found}; this one is {expected}): use a fresh --out folder, or repeat the earlier run's tasks, prompts, episodes, split, first seed and agent")]
    OtherSweep {
        dir: PathBuf,
        found: String,
        expected: String,
    },
    #[error("{path} is not a readable {what}: {detail}; delete it and run again (its episode is then redone)")]
    Corrupt {
        path: PathBuf,
        what: &'static str,
        detail: String,
    },
}

/// The folder of finished episodes of one sweep.
#[derive(Debug, Clone)]
pub struct EpisodeStore {
    dir: PathBuf,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl EpisodeStore {
    /// Opens (creating if needed) the folder for `def`; a folder of another sweep is refused.
    pub fn open(dir: &Path, def: &SweepDef) -> Result<Self, StoreError> {
        let manifest_path = dir.join("sweep.json");
        std::fs::create_dir_all(dir.join("episodes")).map_err(io(dir))?;
        let expected = def.id();
        match std::fs::read_to_string(&manifest_path) {
            Ok(text) => {
                let found: Manifest =
                    serde_json::from_str(&text).map_err(|e| StoreError::Corrupt {
                        path: manifest_path.clone(),
                        what: "sweep manifest",
                        detail: e.to_string(),
                    })?;
                if found.sweep_id != expected || found.sweep != *def {
                    return Err(StoreError::OtherSweep {
                        dir: dir.to_path_buf(),
                        found: found.sweep_id,
                        expected,
                    });
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                let m = Manifest {
                    sweep_id: expected,
                    sweep: def.clone(),
                };
                let text = serde_json::to_string_pretty(&m).unwrap_or_default();
                atomic_write(&manifest_path, text.as_bytes()).map_err(io(&manifest_path))?;
            }
            Err(e) => return Err(io(&manifest_path)(e)),
        }
        Ok(Self {
            dir: dir.to_path_buf(),
        })
    }

    fn path_of(&self, job: usize) -> PathBuf {
        self.dir.join("episodes").join(format!("{job:07}.json"))
    }

    /// The stored record of `job`, if it finished earlier.
    pub fn get(&self, job: &Job) -> Result<Option<EpisodeRecord>, StoreError> {
        let path = self.path_of(job.index);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io(&path)(e)),
        };
        let rec: EpisodeRecord = serde_json::from_str(&text).map_err(|e| StoreError::Corrupt {
            path: path.clone(),
            what: "episode record",
            detail: e.to_string(),
        })?;
        if !rec.is_for(job) {
            return Err(StoreError::Corrupt {
                path,
                what: "episode record",
                detail: format!(
                    "it is task {} seed {} template {}, expected task {} seed {} template {}",
                    rec.task, rec.seed, rec.template_index, job.task, job.seed, job.template_index
                ),
            });
        }
        Ok(Some(rec))
    }

    /// Stores a finished episode (atomically).
    pub fn put(&self, rec: &EpisodeRecord) -> Result<(), StoreError> {
        let path = self.path_of(rec.job);
        let text = serde_json::to_string(rec).unwrap_or_default();
        atomic_write(&path, text.as_bytes()).map_err(io(&path))
    }
}

#[cfg(test)]
mod tests {
    use super::super::record::EpisodeOutcome;
    use super::super::sweep::tests::def;
    use super::*;

    fn outcome(x: f64) -> EpisodeOutcome {
        EpisodeOutcome {
            instruction: "i".into(),
            rewards: vec![x],
            total_reward: x,
            steps: 1,
            success: x >= 1.0,
            missed_picks: 0,
            picked_goal: 1,
            picked_other: 0,
            picked_nothing: 0,
        }
    }

    #[test]
    fn stores_and_finds_records() {
        let dir = tempfile::tempdir().unwrap();
        let jobs = def().jobs();
        let store = EpisodeStore::open(dir.path(), &def()).unwrap();
        assert!(store.get(&jobs[2]).unwrap().is_none());
        let rec = EpisodeRecord::new(&jobs[2], outcome(0.25));
        store.put(&rec).unwrap();
        let again = EpisodeStore::open(dir.path(), &def()).unwrap();
        assert_eq!(again.get(&jobs[2]).unwrap(), Some(rec));
    }

    #[test]
    fn other_sweep_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        EpisodeStore::open(dir.path(), &def()).unwrap();
        let mut other = def();
        other.seeds.push(1);
        let err = EpisodeStore::open(dir.path(), &other).unwrap_err();
        assert!(matches!(err, StoreError::OtherSweep { .. }), "{err}");
    }

    #[test]
    fn corrupt_or_misplaced_record_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        let jobs = def().jobs();
        let store = EpisodeStore::open(dir.path(), &def()).unwrap();
        std::fs::write(store.path_of(0), "{\"task\": ").unwrap();
        assert!(matches!(
            store.get(&jobs[0]),
            Err(StoreError::Corrupt { .. })
        ));
        let wrong = EpisodeRecord::new(&jobs[1], outcome(1.0));
        std::fs::write(store.path_of(2), serde_json::to_string(&wrong).unwrap()).unwrap();
        let err = store.get(&jobs[2]).unwrap_err().to_string();
        assert!(err.contains("expected task a seed 10005"), "{err}");
    }
}
