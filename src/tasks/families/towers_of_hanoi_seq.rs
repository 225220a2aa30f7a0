//! towers-of-hanoi-seq (spec `tasks.md` §11.7, notes in `docs/tasks-seq.md`): three rings on a
//! three-rod stand moved from the lighter brown side to the darker one, one move per instruction.

use super::{requested_colour, rgb, Scene, SceneBuilder, SceneContext};
use crate::sim::assets::{HANOI_ROD, HANOI_ROD_Y};
use crate::sim::World;
use crate::tasks::config::VariantConfig;
use crate::tasks::frames::apply;
use crate::tasks::goal::{Goal, GoalObject, Metric, DEFAULT_POS_EPS, DEFAULT_ROT_EPS};
use crate::tasks::{fill_template, random_pose, Slots, Split, TaskError};
use crate::vocab::Pose;
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

/// `[scene]` of a towers-of-hanoi-seq variant.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Footprint passed to the random pose of the stand.
    pub stand_footprint: [f64; 3],
    /// Vertical spacing of the rings as spawned on rod 0 (smallest on top).
    pub ring_spacing: f64,
}

/// The rods' names in the instructions (local y = −0.12, 0, +0.12).
pub const ROD_NAMES: [&str; 3] = [
    "lighter brown side",
    "middle of the stand",
    "darker brown side",
];

/// Rings (0 = smallest).
const RINGS: usize = 3;

/// The moves (ring, to rod) that take `n` rings from rod `from` to rod `to` over `via`,
/// smallest ring 0 (the recursive solution; 2ⁿ − 1 moves).
pub fn hanoi_moves(n: usize, from: usize, to: usize, via: usize) -> Vec<(usize, usize)> {
    if n == 0 {
        return Vec::new();
    }
    let mut out = hanoi_moves(n - 1, from, via, to);
    out.push((n - 1, to));
    out.extend(hanoi_moves(n - 1, via, to, from));
    out
}

pub struct TowersOfHanoiSeq {
    p: Params,
}

impl TowersOfHanoiSeq {
    pub fn new(v: &VariantConfig, p: Params) -> Result<Self, TaskError> {
        for split in [Split::Train, Split::Val, Split::Test] {
            if v.colors.get(split).len() < RINGS {
                return Err(TaskError::Config {
                    file: v.file.clone(),
                    message: format!("colors.{split} needs at least {RINGS} colours"),
                });
            }
        }
        Ok(Self { p })
    }
}

impl SceneBuilder for TowersOfHanoiSeq {
    fn build(
        &self,
        world: &mut World,
        rng: &mut ChaCha8Rng,
        ctx: &SceneContext,
    ) -> Result<Scene, String> {
        let p = &self.p;
        let stand = random_pose(world, p.stand_footprint, rng).ok_or("no room for the stand")?;
        world.add_hanoi_stand(stand);

        let list = ctx.variant.colors.get(ctx.split);
        let mut colours: Vec<String> = sample(rng, list.len(), RINGS)
            .iter()
            .map(|i| list[i].clone())
            .collect();
        let mut warnings = Vec::new();
        // A requested colour is the ring of the first move (the smallest ring).
        if let Some(w) = ctx.request.get("pick_color") {
            if let Some(c) = requested_colour(w, list, ctx.split, &mut warnings) {
                match colours.iter().position(|x| *x == c) {
                    Some(j) => colours.swap(0, j),
                    None => colours[0] = c,
                }
            }
        }
        if let Some(place) = ctx.request.get("place") {
            let first = ROD_NAMES[hanoi_moves(RINGS, 0, 2, 1)[0].1];
            if !place.to_lowercase().contains(first) {
                warnings.push(format!(
                    "the first move of the puzzle goes to the {first}, not the {place}; the rings move in the puzzle's order"
                ));
            }
        }

        let (_, _, rod_z) = HANOI_ROD;
        let rods: Vec<[f64; 3]> = HANOI_ROD_Y
            .iter()
            .map(|&y| apply(&stand, [0.0, y, rod_z]))
            .collect();
        let mut ids = Vec::new();
        for (i, c) in colours.iter().enumerate() {
            let dz = p.ring_spacing * (RINGS as f64 - i as f64 - 2.0);
            let [x, y, z] = rods[0];
            let pose = Pose::from_yaw([x, y, z + dz], stand.yaw());
            ids.push(world.add_ring(i, pose, rgb(c)));
        }

        let moves = hanoi_moves(RINGS, 0, 2, 1);
        let mut goals = Vec::new();
        for &(ring, rod) in &moves {
            let slots: Slots = [
                ("pick_color".to_string(), colours[ring].clone()),
                ("place".to_string(), ROD_NAMES[rod].to_string()),
            ]
            .into();
            let instruction =
                fill_template(&ctx.variant.template, &slots).map_err(|e| e.to_string())?;
            goals.push(Goal {
                objects: vec![GoalObject {
                    id: ids[ring],
                    symmetry: 0.0,
                    points: vec![],
                }],
                matches: vec![vec![true]],
                targets: vec![Pose::from_yaw(rods[rod], 0.0)],
                replace: false,
                rotations: true,
                metric: Metric::Pose {
                    pos_eps: DEFAULT_POS_EPS,
                    rot_eps: DEFAULT_ROT_EPS,
                },
                weight: 1.0 / moves.len() as f64,
                instruction,
                slots,
            });
        }
        let slots = goals[0].slots.clone();
        Ok(Scene {
            goals,
            slots,
            goal_objects: moves.len(),
            warnings,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_rings_take_the_original_seven_moves() {
        assert_eq!(
            hanoi_moves(3, 0, 2, 1),
            [(0, 2), (1, 1), (0, 1), (2, 2), (0, 0), (1, 2), (0, 2)]
        );
    }
}
