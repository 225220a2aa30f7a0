//! Fusing RGB-D frames into top-down colour and height maps, as the original does
//! (`cliport/utils/utils.py`: `get_pointcloud`, `transform_pointcloud`, `get_heightmap`,
//! `reconstruct_heightmaps`, `get_fused_heightmap`).
//!
//! - Every pixel with a depth reading is back-projected (`x = (u − cx)·d/fx`,
//!   `y = (v − cy)·d/fy`, `z = d`) and moved into the world by the camera's pose.
//! - Points outside the bounds are dropped (lower bound inclusive, upper exclusive).
//! - Per camera, the highest point of each cell wins; the cell is
//!   `floor((x − x_min)/pixel_size)` for the column and `floor((y − y_min)/pixel_size)` for
//!   the row. Its height is `z − z_min`.
//! - The views are fused: the height is the maximum over the views (a cell no view saw is 0),
//!   the colour the mean over the views whose colour there is not black, rounded (half to
//!   even, as numpy does) to uint8.

use super::config::{Camera, CameraSet};
use super::error::CameraError;
use crate::vocab::Observation;
use crate::vocab::{BOUNDS, OBS_H, OBS_W, PIXEL_SIZE};

/// A depth image, row-major `[height][width]`, along the optical axis.
#[derive(Debug, Clone, PartialEq)]
pub enum DepthImage {
    /// Metres; 0 means no reading. NaN and negative values are refused.
    Metres(Vec<f32>),
    /// Millimetres (a uint16 depth PNG); 0 means no reading.
    Millimetres(Vec<u16>),
}

impl DepthImage {
    pub fn len(&self) -> usize {
        match self {
            Self::Metres(d) => d.len(),
            Self::Millimetres(d) => d.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The first pixel (index) whose depth is NaN, infinite or negative.
    pub fn first_bad(&self) -> Option<(usize, f32)> {
        match self {
            Self::Metres(d) => d
                .iter()
                .position(|v| !(v.is_finite() && *v >= 0.0))
                .map(|i| (i, d[i])),
            Self::Millimetres(_) => None,
        }
    }
}

/// One camera's capture: colour row-major HWC RGB and depth, both of the camera's image size.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub color: Vec<u8>,
    pub depth: DepthImage,
}

/// Fused top-down maps: `rows × cols` cells (rows along y, columns along x), colour row-major
/// HWC RGB, heights in metres above `z_min`.
#[derive(Debug, Clone, PartialEq)]
pub struct FusedMaps {
    pub rows: usize,
    pub cols: usize,
    pub color: Vec<u8>,
    pub height: Vec<f32>,
}

impl FusedMaps {
    /// The agent's observation: the maps must cover CLIPort's observation bounds at its pixel
    /// size (320 × 160 cells), the grid the agent's pixels and poses refer to.
    pub fn into_observation(self, set: &CameraSet) -> Result<Observation, CameraError> {
        check_observation_grid(set)?;
        if (self.rows, self.cols) != (OBS_H, OBS_W) {
            return Err(CameraError::Grid(format!(
                "fused maps of {} × {} cells; the observation is {OBS_H} × {OBS_W}",
                self.rows, self.cols
            )));
        }
        Ok(Observation {
            color: self.color,
            height: self.height,
        })
    }
}

/// Checks that `set` fuses CLIPort's observation bounds at its pixel size (320 × 160 cells).
pub fn check_observation_grid(set: &CameraSet) -> Result<(), CameraError> {
    let same_bounds = set
        .bounds
        .iter()
        .flatten()
        .zip(BOUNDS.iter().flatten())
        .all(|(a, b)| (a - b).abs() < 1e-9);
    if !same_bounds || (set.pixel_size - PIXEL_SIZE).abs() > 1e-12 || set.grid() != (OBS_H, OBS_W) {
        let (rows, cols) = set.grid();
        return Err(CameraError::Grid(format!(
            "the camera set fuses bounds {:?} at pixel size {} ({rows} × {cols} cells); the \
             agent's observation covers {BOUNDS:?} at {PIXEL_SIZE} ({OBS_H} × {OBS_W} cells)",
            set.bounds, set.pixel_size
        )));
    }
    Ok(())
}

/// Checks that `frames` (one per camera of `set`, in its order) have the cameras' image sizes
/// and hold no NaN, infinite or negative depth.
pub fn check_frames(set: &CameraSet, frames: &[Frame]) -> Result<(), CameraError> {
    if frames.len() != set.cameras.len() {
        return Err(CameraError::Grid(format!(
            "{} frame(s) for {} camera(s)",
            frames.len(),
            set.cameras.len()
        )));
    }
    for (cam, frame) in set.cameras.iter().zip(frames) {
        let [h, w] = cam.image_size;
        let bad = |detail: String| CameraError::Frame {
            camera: cam.name.clone(),
            detail,
        };
        if frame.color.len() != h * w * 3 {
            return Err(bad(format!(
                "the colour image has {} values, expected {h}×{w}×3",
                frame.color.len()
            )));
        }
        if frame.depth.len() != h * w {
            return Err(bad(format!(
                "the depth image has {} values, expected {h}×{w}",
                frame.depth.len()
            )));
        }
        if let Some((i, v)) = frame.depth.first_bad() {
            return Err(bad(format!(
                "depth {v} at row {}, column {} (depth must be a finite number ≥ 0; 0 = no \
                 reading)",
                i / w,
                i % w
            )));
        }
    }
    Ok(())
}

/// Fuses one frame per camera of `set` (in its order) into top-down maps over the set's
/// bounds and pixel size.
pub fn fuse(set: &CameraSet, frames: &[Frame]) -> Result<FusedMaps, CameraError> {
    set.validate().map_err(|detail| CameraError::Config {
        origin: "given camera set".into(),
        detail,
    })?;
    check_frames(set, frames)?;
    Ok(fuse_checked(set, frames))
}

/// [`fuse`] of a valid set and frames that [`check_frames`] accepts (the crate's own renders).
pub(crate) fn fuse_checked(set: &CameraSet, frames: &[Frame]) -> FusedMaps {
    let (rows, cols) = set.grid();
    let cells = rows * cols;
    let mut height = vec![0f32; cells];
    let mut sum = vec![[0u32; 3]; cells];
    let mut count = vec![0u32; cells];
    // One camera's maps: its highest point per cell (height above z_min, −∞ = none) and
    // that point's colour.
    let mut view_z = vec![f32::NEG_INFINITY; cells];
    let mut view_rgb = vec![[0u8; 3]; cells];
    for (cam, frame) in set.cameras.iter().zip(frames) {
        view_z.fill(f32::NEG_INFINITY);
        view_rgb.fill([0; 3]);
        match &frame.depth {
            DepthImage::Metres(d) => project(
                set,
                cam,
                &frame.color,
                d.as_slice(),
                |m: f32| f64::from(m),
                &mut view_z,
                &mut view_rgb,
            ),
            DepthImage::Millimetres(d) => project(
                set,
                cam,
                &frame.color,
                d.as_slice(),
                |mm: u16| f64::from(mm) * 1e-3,
                &mut view_z,
                &mut view_rgb,
            ),
        }
        let seen = view_z.iter().zip(&view_rgb);
        let fused = height.iter_mut().zip(sum.iter_mut().zip(count.iter_mut()));
        for ((&z, &c), (h, (s, n))) in seen.zip(fused) {
            if z == f32::NEG_INFINITY {
                continue;
            }
            *h = h.max(z);
            if c != [0, 0, 0] {
                for (s, v) in s.iter_mut().zip(c) {
                    *s += u32::from(v);
                }
                *n += 1;
            }
        }
    }
    let mut color = vec![0u8; cells * 3];
    for ((out, s), &n) in color.chunks_exact_mut(3).zip(&sum).zip(&count) {
        if n > 0 {
            for (o, &v) in out.iter_mut().zip(s) {
                *o = mean_u8(v, n);
            }
        }
    }
    FusedMaps {
        rows,
        cols,
        color,
        height,
    }
}

/// `round(sum / n)` with halves to even (numpy's `np.round`), as uint8.
fn mean_u8(sum: u32, n: u32) -> u8 {
    (f64::from(sum) / f64::from(n)).round_ties_even().min(255.0) as u8
}

/// The cell `floor((p − lo)/pixel_size)` clipped to `[0, n − 1]` as the original clips it,
/// given `inv_pixel_size` = 1 / pixel_size (a product, not a quotient: it may differ from the
/// quotient in the last bit, which moves a point only when it lies on a cell border to within
/// 1e-16 of the cell). `as usize` truncates toward zero and turns negatives into 0: the same
/// as the floor, then the clip, for every finite value.
#[inline]
pub fn cell_of(p: f64, lo: f64, inv_pixel_size: f64, n: usize) -> usize {
    (((p - lo) * inv_pixel_size) as usize).min(n - 1)
}

/// Whether `p` lies in `[lo, hi)`.
#[inline]
pub fn in_bounds(p: f64, [lo, hi]: [f64; 2]) -> bool {
    p >= lo && p < hi
}

/// Back-projects one camera's pixels into `view_z` / `view_rgb`: the highest point per cell
/// (its height above `z_min`) and its colour.
fn project<T: Copy>(
    set: &CameraSet,
    cam: &Camera,
    color: &[u8],
    depth: &[T],
    metres: impl Fn(T) -> f64,
    view_z: &mut [f32],
    view_rgb: &mut [[u8; 3]],
) {
    let [h, w] = cam.image_size;
    let (rows, cols) = set.grid();
    let (fx, fy, cx, cy) = cam.focal_and_centre();
    let r = cam.rotation();
    let t = cam.translation();
    let [bx, by, bz] = set.bounds;
    let inv_ps = 1.0 / set.pixel_size;
    // The camera-frame point is d·(rx, ry, 1) with rx = (u − cx)/fx, ry = (v − cy)/fy; its
    // world position d·R·(rx, ry, 1) + t, with R·(rx, ry, 1) = rx·R₀ + (ry·R₁ + R₂).
    let rx: Vec<f64> = (0..w).map(|u| (u as f64 - cx) / fx).collect();
    for v in 0..h {
        let ry = (v as f64 - cy) / fy;
        let base = [
            r[(0, 1)] * ry + r[(0, 2)],
            r[(1, 1)] * ry + r[(1, 2)],
            r[(2, 1)] * ry + r[(2, 2)],
        ];
        let depth_row = &depth[v * w..(v + 1) * w];
        let color_row = &color[v * w * 3..(v + 1) * w * 3];
        for (u, (&raw, &rx)) in depth_row.iter().zip(&rx).enumerate() {
            let d = metres(raw);
            if d <= 0.0 {
                continue;
            }
            let x = (r[(0, 0)] * rx + base[0]) * d + t.x;
            let y = (r[(1, 0)] * rx + base[1]) * d + t.y;
            let z = (r[(2, 0)] * rx + base[2]) * d + t.z;
            if !(in_bounds(x, bx) && in_bounds(y, by) && in_bounds(z, bz)) {
                continue;
            }
            let cell = cell_of(y, by[0], inv_ps, rows) * cols + cell_of(x, bx[0], inv_ps, cols);
            let hz = (z - bz[0]) as f32;
            if hz >= view_z[cell] {
                view_z[cell] = hz;
                view_rgb[cell] = [color_row[3 * u], color_row[3 * u + 1], color_row[3 * u + 2]];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::config::Camera;
    use super::*;

    #[test]
    fn cells_floor_from_the_lower_bound_and_clip() {
        let ps = 1.0 / 0.003125;
        assert_eq!(cell_of(0.25, 0.25, ps, 160), 0);
        assert_eq!(cell_of(0.25 + 0.999 * 0.003125, 0.25, ps, 160), 0);
        assert_eq!(cell_of(0.25 + 1.001 * 0.003125, 0.25, ps, 160), 1);
        assert_eq!(cell_of(-0.5 + 10.5 * 0.003125, -0.5, ps, 320), 10);
        // Just below the upper bound is the last cell, never one past it.
        assert_eq!(cell_of(0.75 - 1e-12, 0.25, ps, 160), 159);
        assert!(in_bounds(0.25, [0.25, 0.75]));
        assert!(!in_bounds(0.75, [0.25, 0.75]));
        assert!(!in_bounds(0.2499999, [0.25, 0.75]));
    }

    /// One camera straight above the grid's centre, 1 m up; 2 × 2 cells of 0.1 m.
    fn tiny_set(cams: usize) -> CameraSet {
        let cam = |i: usize| Camera {
            name: format!("c{i}"),
            image_size: [2, 2],
            // fx = fy = 10, centre between the pixels: pixel (0, 0) sees (−0.05, +0.05) per m.
            intrinsics: [10.0, 0.0, 0.5, 0.0, 10.0, 0.5, 0.0, 0.0, 1.0],
            position: [0.0, 0.0, 1.0],
            rotation_xyzw: [1.0, 0.0, 0.0, 0.0],
            zrange: [0.01, 10.0],
        };
        CameraSet {
            about: None,
            bounds: [[-0.1, 0.1], [-0.1, 0.1], [0.0, 0.5]],
            pixel_size: 0.1,
            cameras: (0..cams).map(cam).collect(),
        }
    }

    #[test]
    fn highest_point_wins_heights_max_and_colours_average_the_seeing_views() {
        let set = tiny_set(2);
        // Camera 0: pixel (row 0, col 0) at depth 0.9 → camera (−0.045, −0.045, 0.9) → world
        // (−0.045, +0.045, 0.1): column 0, row 1 (y up from −0.1). Pixel (0, 1) at depth 0.8
        // → world (+0.04, +0.04, 0.2): column 1, row 1. The bottom row lands in row 0.
        let a = Frame {
            color: vec![10, 20, 30, 40, 50, 60, 0, 0, 0, 1, 1, 1],
            depth: DepthImage::Millimetres(vec![900, 800, 1000, 0]),
        };
        // Camera 1 sees the same columns; its pixel (0, 0) is higher (depth 0.7 → z 0.3).
        let b = Frame {
            color: vec![20, 21, 31, 40, 50, 60, 7, 7, 7, 9, 9, 9],
            depth: DepthImage::Metres(vec![0.7, 0.8, 2.0, 0.95]),
        };
        let maps = fuse(&set, &[a, b]).unwrap();
        assert_eq!((maps.rows, maps.cols), (2, 2));
        let at = |row: usize, col: usize| {
            let i = row * 2 + col;
            (
                maps.height[i],
                [
                    maps.color[3 * i],
                    maps.color[3 * i + 1],
                    maps.color[3 * i + 2],
                ],
            )
        };
        // Row 1, column 0: heights 0.1 and 0.3 → 0.3; colours averaged, 10+20 → 15, 20+21 →
        // 20.5 → 20 (half to even), 30+31 → 30.5 → 30.
        let (h, c) = at(1, 0);
        assert!((h - 0.3).abs() < 1e-6, "{h}");
        assert_eq!(c, [15, 20, 30]);
        let (h, c) = at(1, 1);
        assert!((h - 0.2).abs() < 1e-6, "{h}");
        assert_eq!(c, [40, 50, 60]);
        // Row 0, column 0: camera 0 saw black at z = 0 (kept as seen, but black is not
        // averaged); camera 1's depth 2 m is below the bounds (z = −1), dropped.
        let (h, c) = at(0, 0);
        assert_eq!(h, 0.0);
        assert_eq!(c, [0, 0, 0]);
        // Row 0, column 1: camera 0 has no reading; camera 1 at z = 0.05.
        let (h, c) = at(0, 1);
        assert!((h - 0.05).abs() < 1e-6, "{h}");
        assert_eq!(c, [9, 9, 9]);
    }

    #[test]
    fn frames_that_disagree_with_the_set_are_refused() {
        let set = tiny_set(1);
        let short = Frame {
            color: vec![0; 9],
            depth: DepthImage::Metres(vec![1.0; 4]),
        };
        let e = fuse(&set, &[short]).unwrap_err().to_string();
        assert!(e.contains("c0") && e.contains("colour"), "{e}");
        let nan = Frame {
            color: vec![0; 12],
            depth: DepthImage::Metres(vec![1.0, 1.0, f32::NAN, 1.0]),
        };
        let e = fuse(&set, &[nan]).unwrap_err().to_string();
        assert!(e.contains("NaN") && e.contains("row 1, column 0"), "{e}");
        assert!(fuse(&set, &[]).is_err());
    }

    #[test]
    fn the_mean_rounds_half_to_even() {
        assert_eq!(mean_u8(41, 2), 20);
        assert_eq!(mean_u8(43, 2), 22);
        assert_eq!(mean_u8(100, 3), 33);
        assert_eq!(mean_u8(765, 3), 255);
    }
}
