//! align-rope (spec `tasks.md` §11.10, notes in `docs/tasks-rope.md`): a rope of 20 beads laid
//! along one side of a three-sided square, end to end.

use super::{Scene, SceneBuilder, SceneContext};
use crate::sim::World;
use crate::tasks::frames::apply;
use crate::tasks::goal::{Goal, GoalObject, Metric, DEFAULT_ROT_EPS};
use crate::tasks::{fill_template, random_pose, Slots};
use crate::vocab::Pose;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

/// `[scene]` of an align-rope variant.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    pub beads: usize,
    /// Bead "radius": the rope length is 2·radius·beads·√2.
    pub radius: f64,
    pub bead_mass: f64,
    /// Footprint of the random pose the rope hangs from.
    pub rope_footprint: [f64; 3],
    /// Physics steps after spawning, to let the upright rope collapse.
    pub collapse_steps: usize,
    pub pos_eps: f64,
}

/// The square's four corners in its frame, as multiples of L/2 (x, y).
const CORNERS: [[f64; 2]; 4] = [[1.0, 1.0], [-1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]];

/// The four alignments: (corner a, corner b, direction text).
pub const ALIGNMENTS: [(usize, usize, &str); 4] = [
    (0, 1, "front left tip to front right tip"),
    (0, 2, "front right tip to back right corner"),
    (1, 3, "front left tip to back left corner"),
    (3, 2, "back right corner to back left corner"),
];

/// The square's colour (green) and the beads' (red, white ends).
const SQUARE_COLOR: [u8; 3] = [0, 255, 0];
const BEAD_COLOR: [u8; 3] = [255, 87, 89];
const END_COLOR: [u8; 3] = [255, 255, 255];

pub struct AlignRope {
    p: Params,
}

impl AlignRope {
    pub fn new(p: Params) -> Self {
        Self { p }
    }
}

impl SceneBuilder for AlignRope {
    fn build(
        &self,
        world: &mut World,
        rng: &mut ChaCha8Rng,
        ctx: &SceneContext,
    ) -> Result<Scene, String> {
        let p = &self.p;
        let n = p.beads;
        let length = 2.0 * p.radius * n as f64 * std::f64::consts::SQRT_2;
        let square =
            random_pose(world, [length, length, 0.0], rng).ok_or("no room for the square")?;
        world.add_rope_square(length, square, SQUARE_COLOR);
        let corners: Vec<[f64; 3]> = CORNERS
            .iter()
            .map(|c| apply(&square, [c[0] * length / 2.0, c[1] * length / 2.0, 0.001]))
            .collect();

        let mut choice = rng.random_range(0..ALIGNMENTS.len());
        let mut warnings = Vec::new();
        if let Some(want) = ctx.request.get("direction") {
            let w = want.to_lowercase();
            match ALIGNMENTS.iter().position(|a| a.2 == w.trim()) {
                Some(k) => choice = k,
                None => warnings.push(format!(
                    "`{want}` is not one of the rope's directions ({}); using \"{}\"",
                    ALIGNMENTS.map(|a| a.2).join(", "),
                    ALIGNMENTS[choice].2
                )),
            }
        }
        let (a, b, direction) = ALIGNMENTS[choice];
        let (a, b) = (corners[a], corners[b]);
        let delta = [
            (b[0] - a[0]) / n as f64,
            (b[1] - a[1]) / n as f64,
            (b[2] - a[2]) / n as f64,
        ];
        let spacing = (delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2]).sqrt();

        let base = random_pose(world, p.rope_footprint, rng).ok_or("no room for the rope")?;
        let ids = world.add_rope(
            base.position,
            n,
            spacing,
            BEAD_COLOR,
            END_COLOR,
            p.bead_mass,
        );
        for _ in 0..p.collapse_steps {
            world.step();
        }

        let targets: Vec<Pose> = (0..n)
            .map(|i| {
                let t = i as f64 + 0.5;
                Pose::from_yaw(
                    [
                        a[0] + t * delta[0],
                        a[1] + t * delta[1],
                        a[2] + t * delta[2],
                    ],
                    0.0,
                )
            })
            .collect();
        // Bead i may lie on target i or on target n−1−i (either way round).
        let matches: Vec<Vec<bool>> = (0..n)
            .map(|i| (0..n).map(|j| j == i || j == n - 1 - i).collect())
            .collect();
        let objects = ids
            .iter()
            .map(|&id| GoalObject {
                id,
                symmetry: 0.0,
                points: vec![],
            })
            .collect();
        let slots: Slots = [("direction".to_string(), direction.to_string())].into();
        let instruction =
            fill_template(&ctx.variant.template, &slots).map_err(|e| e.to_string())?;
        let goal = Goal {
            objects,
            matches,
            targets,
            replace: false,
            rotations: false,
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
            goal_objects: n,
            warnings,
        })
    }
}
