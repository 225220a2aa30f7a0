//! Asset geometry (spec `tasks.md` §10): the collision shape, mass properties and visual parts of
//! every object kind, in the object's own (description) frame.

use super::kit_outlines::{kit_outline, KitOutline};
use crate::sim::{VisualPart, VisualShape};
use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::parry::mass_properties::MassProperties;
use rapier3d::parry::shape::SharedShape;

/// The original scales every computed inertia tensor by 3 (spec §1).
pub const INERTIA_SCALE: f32 = 3.0;

/// Thickness of the container's floor and walls (spec §10).
pub const CONTAINER_WALL: f64 = 0.002;

/// Bowl: offset of the dish centre from the bowl origin, in the bowl frame (spec §10).
pub const BOWL_CENTER: [f64; 2] = [-0.0254, 0.0088];
/// Bowl height.
pub const BOWL_HEIGHT: f64 = 0.035;
/// Bowl rim outer radius.
pub const BOWL_RADIUS: f64 = 0.058;

/// Kit pieces: thickness (spec §10, Appendix B) at the default mesh scale.
pub const KIT_THICKNESS: f64 = 0.02;
/// The original's kitting mesh scale; Appendix B outlines are given at this scale.
pub const KIT_DEFAULT_SCALE: [f64; 3] = [0.003, 0.003, 0.001];

/// What the simulator needs to build one object.
pub struct AssetGeometry {
    pub shape: SharedShape,
    /// Centre of mass in the object frame, `None` = the shape's own.
    pub center_of_mass: Option<Vector>,
    pub friction: f32,
    pub visuals: Vec<VisualPart>,
}

/// Mass properties of `shape` with total `mass`, inertia scaled by [`INERTIA_SCALE`], the centre
/// of mass moved to `com` if given (parallel-axis terms are ignored: the original, too, keeps the
/// shape's inertia about its own centre).
pub fn mass_properties(shape: &SharedShape, mass: f32, com: Option<Vector>) -> MassProperties {
    let unit = shape.mass_properties(1.0);
    let m0 = unit.mass().max(1e-12);
    let inertia = unit.principal_inertia() * (mass / m0) * INERTIA_SCALE;
    let mut mp = MassProperties::new(com.unwrap_or(unit.local_com), mass, inertia);
    mp.principal_inertia_local_frame = unit.principal_inertia_local_frame;
    mp
}

fn v3(a: [f64; 3]) -> Vector {
    Vector::new(a[0] as f32, a[1] as f32, a[2] as f32)
}

/// A solid cuboid of full extents `size`, centred on its origin.
pub fn cuboid(size: [f64; 3], color: [u8; 3], friction: f32) -> AssetGeometry {
    let half = v3(size) * 0.5;
    AssetGeometry {
        shape: SharedShape::cuboid(half.x, half.y, half.z),
        center_of_mass: None,
        friction,
        visuals: vec![VisualPart::new(
            Pose::IDENTITY,
            VisualShape::Cuboid { half: half.into() },
            color,
        )],
    }
}

/// The brown box: a floor `sx × sy × 0.002` centred `sz/2` below the origin and four walls
/// 0.002 thick and `sz` tall centred on the sides; origin at the box centre.
pub fn container(size: [f64; 3], color: [u8; 3]) -> AssetGeometry {
    let [sx, sy, sz] = size;
    let t = CONTAINER_WALL;
    let pieces: [([f64; 3], [f64; 3]); 5] = [
        ([sx, sy, t], [0.0, 0.0, -sz / 2.0]),
        ([sx, t, sz], [0.0, -sy / 2.0, 0.0]),
        ([sx, t, sz], [0.0, sy / 2.0, 0.0]),
        ([t, sy, sz], [-sx / 2.0, 0.0, 0.0]),
        ([t, sy, sz], [sx / 2.0, 0.0, 0.0]),
    ];
    let mut shapes = Vec::new();
    let mut visuals = Vec::new();
    for (s, p) in pieces {
        let half = v3(s) * 0.5;
        let local = Pose::from_translation(v3(p));
        shapes.push((local, SharedShape::cuboid(half.x, half.y, half.z)));
        visuals.push(VisualPart::new(
            local,
            VisualShape::Cuboid { half: half.into() },
            color,
        ));
    }
    AssetGeometry {
        shape: SharedShape::compound(shapes),
        center_of_mass: None,
        friction: 0.3,
        visuals,
    }
}

/// The top-surface profile (r, z) of a bowl (spec §10).
pub fn bowl_profile() -> Vec<[f32; 2]> {
    vec![
        [0.0, 0.007],
        [0.04, 0.009],
        [0.055, 0.035],
        [BOWL_RADIUS as f32, 0.035],
    ]
}

/// A bowl: a floor disc plus a ring of 16 sloped wall plates, all centred on the dish centre
/// [`BOWL_CENTER`] (the bowl origin is off-centre, as in the original).
pub fn bowl(color: [u8; 3]) -> AssetGeometry {
    let c = Vector::new(BOWL_CENTER[0] as f32, BOWL_CENTER[1] as f32, 0.0);
    let mut shapes = Vec::new();
    // Floor: cylinder (parry's axis is y) turned upright, z from 0 to 0.007.
    let upright = Rotation::from_rotation_x(std::f32::consts::FRAC_PI_2);
    shapes.push((
        Pose::from_parts(c + Vector::new(0.0, 0.0, 0.0035), upright),
        SharedShape::cylinder(0.0035, 0.045),
    ));
    // Wall plates from (r 0.04, z 0.009) to (r 0.056, z 0.035), 3 mm thick.
    let (r0, z0, r1, z1) = (0.040f32, 0.009f32, 0.056f32, 0.035f32);
    let len = ((r1 - r0).powi(2) + (z1 - z0).powi(2)).sqrt();
    let tilt = (z1 - z0).atan2(r1 - r0);
    let n = 16;
    let rm = 0.5 * (r0 + r1);
    let width = std::f32::consts::TAU * rm / n as f32 * 1.05;
    for i in 0..n {
        let a = std::f32::consts::TAU * i as f32 / n as f32;
        // Plate frame: x radial (along the slope after the tilt), y tangential, z thickness.
        let rot = Rotation::from_rotation_z(a) * Rotation::from_rotation_y(-tilt);
        let centre = c + Vector::new(rm * a.cos(), rm * a.sin(), 0.5 * (z0 + z1));
        shapes.push((
            Pose::from_parts(centre, rot),
            SharedShape::cuboid(len / 2.0, width / 2.0, 0.0015),
        ));
    }
    AssetGeometry {
        shape: SharedShape::compound(shapes),
        center_of_mass: Some(c + Vector::new(0.0, 0.0, 0.01)),
        friction: 1.0,
        visuals: vec![VisualPart::new(
            Pose::from_translation(c),
            VisualShape::Dish {
                profile: bowl_profile(),
            },
            color,
        )],
    }
}

/// Outline loops of kit shape `k` in metres at `scale` (relative to the original mesh scale).
fn kit_loops(k: &KitOutline, scale: [f64; 3]) -> (Vec<[f32; 2]>, Vec<Vec<[f32; 2]>>) {
    let (fx, fy) = (
        scale[0] / KIT_DEFAULT_SCALE[0],
        scale[1] / KIT_DEFAULT_SCALE[1],
    );
    let conv = |v: Vec<[f64; 2]>| -> Vec<[f32; 2]> {
        v.into_iter()
            .map(|p| [(p[0] * 1e-3 * fx) as f32, (p[1] * 1e-3 * fy) as f32])
            .collect()
    };
    let outer = conv(k.outer.vertices());
    let holes = k.hole.iter().map(|h| conv(h.vertices())).collect();
    (outer, holes)
}

/// A kitting piece (or, with `thickness` 0.002, a kit hole): the Appendix B outline extruded
/// from z = 0 to its thickness, origin and centre of mass at the centre of its bottom face;
/// collides as the convex hull of the outline (as the original), renders the true outline.
/// `scale` is the original's mesh scale ([`KIT_DEFAULT_SCALE`] gives the Appendix sizes and a
/// 0.02 m thickness). `None` if `shape` is not 0..20.
pub fn kit_shape(shape: usize, scale: [f64; 3], color: [u8; 3]) -> Option<AssetGeometry> {
    let k = kit_outline(shape)?;
    let (outer, holes) = kit_loops(k, scale);
    let h = (KIT_THICKNESS * scale[2] / KIT_DEFAULT_SCALE[2]) as f32;
    let pts: Vec<Vector> = outer
        .iter()
        .flat_map(|p| [Vector::new(p[0], p[1], 0.0), Vector::new(p[0], p[1], h)])
        .collect();
    let shape = SharedShape::convex_hull(&pts)?;
    Some(AssetGeometry {
        shape,
        center_of_mass: Some(Vector::ZERO),
        friction: 1.0,
        visuals: vec![VisualPart::new(
            Pose::IDENTITY,
            VisualShape::Prism {
                outer,
                holes,
                z0: 0.0,
                z1: h,
            },
            color,
        )],
    })
}

/// Stand plate colours (spec §9): light brown, brown, dark brown.
pub const STAND_COLORS: [[u8; 3]; 3] = [[234, 175, 143], [156, 117, 95], [78, 58, 47]];

/// Pyramid stand: three 0.05 × 0.05 × 0.005 plates side by side at local y = −0.05 (light brown),
/// 0 (brown), +0.05 (dark brown); origin at the middle plate's centre.
pub const PYRAMID_PLATE: [f64; 3] = [0.05, 0.05, 0.005];

/// Hanoi stand plates (0.12 × 0.12 × 0.01) and rod positions along the stand's local y.
pub const HANOI_PLATE: [f64; 3] = [0.12, 0.12, 0.01];
/// Local y of the three plates and rods of the hanoi stand.
pub const HANOI_ROD_Y: [f64; 3] = [-0.12, 0.0, 0.12];
/// Hanoi rod radius, length and centre height in the stand frame.
pub const HANOI_ROD: (f64, f64, f64) = (0.005, 0.05, 0.03);
/// Hanoi ring inner radius and thickness; outer radii by ring index.
pub const RING_INNER: f64 = 0.015;
pub const RING_THICKNESS: f64 = 0.01;
pub const RING_OUTER: [f64; 3] = [0.030, 0.035, 0.040];

/// Sides of the polygons that stand for circles (rods, rings).
const CIRCLE_SIDES: usize = 24;

fn circle(r: f64, n: usize) -> Vec<[f32; 2]> {
    (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            [(r * a.cos()) as f32, (r * a.sin()) as f32]
        })
        .collect()
}

/// Plates of the given size at the given local y positions, one colour each, as one static
/// compound (plus any extra pieces).
fn plates(
    size: [f64; 3],
    ys: &[f64],
    extra: Vec<(Pose, SharedShape, VisualPart)>,
) -> AssetGeometry {
    let half = v3(size) * 0.5;
    let mut shapes = Vec::new();
    let mut visuals = Vec::new();
    for (k, &y) in ys.iter().enumerate() {
        let local = Pose::from_translation(Vector::new(0.0, y as f32, 0.0));
        shapes.push((local, SharedShape::cuboid(half.x, half.y, half.z)));
        visuals.push(VisualPart::new(
            local,
            VisualShape::Cuboid { half: half.into() },
            STAND_COLORS[k % 3],
        ));
    }
    for (pose, shape, visual) in extra {
        shapes.push((pose, shape));
        visuals.push(visual);
    }
    AssetGeometry {
        shape: SharedShape::compound(shapes),
        center_of_mass: None,
        friction: 0.5,
        visuals,
    }
}

/// The pyramid stand of stack-block-pyramid-seq (static).
pub fn pyramid_stand() -> AssetGeometry {
    plates(PYRAMID_PLATE, &[-0.05, 0.0, 0.05], Vec::new())
}

/// The hanoi stand: three plates and three upright rods (cylinders) on them (static).
pub fn hanoi_stand() -> AssetGeometry {
    let (r, len, zc) = HANOI_ROD;
    let upright = Rotation::from_rotation_x(std::f32::consts::FRAC_PI_2);
    let rods = HANOI_ROD_Y
        .iter()
        .map(|&y| {
            let centre = Vector::new(0.0, y as f32, zc as f32);
            (
                Pose::from_parts(centre, upright),
                SharedShape::cylinder((len / 2.0) as f32, r as f32),
                VisualPart::new(
                    Pose::from_translation(centre),
                    VisualShape::Prism {
                        outer: circle(r, 12),
                        holes: vec![],
                        z0: -(len / 2.0) as f32,
                        z1: (len / 2.0) as f32,
                    },
                    STAND_COLORS[1],
                ),
            )
        })
        .collect();
    plates(HANOI_PLATE, &HANOI_ROD_Y, rods)
}

/// Hanoi ring `i` (outer radius [`RING_OUTER`]`[i]`): an annulus 1 cm thick centred on its
/// origin; collides as a ring of convex sectors, so it slides over a rod.
pub fn hanoi_ring(i: usize, color: [u8; 3]) -> AssetGeometry {
    let outer = RING_OUTER[i.min(RING_OUTER.len() - 1)];
    let h = (RING_THICKNESS / 2.0) as f32;
    let sectors = 16;
    let mut shapes = Vec::new();
    for k in 0..sectors {
        let a0 = std::f64::consts::TAU * k as f64 / sectors as f64;
        let a1 = std::f64::consts::TAU * (k + 1) as f64 / sectors as f64;
        let mut pts = Vec::new();
        for a in [a0, 0.5 * (a0 + a1), a1] {
            for r in [RING_INNER, outer] {
                for z in [-h, h] {
                    pts.push(Vector::new((r * a.cos()) as f32, (r * a.sin()) as f32, z));
                }
            }
        }
        if let Some(sh) = SharedShape::convex_hull(&pts) {
            shapes.push((Pose::IDENTITY, sh));
        }
    }
    AssetGeometry {
        shape: SharedShape::compound(shapes),
        center_of_mass: Some(Vector::ZERO),
        friction: 1.0,
        visuals: vec![VisualPart::new(
            Pose::IDENTITY,
            VisualShape::Prism {
                outer: circle(outer, CIRCLE_SIDES),
                holes: vec![circle(RING_INNER, CIRCLE_SIDES)],
                z0: -h,
                z1: h,
            },
            color,
        )],
    }
}

/// A zone outline: four bars of width `border` forming a square of outer side `size`, 1 mm
/// tall (z from 0 to 0.001); the shape is a thin slab for the sensor.
pub fn zone_square(size: f64, border: f64, color: [u8; 3]) -> AssetGeometry {
    let (s, b, h) = (size as f32, border as f32, 0.001f32);
    let bars = [
        ([s / 2.0, b / 2.0], [0.0, (s - b) / 2.0]),
        ([s / 2.0, b / 2.0], [0.0, -(s - b) / 2.0]),
        ([b / 2.0, s / 2.0 - b], [(s - b) / 2.0, 0.0]),
        ([b / 2.0, s / 2.0 - b], [-(s - b) / 2.0, 0.0]),
    ];
    flat_bars(&bars, s, h, color)
}

/// A flat marker of `h`-tall bars (half extents in x, y and centre of each), colliding as the
/// `side × side` slab it spans.
fn flat_bars(bars: &[([f32; 2], [f32; 2])], side: f32, h: f32, color: [u8; 3]) -> AssetGeometry {
    let visuals = bars
        .iter()
        .map(|(half, at)| {
            VisualPart::new(
                Pose::from_translation(Vector::new(at[0], at[1], h / 2.0)),
                VisualShape::Cuboid {
                    half: [half[0], half[1], h / 2.0],
                },
                color,
            )
        })
        .collect();
    AssetGeometry {
        shape: SharedShape::cuboid(side / 2.0, side / 2.0, h / 2.0),
        center_of_mass: None,
        friction: 0.0,
        visuals,
    }
}

/// Rope bead collider half extent (a 1 cm cube).
pub const BEAD_HALF: f64 = 0.005;

/// A rope bead: a 1 cm cube, rendered as its collider (the original draws a 1.5 cm sphere;
/// beads tumble, and a cube's visible top always lies over the collider, so a pick there
/// touches the bead).
pub fn rope_bead(color: [u8; 3]) -> AssetGeometry {
    cuboid([2.0 * BEAD_HALF; 3], color, 0.5)
}

/// The three-sided square of align-rope (side `side`, bars 1 cm wide, 1 mm tall): one bar along
/// local x at y = −(side/2 − 0.005), two along y at x = ±(side/2 − 0.005); the +y side is open.
pub fn rope_square(side: f64, color: [u8; 3]) -> AssetGeometry {
    let (l, w, h) = (side as f32, 0.01f32, 0.001f32);
    let off = l / 2.0 - 0.005;
    let bars = [
        ([l / 2.0, w / 2.0], [0.0, -off]),
        ([w / 2.0, l / 2.0], [off, 0.0]),
        ([w / 2.0, l / 2.0], [-off, 0.0]),
    ];
    flat_bars(&bars, l, h, color)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_inertia_is_scaled_like_the_original() {
        // Spec §1: a 4 cm block of 0.01 kg has diagonal inertia 8.0e-6 kg·m².
        let g = cuboid([0.04; 3], [0; 3], 1.0);
        let mp = mass_properties(&g.shape, 0.01, None);
        let i = mp.principal_inertia();
        assert!((i.x - 8.0e-6).abs() < 1e-7, "{i:?}");
        assert!((mp.mass() - 0.01).abs() < 1e-6);
    }

    #[test]
    fn kit_shapes_build_with_bottom_origin() {
        for s in 0..20 {
            let g = kit_shape(s, KIT_DEFAULT_SCALE, [1, 2, 3]).expect("shape builds");
            let aabb = g.shape.compute_local_aabb();
            assert!(aabb.mins.z.abs() < 1e-6 && (aabb.maxs.z - 0.02).abs() < 1e-6);
            assert!(aabb.maxs.x <= 0.0376 && aabb.mins.y >= -0.0304);
        }
        assert!(kit_shape(20, KIT_DEFAULT_SCALE, [0; 3]).is_none());
    }

    #[test]
    fn container_floor_sits_at_the_bottom() {
        let g = container([0.2, 0.1, 0.05], [0; 3]);
        let aabb = g.shape.compute_local_aabb();
        assert!((aabb.mins.z + 0.026).abs() < 1e-6);
        assert!((aabb.maxs.z - 0.025).abs() < 1e-6);
        assert_eq!(g.visuals.len(), 5);
    }
}
