//! packing-boxes-pairs (spec `tasks.md` §11.2): boxes of one or two colours into the brown box.

use super::{requested_colours, rgb, Scene, SceneBuilder, SceneContext};
use crate::sim::World;
use crate::tasks::frames::compose;
use crate::tasks::goal::{Goal, GoalObject, Metric};
use crate::tasks::language::join_colours;
use crate::tasks::{kd_partition, palette, random_pose, random_size, zone_points, Slots};
use crate::vocab::Pose;
use rand::seq::index::sample;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

/// `[scene]` of a packing-boxes-pairs variant.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    pub container_min: [f64; 3],
    pub container_max: [f64; 3],
    pub min_object_dim: f64,
    pub margin: f64,
    pub distractors: usize,
    pub box_mass: f64,
    pub zone_zmax: f64,
}

pub struct PackingBoxesPairs {
    p: Params,
}

impl PackingBoxesPairs {
    pub fn new(p: Params) -> Self {
        Self { p }
    }
}

impl SceneBuilder for PackingBoxesPairs {
    fn build(
        &self,
        world: &mut World,
        rng: &mut ChaCha8Rng,
        ctx: &SceneContext,
    ) -> Result<Scene, String> {
        let p = &self.p;
        let zone_size = random_size(rng, p.container_min, p.container_max);
        let zone = random_pose(world, zone_size, rng).ok_or("no room for the brown box")?;
        world.add_container(zone_size, zone, palette().container);
        let cells = kd_partition(rng, zone_size, p.min_object_dim, p.margin);

        let list = ctx.variant.colors.get(ctx.split);
        let mut warnings = Vec::new();
        let requested = ctx
            .request
            .get("colors")
            .map(|v| requested_colours(v, list, ctx.split, &mut warnings))
            .unwrap_or_default();
        let relevant: Vec<String> = if requested.is_empty() {
            sample(rng, list.len(), 2.min(cells.len()))
                .iter()
                .map(|i| list[i].clone())
                .collect()
        } else {
            requested.clone()
        };
        let distractor_colours: Vec<&String> =
            list.iter().filter(|c| !relevant.contains(c)).collect();

        let mut objects = Vec::new();
        let mut targets = Vec::new();
        for (k, cell) in cells.iter().enumerate() {
            let size = [cell[3] - cell[0], cell[4] - cell[1], cell[5] - cell[2]];
            let local = [
                size[0] / 2.0 + cell[0] - zone_size[0] / 2.0,
                size[1] / 2.0 + cell[1] - zone_size[1] / 2.0,
                size[2] / 2.0 + cell[2],
            ];
            targets.push(compose(&zone, &Pose::from_yaw(local, 0.0)));
            // Each box takes one of the relevant colours at random; a requested colour list is
            // shown at least once each where there are enough boxes.
            let colour = if !requested.is_empty() && k < relevant.len() {
                &relevant[k]
            } else {
                &relevant[rng.random_range(0..relevant.len())]
            };
            let pose = random_pose(world, size, rng).ok_or("no room for a box")?;
            let id = world.add_block(size, pose, rgb(colour), p.box_mass);
            objects.push(GoalObject {
                id,
                symmetry: 0.0,
                points: zone_points(size),
            });
        }
        if !requested.is_empty() && requested.len() > cells.len() {
            warnings.push(format!(
                "this scene has {} box(es) to pack, fewer than the {} colours asked for",
                cells.len(),
                requested.len()
            ));
        }

        for _ in 0..p.distractors {
            let cell = cells[rng.random_range(0..cells.len())];
            let size = [cell[3] - cell[0], cell[4] - cell[1], cell[5] - cell[2]];
            let Some(pose) = random_pose(world, size, rng) else {
                continue;
            };
            if distractor_colours.is_empty() {
                break;
            }
            let c = distractor_colours[rng.random_range(0..distractor_colours.len())];
            world.add_block(size, pose, rgb(c), p.box_mass);
        }

        let n = objects.len();
        let slots: Slots = [("colors".to_string(), join_colours(&relevant))].into();
        let instruction = crate::tasks::fill_template(&ctx.variant.template, &slots)
            .map_err(|e| e.to_string())?;
        let goal = Goal {
            objects,
            matches: (0..n).map(|i| (0..n).map(|j| i == j).collect()).collect(),
            targets,
            replace: false,
            rotations: true,
            metric: Metric::Zone {
                zone,
                size: zone_size,
                zmax: p.zone_zmax,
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
