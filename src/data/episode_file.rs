//! One episode ↔ one safetensors file.
//!
//! Tensors (T = number of actions):
//! `color` u8 [T+1, 320, 160, 3] · `height` f32 [T+1, 320, 160] (metres) — the observation
//! before each action and after the last one; `pick_pose`, `place_pose` f64 [T, 7]
//! (x, y, z, qx, qy, qz, qw); `pick_px`, `place_px` i64 [T, 2] (row, col); `rot_index` i64 [T];
//! `confidence` f32 [T, 2] (pick, place); `reward` f64 [T] (gain of each action).
//! Optional: `pick_mask` u8 [T, 320, 160], 1 on every cell the expert could have picked for
//! its action (the visible top of the object it picks; files from before it lack it).
//! Metadata (strings): `format` = [`FORMAT`], `task`, `seed`, `split`, `instructions` (JSON list,
//! one per action), `total_reward`, `steps`.
//!
//! A relabelled rollout ([`EpisodeData::from_relabelled_run`], `cliport demos --relabel`) has
//! the same layout: its actions are the expert's labels of the states the agent reached, its
//! rewards what the executed actions gained.

use super::DataError;
use crate::episode::{EpisodeResult, StepRecord};
use crate::vocab::{Action, Pose, Rotations};
use crate::vocab::{Observation, Pixel, OBS_H, OBS_W};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::HashMap;
use std::path::Path;

/// The `format` metadata value of the files this version writes.
pub const FORMAT: &str = "cliport-episode/1";

/// A recorded episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeData {
    pub task: String,
    pub seed: u64,
    /// `train`, `val`, `test` (or empty when unknown).
    pub split: String,
    /// T + 1 observations: before each action, then after the last.
    pub observations: Vec<Observation>,
    /// The instruction of each action.
    pub instructions: Vec<String>,
    pub actions: Vec<Action>,
    /// Reward gained by each action.
    pub rewards: Vec<f64>,
    pub total_reward: f64,
    /// For each action, the observation cells (`row · 320 + col`, increasing) the expert could
    /// have drawn its pick from; `None` for files written before masks were stored.
    pub pick_cells: Option<Vec<Vec<u32>>>,
}

impl EpisodeData {
    /// Collects an episode from the loop's step records and result.
    pub fn from_run(split: &str, steps: Vec<StepRecord>, result: &EpisodeResult) -> Self {
        let records = steps
            .into_iter()
            .zip(result.rewards.iter().copied())
            .map(|(s, gain)| (s.obs, s.instruction, s.action, s.pick_cells, gain));
        Self::from_records(split, records, result)
    }

    /// The expert-labelled states of a [`crate::episode::Policy::Relabel`] rollout: every
    /// distinct state the agent reached, with the expert's action for it as the action. A step
    /// right after a pick that held nothing shows the same scene again and is left out. Steps
    /// without a label (from another policy) are left out too.
    pub fn from_relabelled_run(
        split: &str,
        steps: Vec<StepRecord>,
        result: &EpisodeResult,
    ) -> Self {
        let mut previous_missed = false;
        let mut previous_total = 0.0;
        let records = steps.into_iter().filter_map(|s| {
            let repeat = previous_missed;
            previous_missed = s.outcome.picked.is_none();
            let gain = s.reward - previous_total;
            previous_total = s.reward;
            let label = s.expert.filter(|_| !repeat)?;
            Some((s.obs, s.instruction, label, s.pick_cells, gain))
        });
        Self::from_records(split, records, result)
    }

    /// (observation, instruction, action, the expert's pick cells, reward gained) per stored
    /// step, then the result's final observation. Pick cells are kept only when every step has
    /// them.
    fn from_records(
        split: &str,
        records: impl Iterator<Item = (Observation, String, Action, Option<Vec<u32>>, f64)>,
        result: &EpisodeResult,
    ) -> Self {
        let (mut observations, mut instructions, mut actions, mut rewards) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut cells = Some(Vec::new());
        for (obs, instruction, action, c, gain) in records {
            observations.push(obs);
            instructions.push(instruction);
            actions.push(action);
            rewards.push(gain);
            cells = cells.zip(c).map(|(mut all, c)| {
                all.push(c);
                all
            });
        }
        observations.push(result.final_observation.clone());
        Self {
            task: result.task.clone(),
            seed: result.seed,
            split: split.to_string(),
            observations,
            instructions,
            actions,
            rewards,
            total_reward: result.total_reward,
            pick_cells: cells,
        }
    }

    /// Number of actions.
    pub fn steps(&self) -> usize {
        self.actions.len()
    }
}

/// `{index:06}-{seed}.safetensors`, the original's naming.
pub fn episode_file_name(index: usize, seed: u64) -> String {
    format!("{index:06}-{seed}.safetensors")
}

fn pose7(p: &Pose) -> [f64; 7] {
    let [x, y, z] = p.position;
    let [qx, qy, qz, qw] = p.rotation;
    [x, y, z, qx, qy, qz, qw]
}

fn bytes_f64(v: impl IntoIterator<Item = f64>) -> Vec<u8> {
    v.into_iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn bytes_i64(v: impl IntoIterator<Item = i64>) -> Vec<u8> {
    v.into_iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn bytes_f32(v: impl IntoIterator<Item = f32>) -> Vec<u8> {
    v.into_iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Writes `ep` to `path` atomically: a temporary file in the same folder, renamed into place,
/// so a failure (full disk, …) leaves no partial file.
pub fn write_episode(path: &Path, ep: &EpisodeData) -> Result<(), DataError> {
    if ep.observations.len() != ep.actions.len() + 1 {
        return Err(DataError::Inconsistent {
            observations: ep.observations.len(),
            actions: ep.actions.len(),
        });
    }
    let wr = |source: std::io::Error| DataError::Write {
        path: path.to_path_buf(),
        source,
    };
    let t = ep.actions.len();
    let color: Vec<u8> = ep
        .observations
        .iter()
        .flat_map(|o| o.color.iter().copied())
        .collect();
    let height = bytes_f32(
        ep.observations
            .iter()
            .flat_map(|o| o.height.iter().copied()),
    );
    let pick = bytes_f64(ep.actions.iter().flat_map(|a| pose7(&a.pick)));
    let place = bytes_f64(ep.actions.iter().flat_map(|a| pose7(&a.place)));
    let pick_px = bytes_i64(
        ep.actions
            .iter()
            .flat_map(|a| [a.pick_px.row as i64, a.pick_px.col as i64]),
    );
    let place_px = bytes_i64(
        ep.actions
            .iter()
            .flat_map(|a| [a.place_px.row as i64, a.place_px.col as i64]),
    );
    let rot = bytes_i64(
        ep.actions
            .iter()
            .map(|a| a.rot.to_set(Rotations::EXPERT).k as i64),
    );
    let conf = bytes_f32(
        ep.actions
            .iter()
            .flat_map(|a| [a.pick_confidence, a.place_confidence]),
    );
    let reward = bytes_f64(ep.rewards.iter().copied());
    let mask: Option<Vec<u8>> = match &ep.pick_cells {
        Some(cells) if cells.len() != t => {
            return Err(wr(std::io::Error::other(format!(
                "{} pick masks for {t} actions",
                cells.len()
            ))))
        }
        Some(cells) => {
            let mut m = vec![0u8; t * OBS_H * OBS_W];
            for (i, c) in cells.iter().enumerate() {
                for &k in c {
                    if let Some(v) = m.get_mut(i * OBS_H * OBS_W + k as usize) {
                        *v = 1;
                    }
                }
            }
            Some(m)
        }
        None => None,
    };
    let mut tensors: Vec<(&str, TensorView)> = vec![
        (
            "color",
            TensorView::new(Dtype::U8, vec![t + 1, OBS_H, OBS_W, 3], &color)
                .map_err(layout(path))?,
        ),
        (
            "height",
            TensorView::new(Dtype::F32, vec![t + 1, OBS_H, OBS_W], &height)
                .map_err(layout(path))?,
        ),
        (
            "pick_pose",
            TensorView::new(Dtype::F64, vec![t, 7], &pick).map_err(layout(path))?,
        ),
        (
            "place_pose",
            TensorView::new(Dtype::F64, vec![t, 7], &place).map_err(layout(path))?,
        ),
        (
            "pick_px",
            TensorView::new(Dtype::I64, vec![t, 2], &pick_px).map_err(layout(path))?,
        ),
        (
            "place_px",
            TensorView::new(Dtype::I64, vec![t, 2], &place_px).map_err(layout(path))?,
        ),
        (
            "rot_index",
            TensorView::new(Dtype::I64, vec![t], &rot).map_err(layout(path))?,
        ),
        (
            "confidence",
            TensorView::new(Dtype::F32, vec![t, 2], &conf).map_err(layout(path))?,
        ),
        (
            "reward",
            TensorView::new(Dtype::F64, vec![ep.rewards.len()], &reward).map_err(layout(path))?,
        ),
    ];
    if let Some(m) = &mask {
        tensors.push((
            "pick_mask",
            TensorView::new(Dtype::U8, vec![t, OBS_H, OBS_W], m).map_err(layout(path))?,
        ));
    }
    let meta: HashMap<String, String> = [
        ("format", FORMAT.to_string()),
        ("task", ep.task.clone()),
        ("seed", ep.seed.to_string()),
        ("split", ep.split.clone()),
        (
            "instructions",
            serde_json::to_string(&ep.instructions).unwrap_or_else(|_| "[]".into()),
        ),
        ("total_reward", ep.total_reward.to_string()),
        ("steps", t.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let bytes = safetensors::serialize(tensors, Some(meta))
        .map_err(|e| wr(std::io::Error::other(e.to_string())))?;
    // Sorted header keys: one seed gives a byte-identical file in every run.
    let bytes = crate::checkpoint::canonical_safetensors(bytes);
    crate::atomic_file::atomic_write(path, &bytes).map_err(wr)
}

fn layout(path: &Path) -> impl Fn(safetensors::SafeTensorError) -> DataError + '_ {
    move |e| DataError::Write {
        path: path.to_path_buf(),
        source: std::io::Error::other(format!("tensor layout: {e}")),
    }
}

/// The most actions an episode file may claim (the longest task budget is far below).
pub const MAX_STEPS: usize = 10_000;

/// Reads an episode file written by [`write_episode`].
pub fn read_episode(path: &Path) -> Result<EpisodeData, DataError> {
    let buf = std::fs::read(path).map_err(|source| DataError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_episode(path, &buf)
}

/// [`read_episode`] on the bytes of a file; `path` names it in errors.
pub fn parse_episode(path: &Path, buf: &[u8]) -> Result<EpisodeData, DataError> {
    let bad = |reason: String| DataError::Format {
        path: path.to_path_buf(),
        reason,
    };
    let (_, header) = SafeTensors::read_metadata(buf).map_err(|e| bad(e.to_string()))?;
    let st = SafeTensors::deserialize(buf).map_err(|e| bad(e.to_string()))?;
    let meta = header.metadata().clone().unwrap_or_default();
    let get = |k: &str| {
        meta.get(k)
            .cloned()
            .ok_or_else(|| bad(format!("metadata `{k}` missing")))
    };
    let format = get("format")?;
    if format != FORMAT {
        return Err(bad(format!(
            "format `{format}`, this version reads `{FORMAT}`"
        )));
    }
    let tensor = |name: &str, dtype: Dtype, shape: &[usize]| -> Result<Vec<u8>, DataError> {
        let t = st
            .tensor(name)
            .map_err(|e| bad(format!("tensor `{name}`: {e}")))?;
        if t.dtype() != dtype || t.shape() != shape {
            return Err(bad(format!(
                "tensor `{name}` is {:?} {:?}, expected {dtype:?} {shape:?}",
                t.dtype(),
                t.shape()
            )));
        }
        Ok(t.data().to_vec())
    };
    let steps: usize = get("steps")?
        .parse()
        .ok()
        .filter(|&n| n <= MAX_STEPS)
        .ok_or_else(|| {
            bad(format!(
                "metadata `steps` is not a number up to {MAX_STEPS}"
            ))
        })?;
    let f64s = |b: Vec<u8>| -> Vec<f64> {
        b.chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .collect()
    };
    let i64s = |b: Vec<u8>| -> Vec<i64> {
        b.chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .collect()
    };
    let f32s = |b: Vec<u8>| -> Vec<f32> {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap_or([0; 4])))
            .collect()
    };

    let cell = OBS_H * OBS_W;
    let color = tensor("color", Dtype::U8, &[steps + 1, OBS_H, OBS_W, 3])?;
    let height = f32s(tensor("height", Dtype::F32, &[steps + 1, OBS_H, OBS_W])?);
    let observations = (0..=steps)
        .map(|i| Observation {
            color: color[i * cell * 3..(i + 1) * cell * 3].to_vec(),
            height: height[i * cell..(i + 1) * cell].to_vec(),
        })
        .collect();
    let pick = f64s(tensor("pick_pose", Dtype::F64, &[steps, 7])?);
    let place = f64s(tensor("place_pose", Dtype::F64, &[steps, 7])?);
    let pick_px = i64s(tensor("pick_px", Dtype::I64, &[steps, 2])?);
    let place_px = i64s(tensor("place_px", Dtype::I64, &[steps, 2])?);
    let rot = i64s(tensor("rot_index", Dtype::I64, &[steps])?);
    let conf = f32s(tensor("confidence", Dtype::F32, &[steps, 2])?);
    let rewards = f64s(tensor("reward", Dtype::F64, &[steps])?);
    let pose = |v: &[f64]| Pose {
        position: [v[0], v[1], v[2]],
        rotation: [v[3], v[4], v[5], v[6]],
    };
    let px = |v: &[i64]| Pixel::new(v[0].max(0) as usize, v[1].max(0) as usize);
    let actions = (0..steps)
        .map(|i| Action {
            pick: pose(&pick[7 * i..7 * i + 7]),
            place: pose(&place[7 * i..7 * i + 7]),
            pick_px: px(&pick_px[2 * i..2 * i + 2]),
            place_px: px(&place_px[2 * i..2 * i + 2]),
            rot: Rotations::EXPERT.index(rot[i].max(0) as usize),
            pick_confidence: conf[2 * i],
            place_confidence: conf[2 * i + 1],
        })
        .collect();
    let pick_cells = match st.tensor("pick_mask") {
        Err(_) => None,
        Ok(_) => {
            let m = tensor("pick_mask", Dtype::U8, &[steps, OBS_H, OBS_W])?;
            Some(
                m.chunks_exact(cell)
                    .map(|plane| {
                        (0..cell as u32)
                            .filter(|&k| plane[k as usize] != 0)
                            .collect()
                    })
                    .collect(),
            )
        }
    };
    let instructions: Vec<String> = serde_json::from_str(&get("instructions")?)
        .map_err(|e| bad(format!("metadata `instructions`: {e}")))?;
    if instructions.len() != steps {
        return Err(bad(format!(
            "{} instructions for {steps} steps",
            instructions.len()
        )));
    }
    Ok(EpisodeData {
        task: get("task")?,
        seed: get("seed")?
            .parse()
            .map_err(|_| bad("metadata `seed` is not a number".into()))?,
        split: get("split")?,
        observations,
        instructions,
        actions,
        rewards,
        total_reward: get("total_reward")?
            .parse()
            .map_err(|_| bad("metadata `total_reward` is not a number".into()))?,
        pick_cells,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::fixed::Fixed;
    use crate::episode::{run_episode_with, EpisodeOptions, Policy};
    use crate::tasks::{make_task_in, Split};

    fn sample_episode() -> EpisodeData {
        let mut obs = Observation::empty();
        obs.color[5] = 200;
        obs.height[7] = 0.04;
        let action = Action {
            pick: Pose::from_yaw([0.5, 0.1, 0.04], 0.0),
            place: Pose::from_yaw([0.4, -0.2, 0.02], -0.5),
            pick_px: Pixel::new(192, 80),
            place_px: Pixel::new(96, 48),
            rot: Rotations::EXPERT.index(3),
            pick_confidence: 1.0,
            place_confidence: 0.5,
        };
        EpisodeData {
            task: "packing-shapes".into(),
            seed: 10001,
            split: "test".into(),
            observations: vec![obs.clone(), Observation::empty()],
            instructions: vec!["pack the heart in the brown box".into()],
            actions: vec![action],
            rewards: vec![1.0],
            total_reward: 1.0,
            pick_cells: Some(vec![vec![192 * 160 + 79, 192 * 160 + 80, 193 * 160 + 80]]),
        }
    }

    #[test]
    fn round_trip_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(episode_file_name(0, 10001));
        let ep = sample_episode();
        write_episode(&path, &ep).unwrap();
        assert_eq!(read_episode(&path).unwrap(), ep);
        // Only the episode file is left: no temporary files.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        // Files without masks (written before them) read back without.
        let old = EpisodeData {
            pick_cells: None,
            ..ep
        };
        write_episode(&path, &old).unwrap();
        assert_eq!(read_episode(&path).unwrap().pick_cells, None);
    }

    #[test]
    fn failures_leave_nothing_behind() {
        let dir = tempfile::tempdir().unwrap();
        // A path below a regular file cannot be created.
        let plain = dir.path().join("plain");
        std::fs::write(&plain, b"x").unwrap();
        let e = write_episode(&plain.join("x.safetensors"), &sample_episode()).unwrap_err();
        assert!(e.to_string().contains("cannot write"), "{e}");
        let mut bad = sample_episode();
        bad.observations.pop();
        let path = dir.path().join("bad.safetensors");
        assert!(matches!(
            write_episode(&path, &bad),
            Err(DataError::Inconsistent { .. })
        ));
        // Only the plain file of the first case is there.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn foreign_files_are_rejected_with_a_reason() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("junk.safetensors");
        std::fs::write(&path, b"not a safetensors file").unwrap();
        let e = read_episode(&path).unwrap_err().to_string();
        assert!(
            e.contains("junk.safetensors") && e.contains("not a cliport episode"),
            "{e}"
        );
    }

    #[test]
    fn relabelling_labels_every_state_and_breaks_a_repeat_with_the_expert() {
        let mut task = make_task_in("packing-boxes-pairs-seen-colors", Split::Train).unwrap();
        let opts = EpisodeOptions {
            max_steps: Some(5),
            ..Default::default()
        };
        let corner = Pixel::new(3, 3);
        let mut agent = Fixed {
            pick: corner,
            rot: crate::vocab::Rotations::EXPERT.index(0),
        };
        let mut steps = Vec::new();
        let r = run_episode_with(
            task.as_mut(),
            0,
            Policy::Relabel(&mut agent),
            &opts,
            &mut |s, _| steps.push(s.clone()),
        )
        .unwrap();
        // The agent misses; the expert then acts once on the unchanged scene; and so on.
        let by_agent: Vec<bool> = steps.iter().map(|s| s.action.pick_px == corner).collect();
        assert_eq!(by_agent, [true, false, true, false, true]);
        assert_eq!(r.missed_picks, 3);
        for s in &steps {
            let label = s.expert.as_ref().expect("every state is labelled");
            assert_ne!(label.pick_px, corner);
            if s.action.pick_px != corner {
                assert_eq!(&s.action, label, "the expert acts with its label");
                assert!(
                    s.outcome.picked.is_some(),
                    "the expert's pick holds a block"
                );
            }
        }
        let changed = |a: &Observation, b: &Observation| {
            a.height
                .iter()
                .zip(&b.height)
                .filter(|(x, y)| (*x - *y).abs() > 0.002)
                .count()
        };
        // (Settling may nudge a cell or two.)
        assert!(
            changed(&steps[0].obs, &steps[1].obs) < 10,
            "a missed pick leaves the scene as it was"
        );
        assert!(
            changed(&steps[1].obs, &steps[2].obs) > 50,
            "the expert's action moves a block"
        );

        // Stored: the labels of steps 0, 2 and 4; step 1 repeats step 0's scene.
        let ep = EpisodeData::from_relabelled_run("train", steps.clone(), &r);
        assert_eq!(ep.steps(), 3);
        for (k, i) in [0, 2, 4].into_iter().enumerate() {
            assert!(ep.observations[k] == steps[i].obs);
            assert_eq!(Some(&ep.actions[k]), steps[i].expert.as_ref());
            assert_eq!(ep.instructions[k], steps[i].instruction);
        }
        assert!(ep.observations[3] == r.final_observation);
        assert_eq!(ep.total_reward, r.total_reward);

        // The other policies label nothing.
        let r = run_episode_with(task.as_mut(), 0, Policy::Oracle, &opts, &mut |s, _| {
            assert!(s.expert.is_none())
        })
        .unwrap();
        assert!(r.steps > 0);
    }
}
