//! Vertical ray casts over the heightmap grid (spec §3.2–§3.4): for every cell, where the
//! highest visible surface is, whose it is and what colour it has.
//!
//! Rays are cast per object over the cells its bounding circle covers, so a cell costs nothing
//! unless something is above it; the table (z = 0, the whole map) is the default surface.

use crate::sim::SceneItem;
use crate::vocab::{Observation, BOUNDS, OBS_H, OBS_W, PIXEL_SIZE};
use rapier3d::math::Vector;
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
pub const SUBSAMPLES: usize = 3;

/// How far beyond a cell its rays reach, in metres: (low x, high x, low y, high y). The original's
/// fused maps show objects slightly grown (its point clouds are displaced by about a millimetre:
/// spec §3.1 back-projects pixel indices without the half-pixel centre offset, and §3.3 keeps the
/// highest point of three cameras); objects grow most towards +x, where the front camera looks
/// from. Fitted on `tests/fixtures/fidelity` (see `tests/render.rs`).
pub const SAMPLE_REACH: [f32; 4] = [0.001, 0.0005, 0.0005, 0.0005];

/// Where in each cell the rays go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RaySampling {
    /// The policy observation: [`SUBSAMPLES`]² rays spread over the cell and [`SAMPLE_REACH`]
    /// beyond it (objects look as grown as in the original's fused maps).
    Observation,
    /// `n × n` rays evenly inside the cell (no reach).
    Grid(usize),
    /// One ray at the cell's lower corner, the point [`crate::vocab::pixel_to_world`] returns: a cell
    /// owned by an object in this sampling is a pick point on that object (oracle masks).
    Corner,
}

impl RaySampling {
    /// Offsets of the rays from the cell's lower corner.
    pub fn offsets(self) -> Vec<(f32, f32)> {
        match self {
            RaySampling::Observation => sample_offsets(SUBSAMPLES, SAMPLE_REACH),
            RaySampling::Grid(n) => sample_offsets(n.max(1), [0.0; 4]),
            RaySampling::Corner => vec![(0.0, 0.0)],
        }
    }

    /// How far the rays reach beyond the cell.
    fn reach(self) -> f32 {
        match self {
            RaySampling::Observation => SAMPLE_REACH.iter().fold(0.0f32, |a, &b| a.max(b)),
            _ => 0.0,
        }
    }
}

/// Offsets from a cell's lower corner of its `n × n` rays spread over the cell grown by `reach`.
fn sample_offsets(n: usize, reach: [f32; 4]) -> Vec<(f32, f32)> {
    let ps = PIXEL_SIZE as f32;
    let [xl, xh, yl, yh] = reach;
    let at = |k: usize, lo: f32, hi: f32| -lo + (k as f32 + 0.5) / n as f32 * (ps + lo + hi);
    let mut out = Vec::with_capacity(n * n);
    for sy in 0..n {
        for sx in 0..n {
            out.push((at(sx, xl, xh), at(sy, yl, yh)));
        }
    }
    out
}

/// Raw top-down maps: height (m above z = 0), albedo and owner per cell, row-major
/// `[OBS_H][OBS_W]`. Cells with no object have height 0 and owner `None` (and show the
/// `background`).
#[derive(Debug, Clone, PartialEq)]
pub struct TopDown {
    pub height: Vec<f32>,
    pub albedo: Vec<[u8; 3]>,
    pub owner: Vec<Option<usize>>,
    pub background: Background,
}

/// What a cell shows where no object is above it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Background {
    /// The visible table (spec §1: it covers exactly the map): height 0, table colour.
    Table,
    /// Nothing: the cell is unseen, black with height 0 (spec §3.2).
    Empty,
}

/// Casts the rays of the observation ([`RaySampling::Observation`]) over the table. Surfaces
/// at or above `z_max` are cut (the map keeps z < `z_max`).
pub fn top_down<'a>(items: impl IntoIterator<Item = SceneItem<'a>>, z_max: f32) -> TopDown {
    top_down_with(items, z_max, Background::Table, RaySampling::Observation)
}

/// [`top_down`] with a chosen background and ray sampling.
pub fn top_down_with<'a>(
    items: impl IntoIterator<Item = SceneItem<'a>>,
    z_max: f32,
    background: Background,
    sampling: RaySampling,
) -> TopDown {
    let n = OBS_H * OBS_W;
    let offsets = sampling.offsets();
    let mut out = TopDown {
        height: vec![0.0; n],
        albedo: vec![TABLE_ALBEDO; n],
        owner: vec![None; n],
        background,
    };
    let (x0, y0, ps) = (BOUNDS[0][0] as f32, BOUNDS[1][0] as f32, PIXEL_SIZE as f32);
    let z_top = z_max - 1e-5;
    let dir = Vector::new(0.0, 0.0, -1.0);
    for item in items {
        for part in item.parts {
            let pose = item.pose * part.local;
            let (lo, hi) = part.local_bounds();
            // World bounds from the eight corners of the local box.
            let (mut wlo, mut whi) = (Vector::splat(f32::MAX), Vector::splat(f32::MIN));
            for k in 0..8 {
                let corner = Vector::new(
                    if k & 1 == 0 { lo.x } else { hi.x },
                    if k & 2 == 0 { lo.y } else { hi.y },
                    if k & 4 == 0 { lo.z } else { hi.z },
                );
                let w = pose.transform_point(corner);
                wlo = wlo.min(w);
                whi = whi.max(w);
            }
            if wlo.z >= z_max || whi.z <= 0.0 {
                continue;
            }
            let reach = sampling.reach();
            let col_lo = ((wlo.x - reach - x0) / ps).floor().max(0.0) as usize;
            let col_hi = ((whi.x + reach - x0) / ps).floor().min(OBS_W as f32 - 1.0);
            let row_lo = ((wlo.y - reach - y0) / ps).floor().max(0.0) as usize;
            let row_hi = ((whi.y + reach - y0) / ps).floor().min(OBS_H as f32 - 1.0);
            if col_hi < 0.0 || row_hi < 0.0 {
                continue;
            }
            let (col_hi, row_hi) = (col_hi as usize, row_hi as usize);
            let inv = pose.inverse();
            let local_dir = inv.transform_vector(dir);
            // An upright part is only hit by rays whose local xy lies over its local bounds:
            // cells farther than half a cell diagonal (+ the rays' reach) are skipped.
            let upright = local_dir.z < -0.9999;
            // An upright prism answers its many point-in-outline tests from a banded index.
            let prism = if upright { part.prism_index() } else { None };
            let slack = ps * std::f32::consts::FRAC_1_SQRT_2 + reach;
            let z_base = pose.translation.z;
            for row in row_lo..=row_hi {
                for col in col_lo..=col_hi {
                    let cell = row * OBS_W + col;
                    if upright {
                        let cx = x0 + (col as f32 + 0.5) * ps;
                        let cy = y0 + (row as f32 + 0.5) * ps;
                        let l = inv.transform_point(Vector::new(cx, cy, 0.0));
                        if l.x < lo.x - slack
                            || l.x > hi.x + slack
                            || l.y < lo.y - slack
                            || l.y > hi.y + slack
                        {
                            continue;
                        }
                    }
                    let mut best = out.height[cell];
                    let mut hit = false;
                    if upright {
                        // A vertical ray meets an upright part at its top surface over the
                        // ray's local (x, y): no ray cast needed.
                        for &(dx, dy) in &offsets {
                            let x = x0 + col as f32 * ps + dx;
                            let y = y0 + row as f32 * ps + dy;
                            let l = inv.transform_point(Vector::new(x, y, 0.0));
                            let top = match &prism {
                                Some((index, top)) => index.inside(l.x, l.y).then_some(*top),
                                None => part.upright_top(l.x, l.y),
                            };
                            if let Some(top) = top {
                                let z = (z_base + top).min(z_top);
                                if z > best {
                                    best = z;
                                    hit = true;
                                }
                            }
                        }
                        if hit {
                            out.height[cell] = best;
                            out.albedo[cell] = part.color;
                            out.owner[cell] = Some(item.key);
                        }
                        continue;
                    }
                    for &(dx, dy) in &offsets {
                        let x = x0 + col as f32 * ps + dx;
                        let y = y0 + row as f32 * ps + dy;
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
            let rgb = match (owner, self.background) {
                (Some(_), _) => shade(self.albedo[i]),
                (None, Background::Table) => TABLE_RENDERED,
                (None, Background::Empty) => [0, 0, 0],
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
    use crate::sim::{VisualPart, VisualShape};
    use rapier3d::math::Pose;
    use rapier3d::math::Rotation;

    #[test]
    fn empty_scene_is_bare_table() {
        let td = top_down(std::iter::empty(), 0.28);
        assert!(td.height.iter().all(|&h| h == 0.0));
        assert!(td.owner.iter().all(|o| o.is_none()));
        let obs = td.to_observation();
        assert!(obs.color.iter().all(|&c| c == TABLE_RENDERED[0]));
        let obs = top_down_with(
            std::iter::empty(),
            0.28,
            Background::Empty,
            RaySampling::Corner,
        )
        .to_observation();
        assert!(obs.color.iter().all(|&c| c == 0));
        assert!(obs.height.iter().all(|&h| h == 0.0));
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
