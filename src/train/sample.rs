//! Training samples: one (observation, instruction, expert action) record of a demonstration
//! (spec `tasks.md` §13), its labels (spec `model.md` §12), the SE(2) augmentation, and the
//! seeded choice of which record each step trains on.

use super::TrainError;
use crate::agent::Pose;
use crate::data::augment::random_transform;
use crate::data::{Dataset, EpisodeData};
use crate::render::{world_to_pixel, Pixel, OBS_H, OBS_W};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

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
    /// Where it came from: (task, seed, record).
    pub origin: (String, u64, usize),
}

/// The place rotation label of a pick and a place pose among `n_rotations`:
/// `round((θ_place − θ_pick)/(2π/R)) mod R` with θ = −yaw, the original's p1_theta − p0_theta
/// (so the label is relative to the pick).
pub fn rotation_label(pick: &Pose, place: &Pose, n_rotations: usize) -> usize {
    let theta = pick.yaw() - place.yaw();
    let step = std::f64::consts::TAU / n_rotations as f64;
    ((theta / step).round() as i64).rem_euclid(n_rotations as i64) as usize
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
        rot: rotation_label(&action.pick, &action.place, n_rotations),
        origin: (ep.task.clone(), ep.seed, t),
    })
}

/// Applies the random SE(2) transform to the image and both pixels (rotation label kept).
pub fn augment(s: &mut Sample, rng: &mut impl Rng) {
    let (t, px) = random_transform(rng, &[s.pick, s.place], OBS_H, OBS_W);
    s.image = t.warp_hwc(&s.image, OBS_H, OBS_W, 6);
    s.pick = px[0];
    s.place = px[1];
}

/// The demonstration folders of a run; step `s` of seed `seed` always draws the same record
/// (dataset uniform — multi-task sampling is uniform over tasks —, episode uniform, record
/// uniform over the T actions), and the same augmentation, so a resumed run sees what an
/// uninterrupted one would have.
pub struct DemoPool {
    sets: Vec<Dataset>,
    /// The task each folder holds (read from its first episode).
    tasks: Vec<String>,
    /// Episodes of each folder used for training (the first `limit`).
    counts: Vec<usize>,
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
        })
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

    /// The sample of `step` (augmented when `augment_images`).
    pub fn draw(
        &self,
        seed: u64,
        step: u64,
        n_rotations: usize,
        augment_images: bool,
    ) -> Result<Sample, TrainError> {
        let mut rng = Self::step_rng(seed, step);
        let d = rng.random_range(0..self.sets.len());
        let e = rng.random_range(0..self.counts[d]);
        let ep = self.sets[d].load(e)?;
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
