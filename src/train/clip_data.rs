//! Image–text pairs for the tabletop CLIP: single objects rendered by our simulator (every
//! palette colour × block / bowl / kitting shape, and the brown box), cropped around the object,
//! each with paraphrased captions.

use crate::agent::Pose;
use crate::render::{world_to_pixel, OBS_H, OBS_W};
use crate::sim::World;
use crate::tasks::palette;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What a render shows (its class for retrieval).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Thing {
    Block { color: String },
    Bowl { color: String },
    Shape { color: String, shape: String },
    BrownBox,
}

impl Thing {
    /// Every class: colour × {block, bowl, each kitting shape}, and the brown box.
    pub fn all() -> Vec<Thing> {
        let pal = palette();
        let mut out = Vec::new();
        for c in pal.names() {
            out.push(Thing::Block { color: c.into() });
            out.push(Thing::Bowl { color: c.into() });
            for s in &pal.shapes {
                out.push(Thing::Shape {
                    color: c.into(),
                    shape: s.clone(),
                });
            }
        }
        out.push(Thing::BrownBox);
        out
    }

    /// The canonical caption (used for zero-shot retrieval).
    pub fn caption(&self) -> String {
        self.captions()[0].clone()
    }

    /// Paraphrases (training picks one at random).
    pub fn captions(&self) -> Vec<String> {
        match self {
            Thing::Block { color: c } => vec![
                format!("a {c} block"),
                format!("a {c} cube"),
                format!("the {c} block"),
                format!("a photo of a {c} block"),
                format!("pick up the {c} block"),
                format!("the {c} box"),
            ],
            Thing::Bowl { color: c } => vec![
                format!("a {c} bowl"),
                format!("the {c} bowl"),
                format!("a photo of a {c} bowl"),
                format!("put it in the {c} bowl"),
            ],
            Thing::Shape { color: c, shape: s } => vec![
                format!("a {c} {s}"),
                format!("the {c} {s}"),
                format!("a {s}"),
                format!("pack the {s} in the box"),
            ],
            Thing::BrownBox => vec![
                "the brown box".into(),
                "a brown container".into(),
                "a brown box".into(),
                "the box".into(),
            ],
        }
    }
}

/// One crop: RGB `[3, size, size]` in 0..1 (channel-major) and its class.
#[derive(Debug, Clone)]
pub struct Render {
    pub rgb: Vec<f32>,
    pub thing: Thing,
}

/// Renders `thing` alone on the table at a seeded random pose and crops a `size × size`
/// window around it (jittered by up to `size/8` pixels).
pub fn render(thing: &Thing, seed: u64, size: usize) -> Render {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pal = palette();
    let mut world = World::new();
    let (x, y) = (rng.random_range(0.35..0.65), rng.random_range(-0.35..0.35));
    let yaw = rng.random_range(0.0..std::f64::consts::TAU);
    let rgb = |c: &str| pal.rgb(c).unwrap_or([128, 128, 128]);
    match thing {
        Thing::Block { color } => {
            let s = rng.random_range(0.03..0.06);
            world.add_fixed_cuboid([s, s, 0.04], Pose::from_yaw([x, y, 0.02], yaw), rgb(color));
        }
        Thing::Bowl { color } => {
            world.add_fixed_bowl(Pose::from_yaw([x, y, 0.0], yaw), rgb(color));
        }
        Thing::Shape { color, shape } => {
            let i = pal.shape_index(shape).unwrap_or(0);
            world.add_kit_shape(
                i,
                [0.003, 0.003, 0.001],
                Pose::from_yaw([x, y, 0.0], yaw),
                rgb(color),
                true,
            );
        }
        Thing::BrownBox => {
            let (a, b) = (rng.random_range(0.08..0.16), rng.random_range(0.08..0.16));
            world.add_container(
                [a, b, 0.05],
                Pose::from_yaw([x, y, 0.025], yaw),
                pal.container,
            );
        }
    }
    let obs = world.observe();
    let centre = world_to_pixel(x, y);
    let j = (size / 8) as i64;
    let r0 = (centre.row as i64 - size as i64 / 2 + rng.random_range(-j..=j))
        .clamp(0, (OBS_H - size) as i64) as usize;
    let c0 = (centre.col as i64 - size as i64 / 2 + rng.random_range(-j..=j))
        .clamp(0, (OBS_W - size) as i64) as usize;
    let mut out = vec![0f32; 3 * size * size];
    for r in 0..size {
        for c in 0..size {
            let px = obs.rgb(r0 + r, c0 + c);
            for ch in 0..3 {
                out[(ch * size + r) * size + c] = px[ch] as f32 / 255.0;
            }
        }
    }
    Render {
        rgb: out,
        thing: thing.clone(),
    }
}
