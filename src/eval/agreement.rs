//! How often two agents choose the same action on the same observations: e.g. an f16 export
//! against its f32 original (the bundle ships f16 only where argmax agreement on the val set
//! stays ≥ 99 %).

use super::EvalError;
use crate::agent::{Agent, AgentError};
use crate::episode::{run_episode_with, EpisodeOptions, Policy};
use crate::tasks::{make_task_in, split_seeds, Split};

/// Counts of equal choices over the observations the reference agent met.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Agreement {
    /// Observations both agents acted on.
    pub actions: usize,
    /// Same pick cell.
    pub pick: usize,
    /// Same place cell and rotation.
    pub place: usize,
    /// Both the same.
    pub both: usize,
}

impl Agreement {
    /// The fraction of observations with the same pick and place (1 when there were none).
    pub fn rate(&self) -> f64 {
        if self.actions == 0 {
            1.0
        } else {
            self.both as f64 / self.actions as f64
        }
    }
}

/// Runs `episodes` episodes of each task from the first seeds of `split` with `reference`
/// acting (the one episode loop, [`run_episode`]), and asks `other` for its action on every
/// observation too.
pub fn action_agreement(
    reference: &mut dyn Agent,
    other: &mut dyn Agent,
    tasks: &[String],
    split: Split,
    episodes: usize,
) -> Result<Agreement, EvalError> {
    let mut out = Agreement::default();
    for task_name in tasks {
        let task_error = |message: String| EvalError::Task {
            task: task_name.clone(),
            message,
        };
        let mut task = make_task_in(task_name, split).map_err(|e| task_error(e.to_string()))?;
        for seed in split_seeds(split, episodes, None) {
            let episode_error = |message: String| EvalError::Episode {
                task: task_name.clone(),
                seed,
                message,
            };
            let mut failed: Option<AgentError> = None;
            run_episode_with(
                task.as_mut(),
                seed,
                Policy::Agent(&mut *reference),
                &EpisodeOptions::default(),
                &mut |rec, _| {
                    if failed.is_some() {
                        return;
                    }
                    match other.act(&rec.obs, &rec.instruction) {
                        Ok(b) => {
                            let a = &rec.action;
                            let pick = a.pick_px == b.pick_px;
                            let place = a.place_px == b.place_px && a.rot.same_rotation(&b.rot);
                            out.actions += 1;
                            out.pick += pick as usize;
                            out.place += place as usize;
                            out.both += (pick && place) as usize;
                        }
                        Err(e) => failed = Some(e),
                    }
                },
            )
            .map_err(|e| episode_error(e.to_string()))?;
            if let Some(e) = failed {
                return Err(episode_error(e.to_string()));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::fixed::Fixed;
    use crate::vocab::{Pixel, Rotations};

    #[test]
    fn agreement_counts_pick_and_place_separately() {
        let tasks = vec!["put-block-in-bowl-seen-colors".to_string()];
        let mut a = Fixed {
            pick: Pixel::new(1, 1),
            rot: Rotations::EXPERT.index(0),
        };
        let mut same = Fixed {
            pick: Pixel::new(1, 1),
            rot: Rotations::EXPERT.index(0),
        };
        let r = action_agreement(&mut a, &mut same, &tasks, Split::Val, 1).unwrap();
        assert!(r.actions > 0);
        assert_eq!((r.pick, r.place, r.both), (r.actions, r.actions, r.actions));
        assert_eq!(r.rate(), 1.0);
        let mut other_pick = Fixed {
            pick: Pixel::new(2, 1),
            rot: Rotations::EXPERT.index(0),
        };
        let r = action_agreement(&mut a, &mut other_pick, &tasks, Split::Val, 1).unwrap();
        assert_eq!((r.pick, r.place, r.both), (0, r.actions, 0));
        assert_eq!(r.rate(), 0.0);
        let mut other_rot = Fixed {
            pick: Pixel::new(1, 1),
            rot: Rotations::EXPERT.index(1),
        };
        let r = action_agreement(&mut a, &mut other_rot, &tasks, Split::Val, 1).unwrap();
        assert_eq!((r.pick, r.place, r.both), (r.actions, 0, 0));
        // An expert label among 36 and a `fast` decision among 12, both 30°: the same place.
        // Comparing their raw indices (3 against 1) would call them different.
        let mut expert_30 = Fixed {
            pick: Pixel::new(1, 1),
            rot: Rotations::EXPERT.index(3),
        };
        let mut fast_30 = Fixed {
            pick: Pixel::new(1, 1),
            rot: Rotations::new(12).index(1),
        };
        let r = action_agreement(&mut expert_30, &mut fast_30, &tasks, Split::Val, 1).unwrap();
        assert_eq!((r.pick, r.place, r.both), (r.actions, r.actions, r.actions));
        let mut fast_60 = Fixed {
            pick: Pixel::new(1, 1),
            rot: Rotations::new(12).index(2),
        };
        let r = action_agreement(&mut expert_30, &mut fast_60, &tasks, Split::Val, 1).unwrap();
        assert_eq!((r.pick, r.place, r.both), (r.actions, 0, 0));
        let bad = vec!["no-such-task".to_string()];
        assert!(action_agreement(&mut a, &mut same, &bad, Split::Val, 1).is_err());
    }
}
