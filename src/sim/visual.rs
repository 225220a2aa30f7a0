//! What an object looks like (what the renderer sees of it): visual parts (cuboids, extruded outlines, dishes) in the
//! object's frame, each with one colour, and the ray cast that finds where a ray first enters them.
//!
//! Visual geometry may differ from the collision geometry (a kitting piece collides as its convex
//! hull but shows its true outline; a bowl collides as a compound but shows a smooth dish).

use rapier3d::math::{Pose, Vector};
use rapier3d::parry::query::{Ray, RayCast};
use rapier3d::parry::shape::Cuboid;

/// A closed polygon in the part's xy plane (metres), counter-clockwise or not.
pub type Outline = Vec<[f32; 2]>;

/// The solid a visual part occupies, in the part's own frame.
#[derive(Debug, Clone)]
pub enum VisualShape {
    /// A box centred at the part origin with these half extents.
    Cuboid { half: [f32; 3] },
    /// The region inside `outer` and outside every `holes` loop, extruded from `z0` to `z1`.
    Prism {
        outer: Outline,
        holes: Vec<Outline>,
        z0: f32,
        z1: f32,
    },
    /// A surface of revolution about the part's z axis seen from above: the top surface height
    /// at radius r is the piecewise-linear `profile` [(r, z), …] (r increasing); nothing beyond
    /// the last radius. Stands for shallow dishes (bowls), whose underside is never visible.
    Dish { profile: Vec<[f32; 2]> },
}

/// One coloured part of an object, placed in the object frame.
#[derive(Debug, Clone)]
pub struct VisualPart {
    pub local: Pose,
    pub shape: VisualShape,
    /// Albedo, RGB 0..255 (the renderer applies the shading).
    pub color: [u8; 3],
}

/// One object as the renderer needs it.
pub struct SceneItem<'a> {
    /// Caller's key, reported back in the renderer's owner map (`render::TopDown::owner`).
    pub key: usize,
    /// World pose of the object frame.
    pub pose: Pose,
    pub parts: &'a [VisualPart],
}

impl VisualPart {
    pub fn new(local: Pose, shape: VisualShape, color: [u8; 3]) -> Self {
        Self {
            local,
            shape,
            color,
        }
    }

    /// Axis-aligned bounds (mins, maxs) of the part in its own frame.
    pub fn local_bounds(&self) -> (Vector, Vector) {
        match &self.shape {
            VisualShape::Cuboid { half } => (-Vector::from(*half), Vector::from(*half)),
            VisualShape::Prism { outer, z0, z1, .. } => {
                let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
                for p in outer {
                    for k in 0..2 {
                        lo[k] = lo[k].min(p[k]);
                        hi[k] = hi[k].max(p[k]);
                    }
                }
                (
                    Vector::new(lo[0], lo[1], *z0),
                    Vector::new(hi[0], hi[1], *z1),
                )
            }
            VisualShape::Dish { profile } => {
                let r = profile.last().map_or(0.0, |p| p[0]);
                let (zl, zh) = profile
                    .iter()
                    .fold((f32::MAX, f32::MIN), |(l, h), p| (l.min(p[1]), h.max(p[1])));
                (Vector::new(-r, -r, zl.min(0.0)), Vector::new(r, r, zh))
            }
        }
    }

    /// Radius of a sphere around the part origin that contains the part.
    pub fn bounding_radius(&self) -> f32 {
        match &self.shape {
            VisualShape::Cuboid { half } => Vector::from(*half).length(),
            VisualShape::Prism { outer, z0, z1, .. } => {
                let r2 = outer
                    .iter()
                    .map(|p| p[0] * p[0] + p[1] * p[1])
                    .fold(0.0f32, f32::max);
                let z = z0.abs().max(z1.abs());
                (r2 + z * z).sqrt()
            }
            VisualShape::Dish { profile } => {
                let r = profile.last().map_or(0.0, |p| p[0]);
                let z = profile.iter().map(|p| p[1].abs()).fold(0.0f32, f32::max);
                (r * r + z * z).sqrt()
            }
        }
    }

    /// Distance along `ray` (expressed in the part frame, unit direction) to where it first
    /// enters the part, if within `max_toi`. A ray starting inside reports 0.
    pub fn cast_local_ray(&self, ray: &Ray, max_toi: f32) -> Option<f32> {
        match &self.shape {
            VisualShape::Cuboid { half } => {
                Cuboid::new(Vector::from(*half)).cast_local_ray(ray, max_toi, true)
            }
            VisualShape::Prism {
                outer,
                holes,
                z0,
                z1,
            } => prism_ray(outer, holes, *z0, *z1, ray, max_toi),
            VisualShape::Dish { profile } => dish_ray(profile, ray, max_toi),
        }
    }

    /// For a part whose z axis points straight up: the height (in the part frame) of its top
    /// surface above the local point (x, y), if it covers that point. This is where a vertical
    /// ray first meets it.
    pub fn upright_top(&self, x: f32, y: f32) -> Option<f32> {
        match &self.shape {
            VisualShape::Cuboid { half } => {
                (x.abs() <= half[0] && y.abs() <= half[1]).then_some(half[2])
            }
            VisualShape::Prism {
                outer,
                holes,
                z0,
                z1,
            } => inside_loops(outer, holes, x, y).then_some(z0.max(*z1)),
            VisualShape::Dish { profile } => {
                let r_max = profile.last()?[0];
                let r2 = x * x + y * y;
                if r2 > r_max * r_max {
                    return None;
                }
                dish_height(profile, r2.sqrt())
            }
        }
    }

    /// Like [`Self::cast_local_ray`] with the ray in the frame where the part's object sits at
    /// `object_pose`.
    pub fn cast_ray(&self, object_pose: &Pose, ray: &Ray, max_toi: f32) -> Option<f32> {
        let part_pose = *object_pose * self.local;
        self.cast_local_ray(&ray.inverse_transform_by(&part_pose), max_toi)
    }
}

/// Even-odd point-in-polygon over all loops (outer and holes), so holes cut out.
pub fn inside_loops(outer: &[[f32; 2]], holes: &[Outline], x: f32, y: f32) -> bool {
    let mut inside = crossings(outer, x, y);
    for h in holes {
        if crossings(h, x, y) {
            inside = !inside;
        }
    }
    inside
}

fn crossings(poly: &[[f32; 2]], x: f32, y: f32) -> bool {
    let mut inside = false;
    let n = poly.len();
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > y) != (b[1] > y) {
            let xc = a[0] + (y - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
            if x < xc {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

fn prism_ray(
    outer: &[[f32; 2]],
    holes: &[Outline],
    z0: f32,
    z1: f32,
    ray: &Ray,
    max_toi: f32,
) -> Option<f32> {
    let (o, d) = (ray.origin, ray.dir);
    if o.z >= z0 && o.z <= z1 && inside_loops(outer, holes, o.x, o.y) {
        return Some(0.0);
    }
    let mut best: Option<f32> = None;
    let mut consider = |t: f32| {
        if t >= 0.0 && t <= max_toi && best.is_none_or(|b| t < b) {
            best = Some(t);
        }
    };
    // Caps.
    if d.z.abs() > 1e-9 {
        for z in [z0, z1] {
            let t = (z - o.z) / d.z;
            let p = o + d * t;
            if inside_loops(outer, holes, p.x, p.y) {
                consider(t);
            }
        }
    }
    // Side walls.
    let dxy = [d.x, d.y];
    if dxy[0].abs() + dxy[1].abs() > 1e-9 {
        let mut walls = |poly: &[[f32; 2]]| {
            let n = poly.len();
            for i in 0..n {
                let a = poly[i];
                let b = poly[(i + 1) % n];
                let e = [b[0] - a[0], b[1] - a[1]];
                let den = dxy[0] * e[1] - dxy[1] * e[0];
                if den.abs() < 1e-12 {
                    continue;
                }
                let w = [a[0] - o.x, a[1] - o.y];
                let t = (w[0] * e[1] - w[1] * e[0]) / den;
                let s = (w[0] * dxy[1] - w[1] * dxy[0]) / den;
                if (0.0..=1.0).contains(&s) {
                    let z = o.z + d.z * t;
                    if z >= z0 && z <= z1 {
                        consider(t);
                    }
                }
            }
        };
        walls(outer);
        for h in holes {
            walls(h);
        }
    }
    best
}

fn dish_height(profile: &[[f32; 2]], r: f32) -> Option<f32> {
    let last = profile.last()?;
    if r > last[0] {
        return None;
    }
    if r <= profile[0][0] {
        return Some(profile[0][1]);
    }
    for w in profile.windows(2) {
        let (a, b) = (w[0], w[1]);
        if r <= b[0] {
            let f = if b[0] > a[0] {
                (r - a[0]) / (b[0] - a[0])
            } else {
                1.0
            };
            return Some(a[1] + f * (b[1] - a[1]));
        }
    }
    Some(last[1])
}

/// Dish as a height field over the part's xy plane; the ray is intersected by fixed-point
/// iteration, exact for rays along the part's −z and close for slightly tilted dishes.
fn dish_ray(profile: &[[f32; 2]], ray: &Ray, max_toi: f32) -> Option<f32> {
    let (o, d) = (ray.origin, ray.dir);
    if d.z > -1e-3 {
        return None;
    }
    let top = profile.iter().map(|p| p[1]).fold(f32::MIN, f32::max);
    let mut t = ((top - o.z) / d.z).max(0.0);
    let mut hit = None;
    for _ in 0..4 {
        let p = o + d * t;
        let h = dish_height(profile, (p.x * p.x + p.y * p.y).sqrt())?;
        t = ((h - o.z) / d.z).max(0.0);
        hit = Some(t);
    }
    hit.filter(|t| *t <= max_toi)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn down(x: f32, y: f32) -> Ray {
        Ray::new(Vector::new(x, y, 1.0), Vector::new(0.0, 0.0, -1.0))
    }

    #[test]
    fn prism_top_hit_respects_holes() {
        let sq = |r: f32| vec![[-r, -r], [r, -r], [r, r], [-r, r]];
        let part = VisualPart::new(
            Pose::IDENTITY,
            VisualShape::Prism {
                outer: sq(0.03),
                holes: vec![sq(0.01)],
                z0: 0.0,
                z1: 0.02,
            },
            [1, 2, 3],
        );
        let t = part.cast_local_ray(&down(0.02, 0.0), 10.0).unwrap();
        assert!((t - 0.98).abs() < 1e-6);
        assert!(part.cast_local_ray(&down(0.0, 0.0), 10.0).is_none());
        assert!(part.cast_local_ray(&down(0.04, 0.0), 10.0).is_none());
        assert_eq!(part.upright_top(0.02, 0.0), Some(0.02));
        assert_eq!(part.upright_top(0.0, 0.0), None);
        // A horizontal ray enters through the side wall.
        let side = Ray::new(Vector::new(-1.0, 0.02, 0.01), Vector::new(1.0, 0.0, 0.0));
        let t = part.cast_local_ray(&side, 10.0).unwrap();
        assert!((t - 0.97).abs() < 1e-5);
    }

    #[test]
    fn dish_profile_is_interpolated() {
        let part = VisualPart::new(
            Pose::IDENTITY,
            VisualShape::Dish {
                profile: vec![[0.0, 0.01], [0.04, 0.01], [0.05, 0.03]],
            },
            [0; 3],
        );
        let z = |x: f32| part.cast_local_ray(&down(x, 0.0), 10.0).map(|t| 1.0 - t);
        assert!((z(0.0).unwrap() - 0.01).abs() < 1e-6);
        assert!((z(0.045).unwrap() - 0.02).abs() < 1e-5);
        assert!(z(0.051).is_none());
        // The upright shortcut agrees with the ray cast.
        for x in [0.0f32, 0.02, 0.045, 0.0499, 0.051] {
            let a = part.upright_top(x, 0.0);
            match (a, z(x)) {
                (Some(a), Some(b)) => assert!((a - b).abs() < 1e-5, "x {x}: {a} vs {b}"),
                (None, None) => {}
                other => panic!("x {x}: {other:?}"),
            }
        }
    }
}
