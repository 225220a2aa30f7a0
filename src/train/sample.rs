//! Training samples: one (observation, instruction, expert action) record of a demonstration
//! (spec `tasks.md` §13), its labels (spec `model.md` §12), the SE(2) augmentation, and the
//! seeded choice of which record each step trains on.

use super::TrainError;
use crate::data::augment::random_transform;
use crate::data::{Dataset, EpisodeData};
use crate::vocab::{world_to_pixel, Pixel, OBS_H, OBS_W};
use crate::vocab::{Pose, Rotations};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// One labelled training input.
#[derive(Debug, Clone)]
pub struct Sample {
    /// The 6-channel HWC input (`OBS_H × OBS_W × 6`: RGB 0..255, heights in m).
    pub image: Vec<f32>,
    pub instruction: String,
    pub pick: Pixel,
    pub place: Pixel,
    /// Place rotation label `round((θ_place − θ_pick)/(2π/R)) mod R`, θ = −yaw.
    pub rot: usize,
    /// Observation cells (`row · OBS_W + col`) the expert could have drawn `pick` from, when the
    /// episode file stores them: the soft pick label (`pick` is always among them).
    pub pick_cells: Option<Vec<u32>>,
    /// Where it came from: (task, seed, record).
    pub origin: (String, u64, usize),
}

/// Labels of record `t` of an episode (unaugmented).
pub fn sample_from(ep: &EpisodeData, t: usize, n_rotations: usize) -> Result<Sample, TrainError> {
    let (Some(obs), Some(action), Some(instr)) = (
        ep.observations.get(t),
        ep.actions.get(t),
        ep.instructions.get(t),
    ) else {
        return Err(TrainError::Data(format!(
            "episode {} (seed {}) has no record {t}",
            ep.task, ep.seed
        )));
    };
    let px = |p: &Pose| world_to_pixel(p.position[0], p.position[1]);
    Ok(Sample {
        image: obs.to_input_hwc(),
        instruction: instr.clone(),
        pick: px(&action.pick),
        place: px(&action.place),
        rot: Rotations::new(n_rotations)
            .of_pair(&action.pick, &action.place)
            .k,
        pick_cells: ep.pick_cells.as_ref().and_then(|c| c.get(t)).cloned(),
        origin: (ep.task.clone(), ep.seed, t),
    })
}

/// Applies the random SE(2) transform to the image, both pixels and the pick cells (rotation
/// label kept; cells the transform moves off the image are dropped, the pick's own stays).
pub fn augment(s: &mut Sample, rng: &mut impl Rng) {
    let (t, px) = random_transform(rng, &[s.pick, s.place], OBS_H, OBS_W);
    s.image = t.warp_hwc(&s.image, OBS_H, OBS_W, 6);
    s.pick = px[0];
    s.place = px[1];
    if let Some(cells) = &mut s.pick_cells {
        let mut moved: Vec<u32> = cells
            .iter()
            .filter_map(|&k| {
                let p = Pixel::new(k as usize / OBS_W, k as usize % OBS_W);
                t.map_pixel(p, OBS_H, OBS_W)
                    .map(|q| (q.row * OBS_W + q.col) as u32)
            })
            .collect();
        moved.push((s.pick.row * OBS_W + s.pick.col) as u32);
        moved.sort_unstable();
        moved.dedup();
        *cells = moved;
    }
}

/// The demonstration folders of a run; sample `i` of seed `seed` always draws the same record
/// (dataset uniform — multi-task sampling is uniform over tasks —, episode uniform, record
/// uniform over the T actions), and the same augmentation, so a resumed run sees what an
/// uninterrupted one would have. Sample `i` is the `i`-th the run trains on: step `s` of a
/// `--batch B` run takes samples `s·B … s·B + B − 1`, so batch 1 keeps one sample per step.
///
/// Episodes are decoded once and kept in memory up to a byte budget; past it, the remaining
/// episodes are read from disk each time they are drawn (the draws do not change).
pub struct DemoPool {
    sets: Vec<Dataset>,
    /// The task each folder holds (read from its first episode).
    tasks: Vec<String>,
    /// Episodes of each folder used for training (the first `limit`).
    counts: Vec<usize>,
    cache: Mutex<EpisodeCache>,
}

/// Decoded episodes by (folder, episode), within a byte budget.
struct EpisodeCache {
    episodes: HashMap<(usize, usize), Arc<EpisodeData>>,
    bytes: usize,
    cap: usize,
}

/// Default memory budget of the decoded demonstrations (bytes).
pub const DEFAULT_CACHE_BYTES: usize = 8 << 30;

/// Bytes an episode takes in memory (observations and masks).
fn episode_bytes(ep: &EpisodeData) -> usize {
    let obs: usize = ep
        .observations
        .iter()
        .map(|o| o.color.len() + 4 * o.height.len())
        .sum();
    let cells: usize = ep.pick_cells.iter().flatten().map(|c| 4 * c.len()).sum();
    obs + cells + 1024
}

impl DemoPool {
    /// Opens the folders; `limit` keeps only the first n episodes of each (the original's
    /// n-demo subsets).
    pub fn open(dirs: &[PathBuf], limit: Option<usize>) -> Result<Self, TrainError> {
        if dirs.is_empty() {
            return Err(TrainError::Data(
                "no demonstration folder given (--data DIR, from `cliport demos`)".into(),
            ));
        }
        let mut sets = Vec::new();
        let mut tasks = Vec::new();
        let mut counts = Vec::new();
        for d in dirs {
            let ds = Dataset::open(d)?;
            tasks.push(ds.load(0)?.task);
            counts.push(limit.map_or(ds.len(), |n| n.min(ds.len())));
            sets.push(ds);
        }
        Ok(Self {
            sets,
            tasks,
            counts,
            cache: Mutex::new(EpisodeCache {
                episodes: HashMap::new(),
                bytes: 0,
                cap: DEFAULT_CACHE_BYTES,
            }),
        })
    }

    /// Sets the memory budget of decoded episodes (bytes; 0 = read every draw from disk).
    pub fn with_cache_bytes(self, cap: usize) -> Self {
        if let Ok(mut c) = self.cache.lock() {
            c.cap = cap;
        }
        self
    }

    /// Bytes of the episode files used (about what they take once decoded).
    pub fn disk_bytes(&self) -> u64 {
        self.sets
            .iter()
            .zip(&self.counts)
            .flat_map(|(ds, &n)| ds.paths().iter().take(n))
            .filter_map(|p| std::fs::metadata(p).ok())
            .map(|m| m.len())
            .sum()
    }

    /// Bytes of decoded episodes held now.
    pub fn cached_bytes(&self) -> usize {
        self.cache.lock().map(|c| c.bytes).unwrap_or(0)
    }

    /// Episode `e` of folder `d`, from memory when it was decoded before.
    fn episode(&self, d: usize, e: usize) -> Result<Arc<EpisodeData>, TrainError> {
        if let Some(ep) = self
            .cache
            .lock()
            .ok()
            .and_then(|c| c.episodes.get(&(d, e)).cloned())
        {
            return Ok(ep);
        }
        let ep = Arc::new(self.sets[d].load(e)?);
        if let Ok(mut c) = self.cache.lock() {
            let n = episode_bytes(&ep);
            if c.bytes + n <= c.cap {
                c.bytes += n;
                c.episodes.insert((d, e), ep.clone());
            }
        }
        Ok(ep)
    }

    /// Checks that every episode used can give a soft pick label (its file stores the pick
    /// masks); the error names the first file that cannot.
    pub fn check_soft_labels(&self) -> Result<(), TrainError> {
        for d in 0..self.sets.len() {
            for e in 0..self.counts[d] {
                if self.episode(d, e)?.pick_cells.is_none() {
                    return Err(TrainError::Data(format!(
                        "--pick-label soft: episode file {} has no pick masks (written before \
                         they were stored); record the demonstrations again with `cliport demos`",
                        self.sets[d].paths()[e].display()
                    )));
                }
            }
        }
        Ok(())
    }

    /// The distinct tasks, in folder order.
    pub fn tasks(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for t in &self.tasks {
            if !out.contains(t) {
                out.push(t.clone());
            }
        }
        out
    }

    /// Episodes used per folder.
    pub fn counts(&self) -> &[usize] {
        &self.counts
    }

    /// The seeded generator of step `step`.
    pub fn step_rng(seed: u64, step: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(
            seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ step.wrapping_add(1).wrapping_mul(0xD1B5_4A32_D192_ED03),
        )
    }

    /// Sample `index` of the run (augmented when `augment_images`).
    pub fn draw(
        &self,
        seed: u64,
        index: u64,
        n_rotations: usize,
        augment_images: bool,
    ) -> Result<Sample, TrainError> {
        let mut rng = Self::step_rng(seed, index);
        let d = rng.random_range(0..self.sets.len());
        let e = rng.random_range(0..self.counts[d]);
        let ep = self.episode(d, e)?;
        if ep.steps() == 0 {
            return Err(TrainError::Data(format!(
                "episode file {} holds no action",
                self.sets[d].paths()[e].display()
            )));
        }
        let t = rng.random_range(0..ep.steps());
        let mut s = sample_from(&ep, t, n_rotations)?;
        if augment_images {
            augment(&mut s, &mut rng);
        }
        Ok(s)
    }
}
