//! Image–text pairs for the tabletop CLIP: single objects rendered by our simulator (every
//! palette colour × block / bowl / kitting shape, and the brown box), cropped around the object,
//! each with paraphrased captions; and two-object scenes (a block beside a bowl, two blocks)
//! with the tasks' instructions as captions, so the sentence feature must keep both colours.

use crate::render::WorldView;
use crate::sim::World;
use crate::tasks::palette;
use crate::vocab::Pose;
use crate::vocab::{world_to_pixel, OBS_H, OBS_W};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::{BTreeMap, HashSet};

/// What a render shows (its class for retrieval).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Thing {
    Block {
        color: String,
    },
    Bowl {
        color: String,
    },
    Shape {
        color: String,
        shape: String,
    },
    BrownBox,
    /// A `block`-coloured block beside a `bowl`-coloured bowl (put-block-in-bowl).
    BlockAndBowl {
        block: String,
        bowl: String,
    },
    /// Blocks of two colours, `a` < `b` (packing-boxes-pairs names them in either order).
    TwoBlocks {
        a: String,
        b: String,
    },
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

    /// The two-object scenes: every ordered pair of distinct colours for a block beside a bowl,
    /// every unordered pair for two blocks.
    pub fn scenes() -> Vec<Thing> {
        let pal = palette();
        let names: Vec<String> = pal.names().map(|c| c.to_string()).collect();
        let mut out = Vec::new();
        for a in &names {
            for b in &names {
                if a == b {
                    continue;
                }
                out.push(Thing::BlockAndBowl {
                    block: a.clone(),
                    bowl: b.clone(),
                });
                if a < b {
                    out.push(Thing::TwoBlocks {
                        a: a.clone(),
                        b: b.clone(),
                    });
                }
            }
        }
        out
    }

    /// Whether this is a two-object scene.
    pub fn is_scene(&self) -> bool {
        matches!(self, Thing::BlockAndBowl { .. } | Thing::TwoBlocks { .. })
    }

    /// What the thing is, colour aside (`block`, `bowl`, a shape name, `brown box`): batches
    /// group several colours of one kind so that colour, not only shape, tells pairs apart.
    /// A scene's kind keeps its first colour, so a group differs only in the second one: the
    /// words a sentence feature loses first.
    pub fn kind(&self) -> String {
        match self {
            Thing::Block { .. } => "block".into(),
            Thing::Bowl { .. } => "bowl".into(),
            Thing::Shape { shape, .. } => shape.clone(),
            Thing::BrownBox => "brown box".into(),
            Thing::BlockAndBowl { block, .. } => format!("{block} block and a bowl"),
            Thing::TwoBlocks { a, .. } => format!("{a} and another block"),
        }
    }

    /// The groups of hard negatives this thing is drawn in (see [`draw_batch`]): its
    /// [`Self::kind`], and for things that two words describe, a group where the other word
    /// varies. A scene is drawn both among scenes of its first colour (the second differs)
    /// and among those of its second (the first differs), so that neither slot of an
    /// instruction is the one its sentence feature may drop; a kitting shape both among its
    /// colours and among the shapes of its colour.
    pub fn groups(&self) -> Vec<String> {
        let mut out = vec![self.kind()];
        match self {
            Thing::BlockAndBowl { bowl, .. } => out.push(format!("a block and a {bowl} bowl")),
            Thing::TwoBlocks { b, .. } => out.push(format!("{b} and another block")),
            Thing::Shape { color, .. } => out.push(format!("a {color} shape")),
            _ => {}
        }
        out
    }

    /// The canonical caption (used for zero-shot retrieval).
    pub fn caption(&self) -> String {
        self.captions()[0].clone()
    }

    /// Paraphrases (training picks one at random). Every one names the colour, so two things
    /// of one kind in a batch are never both described by one caption.
    pub fn captions(&self) -> Vec<String> {
        match self {
            Thing::Block { color: c } => vec![
                format!("a {c} block"),
                format!("a {c} cube"),
                format!("the {c} block"),
                format!("a photo of a {c} block"),
                format!("pick up the {c} block"),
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
                format!("a {c} {s} shape"),
                format!("pack the {c} {s} in the box"),
            ],
            Thing::BrownBox => vec![
                "the brown box".into(),
                "a brown container".into(),
                "a brown box".into(),
                "the box".into(),
            ],
            Thing::BlockAndBowl { block: a, bowl: b } => vec![
                format!("put the {a} blocks in a {b} bowl"),
                format!("put the {a} block in the {b} bowl"),
                format!("place the {a} blocks in a {b} bowl"),
                format!("a {a} block and a {b} bowl"),
            ],
            Thing::TwoBlocks { a, b } => vec![
                format!("pack all the {a} and {b} blocks into the brown box"),
                format!("pack all the {b} and {a} blocks into the brown box"),
                format!("a {a} block and a {b} block"),
                format!("the {b} and {a} blocks"),
            ],
        }
    }
}

/// Renders grouped by [`Thing::groups`] (groups in name order; a render is in each of its
/// things' groups).
pub fn group_by_kind(renders: &[Render]) -> Vec<Vec<&Render>> {
    let mut by_kind: BTreeMap<String, Vec<&Render>> = BTreeMap::new();
    for r in renders {
        for g in r.thing.groups() {
            by_kind.entry(g).or_default().push(r);
        }
    }
    by_kind.into_values().collect()
}

/// Up to `size` renders of distinct classes: a random kind, then up to `per_kind` of its
/// renders (distinct colours), again until the batch is full. Grouping makes colour, not only
/// shape, tell the pairs of a batch apart: drawn independently, a from-scratch tower learns
/// shapes and barely colours (18 % colour × object retrieval after 1250 steps, 64 % with 4 per
/// kind after 300).
pub fn draw_batch<'a>(
    by_kind: &[Vec<&'a Render>],
    size: usize,
    per_kind: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<&'a Render> {
    let mut seen = HashSet::new();
    let mut batch = Vec::with_capacity(size);
    let mut tries = 0;
    let kinds: Vec<&Vec<&Render>> = by_kind.iter().filter(|k| !k.is_empty()).collect();
    while batch.len() < size && tries < 100 * size.max(1) && !kinds.is_empty() {
        let kind = kinds[rng.random_range(0..kinds.len())];
        for _ in 0..per_kind.max(1) {
            tries += 1;
            let r = kind[rng.random_range(0..kind.len())];
            if batch.len() < size && seen.insert(&r.thing) {
                batch.push(r);
            }
        }
    }
    batch
}

/// One crop: RGB `[3, size, size]` in 0..1 (channel-major) and its class.
#[derive(Debug, Clone)]
pub struct Render {
    pub rgb: Vec<f32>,
    pub thing: Thing,
}

/// Renders `thing` on the empty table at a seeded random pose and crops a window of
/// `size × size` cells around it (jittered by up to `size/8` cells). A cell is `stride × stride`
/// observation pixels with their colour averaged, as the model's input grid sees it
/// (`ModelConfig::obs_stride`). A scene's two objects stand 8–11 cm apart in a random direction,
/// the window centred between them.
pub fn render(thing: &Thing, seed: u64, size: usize, stride: usize) -> Render {
    let stride = stride.max(1);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pal = palette();
    let mut world = World::new();
    let (x, y) = (rng.random_range(0.35..0.65), rng.random_range(-0.35..0.35));
    let rgb = |c: &str| pal.rgb(c).unwrap_or([128, 128, 128]);
    let block = |world: &mut World, rng: &mut ChaCha8Rng, at: (f64, f64), color: &str| {
        let s = rng.random_range(0.03..0.06);
        let yaw = rng.random_range(0.0..std::f64::consts::TAU);
        world.add_fixed_cuboid(
            [s, s, 0.04],
            Pose::from_yaw([at.0, at.1, 0.02], yaw),
            rgb(color),
        );
    };
    let bowl = |world: &mut World, rng: &mut ChaCha8Rng, at: (f64, f64), color: &str| {
        let yaw = rng.random_range(0.0..std::f64::consts::TAU);
        world.add_fixed_bowl(Pose::from_yaw([at.0, at.1, 0.0], yaw), rgb(color));
    };
    // The two places of a scene, on either side of (x, y).
    let apart = |rng: &mut ChaCha8Rng| {
        let d = rng.random_range(0.08..0.11) / 2.0;
        let a = rng.random_range(0.0..std::f64::consts::TAU);
        let (dx, dy) = (d * a.cos(), d * a.sin());
        ((x + dx, y + dy), (x - dx, y - dy))
    };
    match thing {
        Thing::Block { color } => block(&mut world, &mut rng, (x, y), color),
        Thing::Bowl { color } => bowl(&mut world, &mut rng, (x, y), color),
        Thing::Shape { color, shape } => {
            let yaw = rng.random_range(0.0..std::f64::consts::TAU);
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
            let yaw = rng.random_range(0.0..std::f64::consts::TAU);
            let (a, b) = (rng.random_range(0.08..0.16), rng.random_range(0.08..0.16));
            world.add_container(
                [a, b, 0.05],
                Pose::from_yaw([x, y, 0.025], yaw),
                pal.container,
            );
        }
        Thing::BlockAndBowl {
            block: c1,
            bowl: c2,
        } => {
            let (p, q) = apart(&mut rng);
            block(&mut world, &mut rng, p, c1);
            bowl(&mut world, &mut rng, q, c2);
        }
        Thing::TwoBlocks { a, b } => {
            let (p, q) = apart(&mut rng);
            block(&mut world, &mut rng, p, a);
            block(&mut world, &mut rng, q, b);
        }
    }
    let obs = world.observe();
    let centre = world_to_pixel(x, y);
    let span = size * stride;
    let j = (span / 8) as i64;
    let r0 = (centre.row as i64 - span as i64 / 2 + rng.random_range(-j..=j))
        .clamp(0, (OBS_H - span) as i64) as usize;
    let c0 = (centre.col as i64 - span as i64 / 2 + rng.random_range(-j..=j))
        .clamp(0, (OBS_W - span) as i64) as usize;
    let mut out = vec![0f32; 3 * size * size];
    let inv = 1.0 / (255.0 * (stride * stride) as f32);
    for r in 0..size {
        for c in 0..size {
            for dr in 0..stride {
                for dc in 0..stride {
                    let px = obs.rgb(r0 + r * stride + dr, c0 + c * stride + dc);
                    for ch in 0..3 {
                        out[(ch * size + r) * size + c] += px[ch] as f32 * inv;
                    }
                }
            }
        }
    }
    Render {
        rgb: out,
        thing: thing.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_caption_names_the_colour() {
        for t in Thing::all().into_iter().chain(Thing::scenes()) {
            let colours: Vec<&String> = match &t {
                Thing::Block { color } | Thing::Bowl { color } | Thing::Shape { color, .. } => {
                    vec![color]
                }
                Thing::BlockAndBowl { block, bowl } => vec![block, bowl],
                Thing::TwoBlocks { a, b } => vec![a, b],
                Thing::BrownBox => vec![],
            };
            for c in t.captions() {
                for colour in &colours {
                    assert!(c.contains(colour.as_str()), "{c:?} of {t:?}");
                }
            }
        }
    }

    #[test]
    fn a_scene_shows_both_colours_and_a_group_shares_the_first() {
        let pal = palette();
        let t = Thing::BlockAndBowl {
            block: "red".into(),
            bowl: "green".into(),
        };
        for stride in [1, 2] {
            let r = render(&t, 7, 64, stride);
            let n = 64 * 64;
            let near = |rgb: [u8; 3]| {
                (0..n)
                    .filter(|&i| {
                        (0..3).all(|ch| (r.rgb[ch * n + i] * 255.0 - rgb[ch] as f32).abs() < 40.0)
                    })
                    .count()
            };
            let (red, green) = (pal.rgb("red").unwrap(), pal.rgb("green").unwrap());
            assert!(
                near(red) > 10 && near(green) > 10,
                "stride {stride}: red {} green {} cells",
                near(red),
                near(green)
            );
        }
        let scenes = Thing::scenes();
        let k = pal.names().count();
        assert_eq!(scenes.len(), k * (k - 1) + k * (k - 1) / 2);
        assert!(scenes.iter().all(Thing::is_scene));
        assert_eq!(
            t.kind(),
            Thing::BlockAndBowl {
                block: "red".into(),
                bowl: "blue".into()
            }
            .kind()
        );
    }

    /// Each slot of a two-colour scene is the varying one in some group: the pick colour as
    /// well as the bowl colour (and the first block colour as well as the second).
    #[test]
    fn a_scene_is_drawn_against_scenes_differing_in_either_colour() {
        let renders: Vec<Render> = Thing::scenes()
            .into_iter()
            .map(|t| Render {
                rgb: vec![],
                thing: t,
            })
            .collect();
        let groups = group_by_kind(&renders);
        let varies = |g: &Vec<&Render>, slot: fn(&Thing) -> Option<String>| {
            let v: HashSet<Option<String>> = g.iter().map(|r| slot(&r.thing)).collect();
            v.len() > 1
        };
        let block = |t: &Thing| match t {
            Thing::BlockAndBowl { block, .. } => Some(block.clone()),
            _ => None,
        };
        let bowl = |t: &Thing| match t {
            Thing::BlockAndBowl { bowl, .. } => Some(bowl.clone()),
            _ => None,
        };
        let bowl_groups: Vec<_> = groups
            .iter()
            .filter(|g| {
                g.iter()
                    .all(|r| matches!(r.thing, Thing::BlockAndBowl { .. }))
            })
            .collect();
        assert!(bowl_groups
            .iter()
            .any(|g| varies(g, block) && !varies(g, bowl)));
        assert!(bowl_groups
            .iter()
            .any(|g| varies(g, bowl) && !varies(g, block)));
    }

    #[test]
    fn batches_hold_distinct_classes_grouped_by_kind() {
        let renders: Vec<Render> = Thing::all()
            .into_iter()
            .enumerate()
            .map(|(i, t)| Render {
                rgb: vec![i as f32],
                thing: t,
            })
            .collect();
        let groups = group_by_kind(&renders);
        assert!(groups.iter().all(|g| {
            g[0].thing
                .groups()
                .iter()
                .any(|k| g.iter().all(|r| r.thing.groups().contains(k)))
        }));
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for per_kind in [1, 4] {
            let b = draw_batch(&groups, 32, per_kind, &mut rng);
            assert_eq!(b.len(), 32);
            let distinct: HashSet<&Thing> = b.iter().map(|r| &r.thing).collect();
            assert_eq!(distinct.len(), 32, "no class twice (no false negatives)");
            let kinds: HashSet<String> = b.iter().map(|r| r.thing.kind()).collect();
            if per_kind == 4 {
                assert!(
                    kinds.len() <= 16,
                    "{} kinds in a grouped batch",
                    kinds.len()
                );
            }
        }
        // Fewer classes than asked: all of them, no endless loop.
        let few = group_by_kind(&renders[..3]);
        assert_eq!(draw_batch(&few, 32, 4, &mut rng).len(), 3);
    }
}
