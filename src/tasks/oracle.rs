//! The scripted expert (spec `tasks.md` §8): privileged state → one pick-and-place.

use super::frames::{compose, distance, invert, yaw_only};
use super::goal::Goal;
use crate::render::WorldView;
use crate::sim::World;
use crate::vocab::{pixel_to_world, world_to_pixel, Pixel, OBS_W};
use crate::vocab::{Action, Pose, Rotations};
use rand::Rng;

/// Number of discrete place rotations of the action interface (§4).
/// The expert's action for the current goal, or `None` when no candidate object is visible.
pub fn expert_action<R: Rng>(goal: &Goal, world: &World, rng: &mut R) -> Option<Action> {
    let n = goal.objects.len();
    let poses: Vec<Pose> = goal.objects.iter().map(|o| world.pose(o.id)).collect();
    let mut matches = goal.matches.clone();
    if !goal.replace {
        for i in 0..n {
            for j in 0..goal.targets.len() {
                if goal.matches[i][j] && goal.object_matches(i, &poses[i], j) {
                    matches[i].iter_mut().for_each(|m| *m = false);
                    matches.iter_mut().for_each(|row| row[j] = false);
                }
            }
        }
    }
    // Nearest allowed target per object (3-D distance); objects without one get distance 0.
    let nearest: Vec<(f64, Option<usize>)> = (0..n)
        .map(|i| {
            (0..goal.targets.len())
                .filter(|&j| matches[i][j])
                .map(|j| (distance(&poses[i], &goal.targets[j]), Some(j)))
                .fold((0.0, None), |best, c| {
                    if best.1.is_none() || c.0 < best.0 {
                        c
                    } else {
                        best
                    }
                })
        })
        .collect();
    let mut order: Vec<usize> = (0..n).filter(|&i| nearest[i].0 > 0.0).collect();
    order.sort_by(|&a, &b| nearest[b].0.total_cmp(&nearest[a].0));

    // Exact top-down map sampled at each cell's lower corner (= pixel_to_world of the cell), so
    // a pick at any cell of an object's mask lands on that object.
    let map = world.oracle_map();
    for i in order {
        let id = goal.objects[i].id;
        let cells: Vec<usize> = (0..map.owner.len())
            .filter(|&k| map.owner[k] == Some(id.0))
            .collect();
        if cells.is_empty() {
            continue;
        }
        let k = cells[rng.random_range(0..cells.len())];
        let pick_px = Pixel::new(k / OBS_W, k % OBS_W);
        let (x, y) = pixel_to_world(pick_px);
        let pick = Pose::from_yaw([x, y, map.height[k] as f64], 0.0);
        let target = goal.targets[nearest[i].1?];
        // Tool pose that brings the (yaw-only) object onto the target, keeping the grasp offset.
        let obj_to_pick = compose(&invert(&yaw_only(&poses[i])), &pick);
        let mut place = compose(&target, &obj_to_pick);
        if !goal.rotations {
            place.rotation = [0.0, 0.0, 0.0, 1.0];
        }
        let place_px = world_to_pixel(place.position[0], place.position[1]);
        return Some(Action {
            pick,
            place,
            pick_px,
            place_px,
            rot: Rotations::EXPERT.of_pair(&pick, &place),
            pick_confidence: 1.0,
            place_confidence: 1.0,
        });
    }
    None
}

/// Discrete rotation label of an expert action (§4): θ = yaw(pick) − yaw(place), rounded to
/// 10° steps, modulo 36.
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn place_pose_keeps_the_grasp_offset() {
        // Object at (0.4, 0.1) turned 90°, picked 1 cm east of its centre; target at (0.6, -0.2), yaw 0.
        let obj = Pose::from_yaw([0.4, 0.1, 0.025], std::f64::consts::FRAC_PI_2);
        let pick = Pose::from_yaw([0.41, 0.1, 0.05], 0.0);
        let target = Pose::from_yaw([0.6, -0.2, 0.05], 0.0);
        let place = compose(&target, &compose(&invert(&obj), &pick));
        // In the object frame the pick offset is (0, -0.01); at yaw 0 that is world (0, -0.01).
        assert!((place.position[0] - 0.6).abs() < 1e-9);
        assert!((place.position[1] - (-0.21)).abs() < 1e-9);
        assert!((place.yaw() + std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    }

    fn goal_for(ids: &[crate::sim::ObjectId], targets: Vec<Pose>, replace: bool) -> Goal {
        use crate::tasks::goal::{GoalObject, Metric, DEFAULT_ROT_EPS};
        Goal {
            objects: ids
                .iter()
                .map(|&id| GoalObject {
                    id,
                    symmetry: std::f64::consts::FRAC_PI_2,
                    points: vec![],
                })
                .collect(),
            matches: vec![vec![true; targets.len()]; ids.len()],
            targets,
            replace,
            rotations: true,
            metric: Metric::Pose {
                pos_eps: 0.01,
                rot_eps: DEFAULT_ROT_EPS,
            },
            weight: 1.0,
            instruction: String::new(),
            slots: Default::default(),
        }
    }

    #[test]
    fn expert_moves_the_farthest_object_onto_its_target() {
        use rand::SeedableRng;
        let mut w = World::new();
        let near = w.add_block(
            [0.04; 3],
            Pose::from_yaw([0.45, 0.0, 0.02], 0.4),
            [255, 0, 0],
            0.01,
        );
        let far = w.add_block(
            [0.04; 3],
            Pose::from_yaw([0.7, -0.4, 0.02], -1.0),
            [0, 255, 0],
            0.01,
        );
        w.settle();
        let target = Pose::from_yaw([0.5, 0.2, 0.02], 0.3);
        let goal = goal_for(&[near, far], vec![target], true);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let a = expert_action(&goal, &w, &mut rng).unwrap();
        assert_eq!(
            w.segmentation()[a.pick_px.row * OBS_W + a.pick_px.col],
            Some(far),
            "farthest first"
        );
        assert_eq!(a.rot, Rotations::EXPERT.of_pair(&a.pick, &a.place));
        let out = w.pick_place(&a.pick, &a.place);
        assert_eq!(out.picked, Some(far));
        assert!(goal.object_matches(1, &w.pose(far), 0), "{:?}", w.pose(far));
    }

    #[test]
    fn without_replacement_matched_objects_and_targets_are_skipped() {
        use rand::SeedableRng;
        let mut w = World::new();
        let t0 = Pose::from_yaw([0.4, 0.0, 0.02], 0.0);
        let t1 = Pose::from_yaw([0.6, 0.3, 0.02], 0.0);
        let done = w.add_block([0.04; 3], t0, [255, 0, 0], 0.01);
        let todo = w.add_block(
            [0.04; 3],
            Pose::from_yaw([0.42, -0.3, 0.02], 0.0),
            [0, 0, 255],
            0.01,
        );
        w.settle();
        let goal = goal_for(&[done, todo], vec![t0, t1], false);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let a = expert_action(&goal, &w, &mut rng).unwrap();
        // t0 is taken by `done`, so `todo` goes to t1 although t0 is nearer.
        w.pick_place(&a.pick, &a.place);
        assert!(
            goal.object_matches(1, &w.pose(todo), 1),
            "{:?}",
            w.pose(todo)
        );
        // Everything matched: nothing left to do.
        assert!(expert_action(&goal, &w, &mut rng).is_none());
    }
}
