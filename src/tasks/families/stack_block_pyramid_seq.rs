//! stack-block-pyramid-seq (spec `tasks.md` §11.6, notes in `docs/tasks-seq.md`): six blocks
//! stacked into a 3-2-1 pyramid on a three-plate stand, one block per instruction.

use super::{requested_colour, rgb, Scene, SceneBuilder, SceneContext};
use crate::sim::World;
use crate::tasks::config::VariantConfig;
use crate::tasks::frames::apply;
use crate::tasks::goal::{Goal, GoalObject, Metric, DEFAULT_POS_EPS, DEFAULT_ROT_EPS};
use crate::tasks::language::colour_words;
use crate::tasks::{fill_template, random_pose, Slots, Split, TaskError};
use crate::vocab::Pose;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

/// `[scene]` of a stack-block-pyramid-seq variant.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Footprint passed to the random pose of the stand.
    pub stand_footprint: [f64; 3],
    pub block_size: f64,
    pub block_mass: f64,
    /// Block targets in the stand frame, bottom row first (blocks 0..6 in goal order).
    pub targets: Vec<[f64; 3]>,
}

/// Names of the three stand plates, local y = −0.05, 0, +0.05.
pub const BASE_NAMES: [&str; 3] = [
    "the lightest brown block",
    "the middle brown block",
    "the darkest brown block",
];

/// For goals 3..6: the two blocks (by goal index) the block goes on.
const SUPPORTS: [(usize, usize); 3] = [(0, 1), (1, 2), (3, 4)];

/// Number of blocks (and goals).
const BLOCKS: usize = 6;

pub struct StackBlockPyramidSeq {
    p: Params,
}

impl StackBlockPyramidSeq {
    pub fn new(v: &VariantConfig, p: Params) -> Result<Self, TaskError> {
        let bad = |message: String| TaskError::Config {
            file: v.file.clone(),
            message,
        };
        if p.targets.len() != BLOCKS {
            return Err(bad(format!("[scene] targets needs {BLOCKS} positions")));
        }
        for split in [Split::Train, Split::Val, Split::Test] {
            if v.colors.get(split).len() < BLOCKS {
                return Err(bad(format!(
                    "colors.{split} needs at least {BLOCKS} colours"
                )));
            }
        }
        Ok(Self { p })
    }
}

/// The `{place}` text of goal `k` for the block colours `c`.
fn place_text(k: usize, c: &[String]) -> String {
    match k {
        0..=2 => BASE_NAMES[k].to_string(),
        _ => {
            let (a, b) = SUPPORTS[k - 3];
            format!("the {} and {} blocks", c[a], c[b])
        }
    }
}

/// Applies a requested `{pick_color}` / `{place}` to the block colours: the named block goes
/// where the named place says (the first base plate when no place is given).
fn apply_request(
    colours: &mut [String],
    list: &[String],
    ctx: &SceneContext,
    warnings: &mut Vec<String>,
) {
    let mut step = 0;
    if let Some(place) = ctx.request.get("place") {
        let lower = place.to_lowercase();
        let named = colour_words(&lower);
        if let Some(k) = ["lightest", "middle", "darkest"]
            .iter()
            .position(|w| lower.contains(w))
        {
            step = k;
        } else if named.len() >= 2 {
            // "the red and blue blocks": the middle row's first block on those two.
            step = 3;
            for (slot, c) in [(0, &named[0]), (1, &named[1])] {
                if let Some(c) = requested_colour(c, list, ctx.split, warnings) {
                    put_colour(colours, slot, &c);
                }
            }
            warnings.push(format!(
                "the pyramid is built from the bottom: \"{place}\" is its 4th step; the episode starts with the first"
            ));
        } else {
            warnings.push(format!(
                "`{place}` names no place on the stand (the lightest / middle / darkest brown block, or two blocks); using the lightest brown block"
            ));
        }
    }
    if let Some(w) = ctx.request.get("pick_color") {
        if let Some(c) = requested_colour(w, list, ctx.split, warnings) {
            put_colour(colours, step, &c);
        }
    }
}

/// Makes `colours[slot]` = `c`, swapping with the block that had it (colours stay distinct).
fn put_colour(colours: &mut [String], slot: usize, c: &str) {
    match colours.iter().position(|x| x == c) {
        Some(j) => colours.swap(slot, j),
        None => colours[slot] = c.to_string(),
    }
}

impl SceneBuilder for StackBlockPyramidSeq {
    fn build(
        &self,
        world: &mut World,
        rng: &mut ChaCha8Rng,
        ctx: &SceneContext,
    ) -> Result<Scene, String> {
        let p = &self.p;
        let stand = random_pose(world, p.stand_footprint, rng).ok_or("no room for the stand")?;
        world.add_pyramid_stand(stand);

        // A shuffled copy of the split's colours (the original shuffles the shared list).
        let list = ctx.variant.colors.get(ctx.split);
        let mut colours = list.clone();
        colours.shuffle(rng);
        let mut warnings = Vec::new();
        apply_request(&mut colours, list, ctx, &mut warnings);

        let cube = [p.block_size; 3];
        let mut ids = Vec::new();
        for c in colours.iter().take(BLOCKS) {
            let pose = random_pose(world, cube, rng).ok_or("no room for a block")?;
            ids.push(world.add_block(cube, pose, rgb(c), p.block_mass));
        }

        let mut goals = Vec::new();
        for (k, &id) in ids.iter().enumerate() {
            let target = Pose::from_yaw(apply(&stand, p.targets[k]), stand.yaw());
            let slots: Slots = [
                ("pick_color".to_string(), colours[k].clone()),
                ("place".to_string(), place_text(k, &colours)),
            ]
            .into();
            let instruction =
                fill_template(&ctx.variant.template, &slots).map_err(|e| e.to_string())?;
            goals.push(Goal {
                objects: vec![GoalObject {
                    id,
                    symmetry: std::f64::consts::FRAC_PI_2,
                    points: vec![],
                }],
                matches: vec![vec![true]],
                targets: vec![target],
                replace: false,
                rotations: true,
                metric: Metric::Pose {
                    pos_eps: DEFAULT_POS_EPS,
                    rot_eps: DEFAULT_ROT_EPS,
                },
                weight: 1.0 / BLOCKS as f64,
                instruction,
                slots,
            });
        }
        let slots = goals[0].slots.clone();
        Ok(Scene {
            goals,
            slots,
            goal_objects: BLOCKS,
            warnings,
        })
    }
}
