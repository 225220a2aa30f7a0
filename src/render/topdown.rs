//! Vertical ray casts over the heightmap grid (spec §3.2–§3.4): for every cell, where the
//! highest visible surface is, whose it is and what colour it has.
//!
//! Rays are cast per object over the cells its bounding circle covers, so a cell costs nothing
//! unless something is above it; the table (z = 0, the whole map) is the default surface.

use super::pixel::{BOUNDS, OBS_H, OBS_W, PIXEL_SIZE};
use super::visual::VisualPart;
use super::Observation;
use rapier3d::math::{Pose, Vector};
use rapier3d::parry::query::Ray;

/// Albedo of the visible table (spec §1: 0.2 grey).
pub const TABLE_ALBEDO: [u8; 3] = [51, 51, 51];
/// Colour the table renders at in the original's observations (spec §2.3).
pub const TABLE_RENDERED: [u8; 3] = [47, 47, 47];
/// Upward surfaces render at this fraction of their albedo (spec §2.3: ≈ 0.935, floored; 0.9375
/// reproduces both the measured red (255, 87, 89) → (239, 81, 83) and white → 239).
pub const SHADING: f32 = 0.9375;

/// Rays per cell along each axis; a cell takes the highest of its `SUBSAMPLES²` hits, as the
/// original keeps the highest of the camera points falling in a cell.
pub const SUBSAMPLES: usize = 2;

/// One object as the renderer needs it.
pub struct SceneItem<'a> {
    /// Caller's key, reported back in [`TopDown::owner`].
    pub key: usize,
    /// World pose of the object frame.
    pub pose: Pose,
    pub parts: &'a [VisualPart],
}

/// Raw top-down maps: height (m above z = 0), albedo and owner per cell, row-major
/// `[OBS_H][OBS_W]`. Cells showing the table have height 0, [`TABLE_ALBEDO`] and owner `None`.
#[derive(Debug, Clone, PartialEq)]
pub struct TopDown {
    pub height: Vec<f32>,
    pub albedo: Vec<[u8; 3]>,
    pub owner: Vec<Option<usize>>,
}

/// Casts the rays. Surfaces at or above `z_max` are cut (the map keeps z < `z_max`).
pub fn top_down<'a>(items: impl IntoIterator<Item = SceneItem<'a>>, z_max: f32) -> TopDown {
    let n = OBS_H * OBS_W;
    let mut out = TopDown {
        height: vec![0.0; n],
        albedo: vec![TABLE_ALBEDO; n],
        owner: vec![None; n],
    };
    let (x0, y0, ps) = (BOUNDS[0][0] as f32, BOUNDS[1][0] as f32, PIXEL_SIZE as f32);
    let z_top = z_max - 1e-5;
    let dir = Vector::new(0.0, 0.0, -1.0);
    for item in items {
        for part in item.parts {
            let pose = item.pose * part.local;
            let r = part.bounding_radius();
            let c = pose.translation;
            if c.z - r >= z_max || c.z + r <= 0.0 {
                continue;
            }
            let col_lo = (((c.x - r - x0) / ps).floor().max(0.0)) as usize;
            let col_hi = (((c.x + r - x0) / ps).ceil().min(OBS_W as f32 - 1.0)).max(-1.0);
            let row_lo = (((c.y - r - y0) / ps).floor().max(0.0)) as usize;
            let row_hi = (((c.y + r - y0) / ps).ceil().min(OBS_H as f32 - 1.0)).max(-1.0);
            if col_hi < 0.0 || row_hi < 0.0 {
                continue;
            }
            let (col_hi, row_hi) = (col_hi as usize, row_hi as usize);
            let inv = pose.inverse();
            let local_dir = inv.transform_vector(dir);
            for row in row_lo..=row_hi {
                for col in col_lo..=col_hi {
                    let cell = row * OBS_W + col;
                    let mut best = out.height[cell];
                    let mut hit = false;
                    for sy in 0..SUBSAMPLES {
                        for sx in 0..SUBSAMPLES {
                            let f = |k: usize| (k as f32 + 0.5) / SUBSAMPLES as f32;
                            let x = x0 + (col as f32 + f(sx)) * ps;
                            let y = y0 + (row as f32 + f(sy)) * ps;
                            let origin = inv.transform_point(Vector::new(x, y, z_top));
                            let ray = Ray::new(origin, local_dir);
                            if let Some(t) = part.cast_local_ray(&ray, z_top) {
                                let z = z_top - t;
                                if z > best {
                                    best = z;
                                    hit = true;
                                }
                            }
                        }
                    }
                    if hit {
                        out.height[cell] = best;
                        out.albedo[cell] = part.color;
                        out.owner[cell] = Some(item.key);
                    }
                }
            }
        }
    }
    out
}

/// The shaded colour an upward surface of this albedo shows in the original's renders.
pub fn shade(albedo: [u8; 3]) -> [u8; 3] {
    albedo.map(|c| (c as f32 * SHADING).floor() as u8)
}

impl TopDown {
    /// The policy observation: shaded colours (the table at [`TABLE_RENDERED`]) and heights.
    pub fn to_observation(&self) -> Observation {
        let mut obs = Observation::empty();
        for (i, (&h, owner)) in self.height.iter().zip(&self.owner).enumerate() {
            let rgb = match owner {
                Some(_) => shade(self.albedo[i]),
                None => TABLE_RENDERED,
            };
            obs.color[3 * i..3 * i + 3].copy_from_slice(&rgb);
            obs.height[i] = h;
        }
        obs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::visual::VisualShape;
    use rapier3d::math::Rotation;

    #[test]
    fn empty_scene_is_bare_table() {
        let td = top_down(std::iter::empty(), 0.28);
        assert!(td.height.iter().all(|&h| h == 0.0));
        assert!(td.owner.iter().all(|o| o.is_none()));
        let obs = td.to_observation();
        assert!(obs.color.iter().all(|&c| c == TABLE_RENDERED[0]));
    }

    #[test]
    fn shading_matches_measured_colours() {
        assert_eq!(shade([255, 87, 89]), [239, 81, 83]);
        assert_eq!(shade([255, 255, 255]), [239, 239, 239]);
        assert_eq!(shade(TABLE_ALBEDO), TABLE_RENDERED);
    }

    #[test]
    fn higher_part_wins_and_cut_at_zmax() {
        let parts = [VisualPart::new(
            Pose::IDENTITY,
            VisualShape::Cuboid {
                half: [0.02, 0.02, 0.02],
            },
            [9, 9, 9],
        )];
        let low = SceneItem {
            key: 1,
            pose: Pose::translation(0.5, 0.0, 0.02),
            parts: &parts,
        };
        let high = SceneItem {
            key: 2,
            pose: Pose::from_parts(Vector::new(0.5, 0.0, 0.05), Rotation::from_rotation_z(0.3)),
            parts: &parts,
        };
        let td = top_down([low, high], 0.28);
        let cell = 160 * OBS_W + 80;
        assert_eq!(td.owner[cell], Some(2));
        assert!((td.height[cell] - 0.07).abs() < 1e-5);
        let tall = SceneItem {
            key: 3,
            pose: Pose::translation(0.5, 0.0, 0.27),
            parts: &parts,
        };
        let td = top_down([tall], 0.28);
        assert!(td.height[cell] < 0.28);
    }
}
