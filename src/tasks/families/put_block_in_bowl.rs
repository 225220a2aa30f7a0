//! put-block-in-bowl (spec `tasks.md` §11.1): blocks of colour A into bowls of colour B.

use super::{requested_colour, rgb, Scene, SceneBuilder, SceneContext};
use crate::sim::World;
use crate::tasks::goal::{Goal, GoalObject, Metric, DEFAULT_ROT_EPS};
use crate::tasks::{palette, random_pose, Slots};
use rand::seq::index::sample;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

/// `[scene]` of a put-block-in-bowl variant.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Inclusive range of the number of goal bowls; goal blocks ~ U{1..bowls}.
    pub bowls: [usize; 2],
    pub distractors: usize,
    pub block_size: f64,
    pub block_mass: f64,
    pub bowl_footprint: [f64; 3],
    pub pos_eps: f64,
}

pub struct PutBlockInBowl {
    p: Params,
}

impl PutBlockInBowl {
    pub fn new(p: Params) -> Self {
        Self { p }
    }
}

/// Tries for a free pose before a distractor is given up.
const DISTRACTOR_TRIES: usize = 20;

impl SceneBuilder for PutBlockInBowl {
    fn build(
        &self,
        world: &mut World,
        rng: &mut ChaCha8Rng,
        ctx: &SceneContext,
    ) -> Result<Scene, String> {
        let p = &self.p;
        let n_bowls = rng.random_range(p.bowls[0].max(1)..=p.bowls[1].max(1));
        let n_blocks = rng.random_range(1..=n_bowls);
        let list = ctx.variant.colors.get(ctx.split);
        let pair = sample(rng, list.len(), 2);
        let (mut block_c, mut bowl_c) = (list[pair.index(0)].clone(), list[pair.index(1)].clone());
        let mut warnings = Vec::new();
        if let Some(w) = ctx.request.get("pick_color") {
            if let Some(c) = requested_colour(w, list, ctx.split, &mut warnings) {
                block_c = c;
            }
        }
        if let Some(w) = ctx.request.get("bowl_color") {
            if let Some(c) = requested_colour(w, list, ctx.split, &mut warnings) {
                bowl_c = c;
            }
        }
        // Keep the two goal colours distinct unless both were asked for.
        if block_c == bowl_c {
            if ctx.request.contains_key("pick_color") && ctx.request.contains_key("bowl_color") {
                warnings.push(format!(
                    "blocks and bowls are both {block_c}; the scene can still be solved"
                ));
            } else if ctx.request.contains_key("pick_color") {
                bowl_c = list
                    .iter()
                    .find(|c| **c != block_c)
                    .cloned()
                    .unwrap_or(bowl_c);
            } else {
                block_c = list
                    .iter()
                    .find(|c| **c != bowl_c)
                    .cloned()
                    .unwrap_or(block_c);
            }
        }

        let mut targets = Vec::new();
        for _ in 0..n_bowls {
            let pose =
                random_pose(world, p.bowl_footprint, rng).ok_or("no room for a goal bowl")?;
            world.add_fixed_bowl(pose, rgb(&bowl_c));
            targets.push(pose);
        }
        let cube = [p.block_size; 3];
        let mut objects = Vec::new();
        for _ in 0..n_blocks {
            let pose = random_pose(world, cube, rng).ok_or("no room for a goal block")?;
            let id = world.add_block(cube, pose, rgb(&block_c), p.block_mass);
            objects.push(GoalObject {
                id,
                symmetry: 0.0,
                points: vec![],
            });
        }

        // Distractors: colours cycle through the whole palette minus the two goal colours.
        let others: Vec<&str> = palette()
            .names()
            .filter(|c| *c != block_c && *c != bowl_c)
            .collect();
        let mut placed = 0;
        let mut failures = 0;
        while placed < p.distractors && failures < DISTRACTOR_TRIES {
            let is_block = rng.random::<f64>() > 0.5;
            let size = if is_block { cube } else { p.bowl_footprint };
            let Some(pose) = random_pose(world, size, rng) else {
                failures += 1;
                continue;
            };
            let color = rgb(others[placed % others.len()]);
            if is_block {
                world.add_block(cube, pose, color, p.block_mass);
            } else {
                world.add_bowl(pose, color);
            }
            placed += 1;
        }

        let slots: Slots = [
            ("pick_color".to_string(), block_c),
            ("bowl_color".to_string(), bowl_c),
        ]
        .into();
        let instruction = crate::tasks::fill_template(&ctx.variant.template, &slots)
            .map_err(|e| e.to_string())?;
        let goal = Goal {
            matches: vec![vec![true; targets.len()]; objects.len()],
            objects,
            targets,
            replace: false,
            rotations: true,
            metric: Metric::Pose {
                pos_eps: p.pos_eps,
                rot_eps: DEFAULT_ROT_EPS,
            },
            weight: 1.0,
            instruction,
            slots: Slots::new(),
        };
        Ok(Scene {
            goals: vec![goal],
            slots,
            goal_objects: n_blocks,
            warnings,
        })
    }
}
