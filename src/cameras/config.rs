//! A camera set: the cameras (intrinsics and pose) and the top-down grid their captures are
//! fused into. Same JSON layout as `cameras/ravens-d415.json`.

use super::error::CameraError;
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The original benchmark's three RealSense D415 cameras (front, left, right) with CLIPort's
/// observation bounds and pixel size: the shipped `cameras/ravens-d415.json`.
pub const RAVENS_D415_JSON: &str = include_str!("../../cameras/ravens-d415.json");

/// How far |q| of a camera's rotation may be from 1.
pub const QUATERNION_TOLERANCE: f64 = 1e-3;

/// One pinhole RGB-D camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    /// Names the capture's files: `<name>-color.png`, `<name>-depth.png` / `<name>-depth.npy`.
    pub name: String,
    /// `[height, width]` of both images, in pixels.
    pub image_size: [usize; 2],
    /// The 3×3 intrinsic matrix, row-major: fx, 0, cx, 0, fy, cy, 0, 0, 1 (skew is ignored).
    pub intrinsics: [f64; 9],
    /// The optical centre in world metres.
    pub position: [f64; 3],
    /// The camera-to-world rotation as a unit quaternion (x, y, z, w). The camera looks along
    /// its +z, with +x along image columns and +y down image rows.
    pub rotation_xyzw: [f64; 4],
    /// Near and far planes of the sensor (metres); kept for the record, not used by fusion.
    pub zrange: [f64; 2],
}

/// Cameras and the grid they are fused into.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSet {
    /// Free text about the set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub about: Option<String>,
    /// `[[x_min, x_max], [y_min, y_max], [z_min, z_max]]` in world metres; lower bounds
    /// inclusive, upper exclusive.
    pub bounds: [[f64; 2]; 3],
    /// The side of one grid cell in metres.
    pub pixel_size: f64,
    pub cameras: Vec<Camera>,
}

impl CameraSet {
    /// The shipped D415 triple ([`RAVENS_D415_JSON`]).
    pub fn ravens_d415() -> Self {
        Self::from_json(RAVENS_D415_JSON, "built-in cameras/ravens-d415.json")
            .expect("the shipped camera set is valid")
    }

    /// Parses and checks a camera set; `origin` names it in errors.
    pub fn from_json(text: &str, origin: &str) -> Result<Self, CameraError> {
        let set: Self = serde_json::from_str(text).map_err(|e| CameraError::Config {
            origin: origin.to_string(),
            detail: e.to_string(),
        })?;
        set.validate().map_err(|detail| CameraError::Config {
            origin: origin.to_string(),
            detail,
        })?;
        Ok(set)
    }

    /// Reads and checks a camera set file.
    pub fn read(path: &Path) -> Result<Self, CameraError> {
        let text = std::fs::read_to_string(path).map_err(|source| CameraError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json(&text, &path.display().to_string())
    }

    /// `(rows, columns)` of the grid: rows along y, columns along x, each
    /// `round(extent / pixel_size)` as the original computes them.
    pub fn grid(&self) -> (usize, usize) {
        let cells = |axis: usize| {
            let n = ((self.bounds[axis][1] - self.bounds[axis][0]) / self.pixel_size).round();
            if n.is_finite() && n >= 1.0 && n <= (1u64 << 24) as f64 {
                n as usize
            } else {
                0
            }
        };
        (cells(1), cells(0))
    }

    /// Why the set cannot be used, if it cannot.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.pixel_size.is_finite() && self.pixel_size > 0.0) {
            return Err(format!(
                "pixel_size must be a positive number of metres, got {}",
                self.pixel_size
            ));
        }
        for (axis, name) in ["x", "y", "z"].iter().enumerate() {
            let [lo, hi] = self.bounds[axis];
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(format!(
                    "bounds hold no cell: {name} runs from {lo} to {hi} (the lower bound must be \
                     below the upper one)"
                ));
            }
        }
        let (rows, cols) = self.grid();
        if rows == 0 || cols == 0 {
            return Err(format!(
                "bounds hold no cell: {:.4} m × {:.4} m at pixel_size {} gives {rows} row(s) × \
                 {cols} column(s)",
                self.bounds[1][1] - self.bounds[1][0],
                self.bounds[0][1] - self.bounds[0][0],
                self.pixel_size
            ));
        }
        if self.cameras.is_empty() {
            return Err("no cameras listed".into());
        }
        for (i, cam) in self.cameras.iter().enumerate() {
            cam.validate()
                .map_err(|e| format!("camera `{}`: {e}", cam.name))?;
            if self.cameras[..i].iter().any(|c| c.name == cam.name) {
                return Err(format!("camera `{}` is listed twice", cam.name));
            }
        }
        Ok(())
    }
}

impl Camera {
    /// Why the camera cannot be used, if it cannot.
    pub fn validate(&self) -> Result<(), String> {
        let name_ok = !self.name.is_empty()
            && self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
            && !self.name.starts_with('.');
        if !name_ok {
            return Err(
                "the name must be letters, digits, `-`, `_` or `.` (it names the image files)"
                    .into(),
            );
        }
        let [h, w] = self.image_size;
        if h == 0 || w == 0 {
            return Err(format!("image_size [{h}, {w}] holds no pixel"));
        }
        if self
            .intrinsics
            .iter()
            .chain(&self.position)
            .chain(&self.rotation_xyzw)
            .any(|v| !v.is_finite())
        {
            return Err("intrinsics, position and rotation_xyzw must be finite numbers".into());
        }
        let (fx, fy) = (self.intrinsics[0], self.intrinsics[4]);
        if fx <= 0.0 || fy <= 0.0 {
            return Err(format!(
                "the focal lengths fx = {fx}, fy = {fy} (intrinsics[0], intrinsics[4]) must be \
                 positive"
            ));
        }
        let norm = self.rotation_xyzw.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > QUATERNION_TOLERANCE {
            return Err(format!(
                "rotation_xyzw {:?} is not a unit quaternion (|q| = {norm:.6}, allowed 1 ± \
                 {QUATERNION_TOLERANCE})",
                self.rotation_xyzw
            ));
        }
        Ok(())
    }

    /// `(fx, fy, cx, cy)`.
    pub fn focal_and_centre(&self) -> (f64, f64, f64, f64) {
        let k = &self.intrinsics;
        (k[0], k[4], k[2], k[5])
    }

    /// The camera-to-world rotation matrix (the quaternion normalised).
    pub fn rotation(&self) -> Matrix3<f64> {
        let [x, y, z, w] = self.rotation_xyzw;
        UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z))
            .to_rotation_matrix()
            .into_inner()
    }

    /// The optical centre.
    pub fn translation(&self) -> Vector3<f64> {
        Vector3::from(self.position)
    }

    /// The world point seen at pixel (row `v`, column `u`) at depth `d` along the optical axis:
    /// `x = (u − cx)·d/fx`, `y = (v − cy)·d/fy`, `z = d`, then rotated and moved by the pose.
    pub fn back_project(&self, u: f64, v: f64, d: f64) -> Vector3<f64> {
        let (fx, fy, cx, cy) = self.focal_and_centre();
        let p = Vector3::new((u - cx) * d / fx, (v - cy) * d / fy, d);
        self.rotation() * p + self.translation()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn looking_down() -> Camera {
        // Camera at (0.5, 0, 1) looking straight down: camera +z = world −z, camera +x = world
        // +x, camera +y = world −y (a rotation of π about x).
        Camera {
            name: "top".into(),
            image_size: [4, 6],
            intrinsics: [100.0, 0.0, 3.0, 0.0, 200.0, 2.0, 0.0, 0.0, 1.0],
            position: [0.5, 0.0, 1.0],
            rotation_xyzw: [1.0, 0.0, 0.0, 0.0],
            zrange: [0.01, 10.0],
        }
    }

    #[test]
    fn back_projection_follows_the_pinhole_rules() {
        let cam = looking_down();
        // The principal point at depth 0.8 lies straight below the camera.
        let p = cam.back_project(3.0, 2.0, 0.8);
        assert!((p - Vector3::new(0.5, 0.0, 0.2)).norm() < 1e-12, "{p}");
        // One column right: x = (u − cx)·d/fx = 0.008; one row down: y = −(v − cy)·d/fy.
        let p = cam.back_project(4.0, 3.0, 0.8);
        assert!((p - Vector3::new(0.508, -0.004, 0.2)).norm() < 1e-12, "{p}");
    }

    #[test]
    fn the_shipped_set_is_the_d415_triple_over_the_observation_grid() {
        let set = CameraSet::ravens_d415();
        assert_eq!(set.grid(), (320, 160));
        let names: Vec<_> = set.cameras.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["front", "left", "right"]);
        // The front camera sits at (1, 0, 0.75) and looks at the table in front of it.
        let front = &set.cameras[0];
        let p = front.back_project(320.0, 240.0, 1.0);
        assert!(p.z < 0.75 && p.x < 1.0, "{p}");
    }

    #[test]
    fn bad_sets_are_refused_with_the_reason() {
        let mut set = CameraSet::ravens_d415();
        set.cameras[1].rotation_xyzw = [0.0, 0.0, 0.0, 1.01];
        let e = set.validate().unwrap_err();
        assert!(e.contains("left") && e.contains("unit quaternion"), "{e}");
        // Within the tolerance is fine.
        set.cameras[1].rotation_xyzw = [0.0, 0.0, 0.0, 1.0005];
        set.validate().unwrap();
        let mut set = CameraSet::ravens_d415();
        set.bounds[0] = [0.5, 0.501];
        assert!(set.validate().unwrap_err().contains("no cell"));
        set.bounds[0] = [0.5, 0.4];
        assert!(set.validate().unwrap_err().contains("no cell"));
        let mut set = CameraSet::ravens_d415();
        set.cameras[2].name = "front".into();
        assert!(set.validate().unwrap_err().contains("twice"));
        set.cameras[2].name = "../x".into();
        assert!(set.validate().is_err());
    }
}
