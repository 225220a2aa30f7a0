//! Pose algebra on [`Pose`] (position + xyzw quaternion) through nalgebra isometries.

use crate::vocab::Pose;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

pub fn to_iso(p: &Pose) -> Isometry3<f64> {
    let [x, y, z, w] = p.rotation;
    Isometry3::from_parts(
        Translation3::new(p.position[0], p.position[1], p.position[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
    )
}

pub fn from_iso(i: &Isometry3<f64>) -> Pose {
    let q = i.rotation.into_inner();
    let t = i.translation.vector;
    Pose {
        position: [t.x, t.y, t.z],
        rotation: [q.i, q.j, q.k, q.w],
    }
}

/// `a ∘ b`: `b` expressed in `a`'s frame, brought to the world.
pub fn compose(a: &Pose, b: &Pose) -> Pose {
    from_iso(&(to_iso(a) * to_iso(b)))
}

pub fn invert(a: &Pose) -> Pose {
    from_iso(&to_iso(a).inverse())
}

/// A point in `frame`'s local coordinates, in world coordinates.
pub fn apply(frame: &Pose, p: [f64; 3]) -> [f64; 3] {
    let v = to_iso(frame) * nalgebra::Point3::new(p[0], p[1], p[2]);
    [v.x, v.y, v.z]
}

/// The yaw-only version of a pose (position kept, roll and pitch dropped).
pub fn yaw_only(p: &Pose) -> Pose {
    Pose::from_yaw(p.position, yaw_of(p))
}

/// Yaw as the z-angle of R = Ry·Rx·Rz... for the tilts that occur here (a few degrees) all
/// conventions agree; this is the z-angle of nalgebra's roll-pitch-yaw decomposition.
pub fn yaw_of(p: &Pose) -> f64 {
    to_iso(p).rotation.euler_angles().2
}

/// Planar distance between two positions.
pub fn planar_distance(a: &Pose, b: &Pose) -> f64 {
    let dx = a.position[0] - b.position[0];
    let dy = a.position[1] - b.position[1];
    (dx * dx + dy * dy).sqrt()
}

/// 3-D distance between two positions.
pub fn distance(a: &Pose, b: &Pose) -> f64 {
    (Vector3::from(a.position) - Vector3::from(b.position)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
    }

    #[test]
    fn compose_and_invert_are_consistent() {
        let a = Pose::from_yaw([0.4, -0.1, 0.02], 0.7);
        let b = Pose::from_yaw([0.05, 0.01, 0.0], -1.2);
        let ab = compose(&a, &b);
        let back = compose(&invert(&a), &ab);
        assert!(close(back.position, b.position));
        assert!((yaw_of(&back) - (-1.2)).abs() < 1e-9);
        assert!((yaw_of(&ab) - (0.7 - 1.2)).abs() < 1e-9);
    }

    #[test]
    fn apply_rotates_about_z_counter_clockwise() {
        let f = Pose::from_yaw([0.5, 0.0, 0.0], std::f64::consts::FRAC_PI_2);
        assert!(close(apply(&f, [0.1, 0.0, 0.0]), [0.5, 0.1, 0.0]));
    }

    #[test]
    fn yaw_matches_the_agent_pose_convention() {
        for k in 0..12 {
            let yaw = -3.0 + 0.5 * k as f64;
            let p = Pose::from_yaw([0.0; 3], yaw);
            assert!((yaw_of(&p) - p.yaw()).abs() < 1e-9);
        }
    }
}
