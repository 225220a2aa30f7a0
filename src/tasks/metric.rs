//! The two reward metrics of the common engine (spec `tasks.md` §7.2, §7.3).

use super::frames::{apply, compose, invert, planar_distance, yaw_of};
use crate::vocab::Pose;

/// Spacing of zone sample points.
const POINT_SPACING: f64 = 0.02;

/// Pose match (§7.2): planar distance < `pos_eps` and, when `symmetry` > 0, the yaw error
/// folded by the symmetry < `rot_eps`.
pub fn pose_matches(pose: &Pose, target: &Pose, symmetry: f64, pos_eps: f64, rot_eps: f64) -> bool {
    if planar_distance(pose, target) >= pos_eps {
        return false;
    }
    if symmetry <= 0.0 {
        return true;
    }
    let mut d = (yaw_of(pose) - yaw_of(target)).abs() % symmetry;
    if d > symmetry / 2.0 {
        d = symmetry - d;
    }
    d < rot_eps
}

/// Local sample points of an object of extent `d` (§7.3): a 2 cm grid from −d/2 (inclusive) to
/// d/2 (exclusive) on each axis. For mesh objects pass the mesh scale, which yields one point.
pub fn zone_points(d: [f64; 3]) -> Vec<[f64; 3]> {
    let axis = |len: f64| -> Vec<f64> {
        let (start, stop) = (-len / 2.0, len / 2.0);
        let n = ((stop - start) / POINT_SPACING).ceil().max(0.0) as usize;
        (0..n).map(|i| start + i as f64 * POINT_SPACING).collect()
    };
    let (xs, ys, zs) = (axis(d[0]), axis(d[1]), axis(d[2]));
    let mut out = Vec::with_capacity(xs.len() * ys.len() * zs.len());
    for &z in &zs {
        for &y in &ys {
            for &x in &xs {
                out.push([x, y, z]);
            }
        }
    }
    out
}

/// How many of an object's sample points (object frame, object at `pose`) lie inside the zone
/// (`zone` pose, `size` x/y extent, strict), below `zmax` in the zone frame.
pub fn points_in_zone(
    points: &[[f64; 3]],
    pose: &Pose,
    zone: &Pose,
    size: [f64; 3],
    zmax: f64,
) -> usize {
    let obj_to_zone = compose(&invert(zone), pose);
    points
        .iter()
        .map(|&p| apply(&obj_to_zone, p))
        .filter(|p| p[0].abs() < size[0] / 2.0 && p[1].abs() < size[1] / 2.0 && p[2] < zmax)
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn pose_match_is_planar_and_symmetry_aware() {
        let t = Pose::from_yaw([0.5, 0.0, 0.02], 0.0);
        let up = Pose::from_yaw([0.5, 0.005, 0.30], 0.0);
        assert!(pose_matches(&up, &t, 0.0, 0.01, 15f64.to_radians()));
        let far = Pose::from_yaw([0.5, 0.011, 0.02], 0.0);
        assert!(!pose_matches(&far, &t, 0.0, 0.01, 15f64.to_radians()));
        // 88° off matches a square (π/2) but not an asymmetric piece.
        let turned = Pose::from_yaw([0.5, 0.0, 0.02], 88f64.to_radians());
        assert!(pose_matches(
            &turned,
            &t,
            PI / 2.0,
            0.01,
            15f64.to_radians()
        ));
        assert!(!pose_matches(
            &turned,
            &t,
            2.0 * PI,
            0.01,
            15f64.to_radians()
        ));
        // Folding works both ways round: 350° is 10° off.
        let wrapped = Pose::from_yaw([0.5, 0.0, 0.02], (-10f64).to_radians());
        assert!(pose_matches(
            &wrapped,
            &t,
            2.0 * PI,
            0.01,
            15f64.to_radians()
        ));
    }

    #[test]
    fn sample_points_follow_numpy_arange() {
        assert_eq!(zone_points([0.04, 0.04, 0.04]).len(), 8);
        assert_eq!(zone_points([0.05, 0.09, 0.05]).len(), 3 * 5 * 3);
        let mesh = zone_points([0.003, 0.003, 0.001]);
        assert_eq!(mesh.len(), 1);
        assert!((mesh[0][0] + 0.0015).abs() < 1e-12 && (mesh[0][2] + 0.0005).abs() < 1e-12);
    }

    #[test]
    fn zone_counts_points_inside_the_rotated_footprint() {
        let zone = Pose::from_yaw([0.5, 0.0, 0.025], PI / 4.0);
        let size = [0.2, 0.1, 0.05];
        let pts = zone_points([0.05, 0.05, 0.05]);
        let inside = Pose::from_yaw([0.5, 0.0, 0.026], 0.3);
        assert_eq!(
            points_in_zone(&pts, &inside, &zone, size, 0.0525),
            pts.len()
        );
        // Along the zone's short axis (world direction (-sin45, cos45)), 9 cm out: the nearest
        // points (2.5 cm nearer) are still 1.5 cm outside the 5 cm half-width.
        let out = Pose::from_yaw(
            [
                0.5 - 0.09 * std::f64::consts::FRAC_1_SQRT_2,
                0.09 * std::f64::consts::FRAC_1_SQRT_2,
                0.026,
            ],
            0.0,
        );
        assert_eq!(points_in_zone(&pts, &out, &zone, size, 0.0525), 0);
        // Stacked on another box: the top layer of points is above zmax.
        let stacked = Pose::from_yaw([0.5, 0.0, 0.076], 0.0);
        let n = points_in_zone(&pts, &stacked, &zone, size, 0.0525);
        assert!(n > 0 && n < pts.len(), "{n}");
    }
}
