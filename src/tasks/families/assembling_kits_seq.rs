//! assembling-kits-seq (spec `tasks.md` §11.8, notes in `docs/tasks-seq.md`): five coloured
//! kitting pieces into their own holes of a kit, one piece per instruction.

use super::{requested_colour, requested_shape, rgb, Scene, SceneBuilder, SceneContext};
use crate::sim::World;
use crate::tasks::config::VariantConfig;
use crate::tasks::frames::apply;
use crate::tasks::goal::{Goal, GoalObject, Metric, DEFAULT_POS_EPS, DEFAULT_ROT_EPS};
use crate::tasks::{fill_template, palette, random_pose, Slots, Split, TaskError};
use crate::vocab::Pose;
use rand::seq::SliceRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

/// `[scene]` of an assembling-kits-seq variant.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// The kit plate (static), also its random-pose footprint.
    pub kit_size: [f64; 3],
    /// Hole positions in the kit frame, one per piece.
    pub holes: Vec<[f64; 3]>,
    /// Mesh scale of the holes (thin) and of the pieces.
    pub hole_scale: [f64; 3],
    pub piece_scale: [f64; 3],
    /// Footprint passed to the random pose of a piece.
    pub piece_footprint: [f64; 3],
}

/// Colour of the kit's holes (0.2 grey).
const HOLE_COLOR: [u8; 3] = [51, 51, 51];

pub struct AssemblingKitsSeq {
    p: Params,
}

impl AssemblingKitsSeq {
    pub fn new(v: &VariantConfig, p: Params) -> Result<Self, TaskError> {
        let bad = |message: String| TaskError::Config {
            file: v.file.clone(),
            message,
        };
        let shapes = v
            .shapes
            .as_ref()
            .ok_or_else(|| bad("an assembling-kits-seq variant needs a [shapes] table".into()))?;
        for split in [Split::Train, Split::Val, Split::Test] {
            if shapes.get(split).is_empty() {
                return Err(bad(format!("shapes.{split} is empty")));
            }
            if v.colors.get(split).len() < p.holes.len() {
                return Err(bad(format!(
                    "colors.{split} needs at least {} colours (one per piece)",
                    p.holes.len()
                )));
            }
        }
        if p.holes.is_empty() {
            return Err(bad("[scene] holes is empty".into()));
        }
        Ok(Self { p })
    }
}

/// The spatial word of hole `i` among the other holes of its shape (world positions), as the
/// original decides it; "" for a shape that occurs once.
pub fn spatial_word(i: usize, shapes: &[usize], positions: &[[f64; 3]]) -> &'static str {
    let others: Vec<[f64; 3]> = (0..shapes.len())
        .filter(|&j| j != i && shapes[j] == shapes[i])
        .map(|j| positions[j])
        .collect();
    if others.is_empty() {
        return "";
    }
    let p = positions[i];
    let far_x = |o: &[f64; 3]| (p[0] - o[0]).abs() > (p[1] - o[1]).abs();
    if others.iter().all(|o| p[0] < o[0] && far_x(o)) {
        "top "
    } else if others.iter().all(|o| p[0] > o[0] && far_x(o)) {
        "bottom "
    } else if others.iter().all(|o| p[1] < o[1]) {
        "left "
    } else if others.iter().all(|o| p[1] > o[1]) {
        "right "
    } else {
        "middle "
    }
}

impl SceneBuilder for AssemblingKitsSeq {
    fn build(
        &self,
        world: &mut World,
        rng: &mut ChaCha8Rng,
        ctx: &SceneContext,
    ) -> Result<Scene, String> {
        let p = &self.p;
        let pal = palette();
        let n = p.holes.len();
        let kit = random_pose(world, p.kit_size, rng).ok_or("no room for the kit")?;
        world.add_fixed_cuboid(p.kit_size, kit, pal.container);

        // Shapes drawn with replacement from the split's set.
        let set = ctx
            .variant
            .shapes
            .as_ref()
            .ok_or("no shape lists")?
            .get(ctx.split);
        let mut shapes: Vec<usize> = (0..n)
            .map(|_| set[rng.random_range(0..set.len())])
            .collect();
        let list = ctx.variant.colors.get(ctx.split);
        let mut colours = list.clone();
        colours.shuffle(rng);

        // Requests concern the first goal's piece, which is decided below; remember them.
        let mut warnings = Vec::new();
        let want_shape = ctx
            .request
            .get("shape")
            .and_then(|name| requested_shape(name, set, ctx.split, &mut warnings));
        let want_colour = ctx
            .request
            .get("pick_color")
            .and_then(|w| requested_colour(w, list, ctx.split, &mut warnings));

        // Holes: kit-frame positions, each with its own absolute yaw.
        let mut hole_poses = Vec::new();
        for h in &p.holes {
            let yaw = rng.random::<f64>() * std::f64::consts::TAU;
            hole_poses.push(Pose::from_yaw(apply(&kit, *h), yaw));
        }
        // The goal order (a permutation of the pieces).
        let mut order: Vec<usize> = (0..n).collect();
        order.shuffle(rng);
        let first = order[0];
        if let Some(s) = want_shape {
            shapes[first] = s;
        }
        if let Some(c) = want_colour {
            match colours.iter().position(|x| *x == c) {
                Some(j) => colours.swap(first, j),
                None => colours[first] = c,
            }
        }
        for (i, hole) in hole_poses.iter().enumerate() {
            world.add_kit_shape(shapes[i], p.hole_scale, *hole, HOLE_COLOR, true);
        }
        let positions: Vec<[f64; 3]> = hole_poses.iter().map(|h| h.position).collect();

        let mut pieces = Vec::new();
        for i in 0..n {
            let pose = random_pose(world, p.piece_footprint, rng).ok_or("no room for a piece")?;
            pieces.push(world.add_kit_shape(
                shapes[i],
                p.piece_scale,
                pose,
                rgb(&colours[i]),
                false,
            ));
        }

        let mut goals = Vec::new();
        for &i in &order {
            let name = pal.shapes[shapes[i]].clone();
            let hole = format!("{}{name}", spatial_word(i, &shapes, &positions));
            let slots: Slots = [
                ("pick_color".to_string(), colours[i].clone()),
                ("shape".to_string(), name),
                ("hole".to_string(), hole),
            ]
            .into();
            let instruction =
                fill_template(&ctx.variant.template, &slots).map_err(|e| e.to_string())?;
            goals.push(Goal {
                objects: vec![GoalObject {
                    id: pieces[i],
                    symmetry: pal.shape_symmetry(shapes[i]),
                    points: vec![],
                }],
                matches: vec![vec![true]],
                targets: vec![hole_poses[i]],
                replace: false,
                rotations: true,
                metric: Metric::Pose {
                    pos_eps: DEFAULT_POS_EPS,
                    rot_eps: DEFAULT_ROT_EPS,
                },
                weight: 1.0 / n as f64,
                instruction,
                slots,
            });
        }
        let slots = goals[0].slots.clone();
        Ok(Scene {
            goals,
            slots,
            goal_objects: n,
            warnings,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spatial_words_follow_the_original_rule() {
        // Kit at the origin, yaw 0: holes (−0.09, 0.045) (0, 0.045) (0.09, 0.045) (−0.045, −0.045) (0.045, −0.045).
        let pos = [
            [-0.09, 0.045, 0.0],
            [0.0, 0.045, 0.0],
            [0.09, 0.045, 0.0],
            [-0.045, -0.045, 0.0],
            [0.045, -0.045, 0.0],
        ];
        let shapes = [3, 3, 3, 9, 7];
        assert_eq!(spatial_word(0, &shapes, &pos), "top ");
        assert_eq!(spatial_word(1, &shapes, &pos), "middle ");
        assert_eq!(spatial_word(2, &shapes, &pos), "bottom ");
        assert_eq!(spatial_word(3, &shapes, &pos), "");
        let shapes = [1, 2, 3, 1, 0];
        // Hole 0 against hole 3: Δx = −0.045, Δy = 0.09 → not "top"; y larger → "right".
        assert_eq!(spatial_word(0, &shapes, &pos), "right ");
        assert_eq!(spatial_word(3, &shapes, &pos), "left ");
    }
}
