//! A rigid pose: position and unit quaternion (spec `tasks.md` §4).

use serde::{Deserialize, Serialize};

/// A position (x, y, z in metres) and a quaternion written (x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: [f64; 3],
    pub rotation: [f64; 4],
}

impl Pose {
    /// A pose rotated only about world +z by `yaw` radians.
    pub fn from_yaw(position: [f64; 3], yaw: f64) -> Self {
        let (s, c) = (yaw / 2.0).sin_cos();
        Self {
            position,
            rotation: [0.0, 0.0, s, c],
        }
    }

    /// The yaw of a yaw-only quaternion, in (−π, π].
    pub fn yaw(&self) -> f64 {
        let [x, y, z, w] = self.rotation;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }
}
