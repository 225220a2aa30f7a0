//! separating-piles (spec `tasks.md` §11.9, notes in `docs/tasks-piles.md`): push a pile of
//! small blocks into the named one of two coloured squares with the spatula.

use super::{requested_colour, rgb, Scene, SceneBuilder, SceneContext};
use crate::sim::World;
use crate::tasks::config::VariantConfig;
use crate::tasks::goal::{Goal, GoalObject, Metric};
use crate::tasks::{fill_template, random_pose, zone_points, Slots, Split, TaskError};
use crate::vocab::Pose;
use rand::seq::index::sample;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

/// `[scene]` of a separating-piles variant.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Reward zone side (and the footprint of its random pose).
    pub zone_size: f64,
    /// Side and border of the drawn outline (smaller than the reward zone, as in the original).
    pub outline_size: f64,
    pub outline_border: f64,
    /// Least distance between the two zone centres.
    pub zone_gap: f64,
    pub blocks: usize,
    pub block_size: f64,
    pub block_mass: f64,
    pub block_friction: f32,
    /// The pile's region: x in [min, max), y in [min, max).
    pub pile_x: [f64; 2],
    pub pile_y: [f64; 2],
    /// Spawn height of the pile blocks' centres.
    pub pile_z: f64,
}

/// Draws of the second zone before the scene is rebuilt.
const ZONE_TRIES: usize = 100;
/// Draws per pile block before the scene is rebuilt (blocks may not start inside each other).
const BLOCK_TRIES: usize = 50;

pub struct SeparatingPiles {
    p: Params,
}

impl SeparatingPiles {
    pub fn new(v: &VariantConfig, p: Params) -> Result<Self, TaskError> {
        for split in [Split::Train, Split::Val, Split::Test] {
            if v.colors.get(split).len() < 3 {
                return Err(TaskError::Config {
                    file: v.file.clone(),
                    message: format!("colors.{split} needs at least 3 colours"),
                });
            }
        }
        Ok(Self { p })
    }
}

impl SceneBuilder for SeparatingPiles {
    fn build(
        &self,
        world: &mut World,
        rng: &mut ChaCha8Rng,
        ctx: &SceneContext,
    ) -> Result<Scene, String> {
        let p = &self.p;
        let list = ctx.variant.colors.get(ctx.split);
        let mut c: Vec<String> = sample(rng, list.len(), 3)
            .iter()
            .map(|i| list[i].clone())
            .collect();
        let footprint = [p.zone_size, p.zone_size, 0.0];
        let z1 = random_pose(world, footprint, rng).ok_or("no room for the first square")?;
        let mut z2 = None;
        for _ in 0..ZONE_TRIES {
            let z = random_pose(world, footprint, rng).ok_or("no room for the second square")?;
            let d = (z.position[0] - z1.position[0]).hypot(z.position[1] - z1.position[1]);
            if d >= p.zone_gap {
                z2 = Some(z);
                break;
            }
        }
        let z2 = z2.ok_or("the two squares would not part")?;
        let mut target = rng.random_range(0..2usize);

        // Requests: the block colour, and which square (by colour).
        let mut warnings = Vec::new();
        if let Some(w) = ctx.request.get("block_color") {
            if let Some(col) = requested_colour(w, list, ctx.split, &mut warnings) {
                if let Some(j) = c.iter().position(|x| *x == col) {
                    c.swap(2, j);
                } else {
                    c[2] = col;
                }
            }
        }
        if let Some(w) = ctx.request.get("square_color") {
            if let Some(col) = requested_colour(w, list, ctx.split, &mut warnings) {
                match c.iter().position(|x| *x == col) {
                    Some(2) => warnings.push(format!(
                        "the blocks are {col}, too; the {col} square still takes them"
                    )),
                    Some(j) => target = j,
                    None => c[target] = col,
                }
                if c[2] == c[target] {
                    // Both asked the same colour: keep it for the square, the other square
                    // and the blocks stay distinct.
                    c.swap(2, 1 - target);
                    c[2] = c[target].clone();
                }
            }
        }
        let zones = [z1, z2];
        for (k, z) in zones.iter().enumerate() {
            world.add_zone_marker(p.outline_size, p.outline_border, *z, rgb(&c[k]));
        }

        let size = [p.block_size; 3];
        let mut placed: Vec<[f64; 2]> = Vec::new();
        let mut objects = Vec::new();
        let min_gap = p.block_size * 1.5;
        for _ in 0..p.blocks {
            let mut at = None;
            for _ in 0..BLOCK_TRIES {
                let x = rng.random_range(p.pile_x[0]..p.pile_x[1]);
                let y = rng.random_range(p.pile_y[0]..p.pile_y[1]);
                if placed.iter().all(|q| (q[0] - x).hypot(q[1] - y) >= min_gap) {
                    at = Some([x, y]);
                    break;
                }
            }
            let [x, y] = at.ok_or("no room in the pile")?;
            placed.push([x, y]);
            let yaw = rng.random::<f64>() * std::f64::consts::TAU;
            let id = world.add_block_with_friction(
                size,
                Pose::from_yaw([x, y, p.pile_z], yaw),
                rgb(&c[2]),
                p.block_mass,
                p.block_friction,
            );
            objects.push(GoalObject {
                id,
                symmetry: 0.0,
                points: zone_points(size),
            });
        }
        let zone = zones[target];
        let slots: Slots = [
            ("block_color".to_string(), c[2].clone()),
            ("square_color".to_string(), c[target].clone()),
        ]
        .into();
        let instruction =
            fill_template(&ctx.variant.template, &slots).map_err(|e| e.to_string())?;
        let n = objects.len();
        let goal = Goal {
            objects,
            matches: vec![vec![true]; n],
            targets: vec![zone],
            replace: true,
            rotations: false,
            metric: Metric::Zone {
                zone,
                size: [p.zone_size, p.zone_size, 0.0],
                zmax: crate::sim::TASK_Z_MAX as f64,
            },
            weight: 1.0,
            instruction,
            slots: Slots::new(),
        };
        Ok(Scene {
            goals: vec![goal],
            slots,
            goal_objects: n,
            warnings,
        })
    }
}
