//! The scene as world-space triangles for the camera renders: every visual part of every
//! object (cuboids; prisms as side walls and masked caps; dishes as a revolved profile with an
//! outer skirt) and the table, each in the colour the top-down renderer gives it (the shaded
//! albedo; the table at [`TABLE_RENDERED`]).

use super::outline_index::OutlineIndex;
use super::topdown::{shade, TABLE_RENDERED};
use crate::sim::{SceneItem, VisualPart, VisualShape};
use crate::vocab::BOUNDS;
use rapier3d::math::{Pose, Vector};

/// Height of the drawn table top: a tenth of a millimetre above z = 0, so a camera point of
/// the table never falls below the heightmap's lower bound (z ≥ 0) by rounding.
pub const TABLE_TOP_Z: f32 = 1e-4;

/// Segments of the circles a dish is revolved over.
const DISH_SEGMENTS: usize = 48;

/// One triangle: world corners, the part-frame (x, y) of each corner (for masks), its colour
/// and the mask (an index into [`SceneMesh::masks`]) its points must pass.
#[derive(Debug, Clone)]
pub struct MeshTriangle {
    pub world: [[f32; 3]; 3],
    pub local: [[f32; 2]; 3],
    pub color: [u8; 3],
    pub mask: Option<usize>,
}

/// Every triangle of one scene.
#[derive(Debug, Clone, Default)]
pub struct SceneMesh {
    pub triangles: Vec<MeshTriangle>,
    /// The outlines prism caps are cut by.
    pub masks: Vec<OutlineIndex>,
}

impl SceneMesh {
    /// The table (the observation bounds at [`TABLE_TOP_Z`]) and every part of `items`.
    pub fn of<'a>(items: impl IntoIterator<Item = SceneItem<'a>>) -> Self {
        let mut mesh = Self::default();
        let (x0, x1) = (BOUNDS[0][0] as f32, BOUNDS[0][1] as f32);
        let (y0, y1) = (BOUNDS[1][0] as f32, BOUNDS[1][1] as f32);
        let z = TABLE_TOP_Z;
        let corner = [[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]];
        mesh.quad(corner, [[0.0; 2]; 4], TABLE_RENDERED, None);
        for item in items {
            for part in item.parts {
                mesh.part(&(item.pose * part.local), part);
            }
        }
        mesh
    }

    fn push(
        &mut self,
        world: [[f32; 3]; 3],
        local: [[f32; 2]; 3],
        color: [u8; 3],
        mask: Option<usize>,
    ) {
        self.triangles.push(MeshTriangle {
            world,
            local,
            color,
            mask,
        });
    }

    fn quad(&mut self, w: [[f32; 3]; 4], l: [[f32; 2]; 4], color: [u8; 3], mask: Option<usize>) {
        self.push([w[0], w[1], w[2]], [l[0], l[1], l[2]], color, mask);
        self.push([w[0], w[2], w[3]], [l[0], l[2], l[3]], color, mask);
    }

    fn part(&mut self, pose: &Pose, part: &VisualPart) {
        let color = shade(part.color);
        let to_world = |p: [f32; 3]| -> [f32; 3] {
            pose.transform_point(Vector::new(p[0], p[1], p[2])).into()
        };
        match &part.shape {
            VisualShape::Cuboid { half } => {
                let [hx, hy, hz] = *half;
                let c = |i: usize| {
                    to_world([
                        if i & 1 == 0 { -hx } else { hx },
                        if i & 2 == 0 { -hy } else { hy },
                        if i & 4 == 0 { -hz } else { hz },
                    ])
                };
                let faces = [
                    [0, 1, 3, 2],
                    [4, 5, 7, 6],
                    [0, 1, 5, 4],
                    [2, 3, 7, 6],
                    [0, 2, 6, 4],
                    [1, 3, 7, 5],
                ];
                for f in faces {
                    self.quad(f.map(c), [[0.0; 2]; 4], color, None);
                }
            }
            VisualShape::Prism {
                outer,
                holes,
                z0,
                z1,
            } => {
                for lp in std::iter::once(outer).chain(holes) {
                    for i in 0..lp.len() {
                        let (a, b) = (lp[i], lp[(i + 1) % lp.len()]);
                        let w = [
                            to_world([a[0], a[1], *z0]),
                            to_world([b[0], b[1], *z0]),
                            to_world([b[0], b[1], *z1]),
                            to_world([a[0], a[1], *z1]),
                        ];
                        self.quad(w, [[0.0; 2]; 4], color, None);
                    }
                }
                // Caps: the rectangle around the outline, cut by it.
                let (lo, hi) = part.local_bounds();
                let mask = self.masks.len();
                self.masks.push(OutlineIndex::new(outer, holes));
                let l = [[lo.x, lo.y], [hi.x, lo.y], [hi.x, hi.y], [lo.x, hi.y]];
                for z in [*z0, *z1] {
                    let w = l.map(|p| to_world([p[0], p[1], z]));
                    self.quad(w, l, color, Some(mask));
                }
            }
            VisualShape::Dish { profile } => {
                let Some(&[r_max, _]) = profile.last() else {
                    return;
                };
                let ring = |r: f32, z: f32, k: usize| {
                    let a =
                        std::f32::consts::TAU * (k % DISH_SEGMENTS) as f32 / DISH_SEGMENTS as f32;
                    to_world([r * a.cos(), r * a.sin(), z])
                };
                let z_floor = profile.iter().map(|p| p[1]).fold(f32::MAX, f32::min);
                let mut rings: Vec<[f32; 2]> = Vec::with_capacity(profile.len() + 2);
                if profile[0][0] > 0.0 {
                    // Within the first radius the dish is flat at the first height.
                    rings.push([0.0, profile[0][1]]);
                }
                rings.extend_from_slice(profile);
                // The outer skirt, from the rim down to the table (or the dish's lowest point).
                rings.push([r_max, z_floor.min(0.0)]);
                for pair in rings.windows(2) {
                    let ([ra, za], [rb, zb]) = (pair[0], pair[1]);
                    for k in 0..DISH_SEGMENTS {
                        let w = [
                            ring(ra, za, k),
                            ring(rb, zb, k),
                            ring(rb, zb, k + 1),
                            ring(ra, za, k + 1),
                        ];
                        self.quad(w, [[0.0; 2]; 4], color, None);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn item(parts: &[VisualPart]) -> SceneItem<'_> {
        SceneItem {
            key: 0,
            pose: Pose::from_translation(Vector::new(0.5, 0.0, 0.02)),
            parts,
        }
    }

    #[test]
    fn every_shape_becomes_closed_triangles_in_its_shaded_colour() {
        let bare = SceneMesh::of(std::iter::empty());
        assert_eq!(bare.triangles.len(), 2, "the table");
        assert!(bare.triangles.iter().all(|t| t.color == TABLE_RENDERED));
        assert!(bare
            .triangles
            .iter()
            .flat_map(|t| t.world)
            .all(|p| p[2] == TABLE_TOP_Z));

        let red = [255, 87, 89];
        let square = |r: f32| vec![[-r, -r], [r, -r], [r, r], [-r, r]];
        let parts = [
            VisualPart::new(
                Pose::IDENTITY,
                VisualShape::Cuboid {
                    half: [0.02, 0.01, 0.02],
                },
                red,
            ),
            VisualPart::new(
                Pose::IDENTITY,
                VisualShape::Prism {
                    outer: square(0.03),
                    holes: vec![square(0.01)],
                    z0: 0.0,
                    z1: 0.01,
                },
                red,
            ),
            VisualPart::new(
                Pose::IDENTITY,
                VisualShape::Dish {
                    profile: vec![[0.0, 0.007], [0.04, 0.009], [0.055, 0.035]],
                },
                red,
            ),
        ];
        let mesh = SceneMesh::of([item(&parts)]);
        // Table 2, cuboid 12, prism walls 2·(4 + 4) + caps 4, dish 3 bands + skirt × 48 × 2.
        assert_eq!(mesh.triangles.len(), 2 + 12 + 20 + 3 * DISH_SEGMENTS * 2);
        assert_eq!(mesh.masks.len(), 1);
        let objects = &mesh.triangles[2..];
        assert!(objects.iter().all(|t| t.color == shade(red)));
        assert_eq!(objects.iter().filter(|t| t.mask == Some(0)).count(), 4);
        // The cuboid's top face sits at the pose's height + its half extent.
        let top = objects[..12]
            .iter()
            .flat_map(|t| t.world)
            .map(|p| p[2])
            .fold(f32::MIN, f32::max);
        assert!((top - 0.04).abs() < 1e-6, "{top}");
        // The prism's caps are cut by its outline: inside the ring, not in its hole.
        assert!(mesh.masks[0].inside(0.02, 0.0) && !mesh.masks[0].inside(0.0, 0.0));
        // The dish's skirt reaches the table.
        let low = objects[32..]
            .iter()
            .flat_map(|t| t.world)
            .map(|p| p[2])
            .fold(f32::MAX, f32::min);
        assert!((low - 0.02).abs() < 1e-6, "{low}");
    }
}
