//! The scripted expert (spec `tasks.md` §8): privileged state → one pick-and-place.

use super::frames::{compose, distance, invert, yaw_only};
use super::goal::Goal;
use crate::agent::{Action, Pose};
use crate::render::{pixel_to_world, world_to_pixel, Pixel, OBS_H, OBS_W};
use crate::sim::{ObjectId, World};
use rand::Rng;

/// Number of discrete place rotations of the action interface (§4).
pub const N_ROTATIONS: usize = 36;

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

    let seg = world.segmentation();
    let obs = world.observe();
    for i in order {
        let id = goal.objects[i].id;
        let cells = pick_cells(&seg, id);
        if cells.is_empty() {
            continue;
        }
        let k = cells[rng.random_range(0..cells.len())];
        let pick_px = Pixel::new(k / OBS_W, k % OBS_W);
        let (x, y) = pixel_to_world(pick_px);
        let pick = Pose::from_yaw([x, y, obs.height[k] as f64], 0.0);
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
            rot_index: rotation_index(&pick, &place),
            pick_confidence: 1.0,
            place_confidence: 1.0,
        });
    }
    None
}

/// Cells of the object's top-down mask to pick from: the mask eroded by a 3×3 square, so that
/// the cell's corner (where `pixel_to_world` puts the pick) lies on the object and not just
/// beside it (a mask cell only needs part of its area covered); the whole mask when erosion
/// leaves nothing (very thin objects).
fn pick_cells(seg: &[Option<ObjectId>], id: ObjectId) -> Vec<usize> {
    let owned = |r: isize, c: isize| {
        r >= 0
            && c >= 0
            && (r as usize) < OBS_H
            && (c as usize) < OBS_W
            && seg[r as usize * OBS_W + c as usize] == Some(id)
    };
    let mask: Vec<usize> = (0..seg.len()).filter(|&k| seg[k] == Some(id)).collect();
    let inner: Vec<usize> = mask
        .iter()
        .copied()
        .filter(|&k| {
            let (r, c) = ((k / OBS_W) as isize, (k % OBS_W) as isize);
            (-1..=1).all(|dr| (-1..=1).all(|dc| owned(r + dr, c + dc)))
        })
        .collect();
    if inner.is_empty() {
        mask
    } else {
        inner
    }
}

/// Discrete rotation label of an expert action (§4): θ = yaw(pick) − yaw(place), rounded to
/// 10° steps, modulo 36.
pub fn rotation_index(pick: &Pose, place: &Pose) -> usize {
    let theta = pick.yaw() - place.yaw();
    let step = 2.0 * std::f64::consts::PI / N_ROTATIONS as f64;
    ((theta / step).round() as i64).rem_euclid(N_ROTATIONS as i64) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_label_is_minus_place_yaw() {
        let pick = Pose::from_yaw([0.5, 0.0, 0.0], 0.0);
        let place = Pose::from_yaw([0.5, 0.0, 0.0], -30f64.to_radians());
        assert_eq!(rotation_index(&pick, &place), 3);
        let place = Pose::from_yaw([0.5, 0.0, 0.0], 30f64.to_radians());
        assert_eq!(rotation_index(&pick, &place), 33);
        let place = Pose::from_yaw([0.5, 0.0, 0.0], 0.0);
        assert_eq!(rotation_index(&pick, &place), 0);
    }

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
}
