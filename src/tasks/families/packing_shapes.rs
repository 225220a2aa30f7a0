//! packing-shapes (spec `tasks.md` §11.3): put the named kitting shape into the brown box.

use super::{requested_shape, rgb, Scene, SceneBuilder, SceneContext};
use crate::sim::World;
use crate::tasks::config::VariantConfig;
use crate::tasks::goal::{Goal, GoalObject, Metric};
use crate::tasks::{palette, random_pose, random_size, zone_points, Slots, Split, TaskError};
use rand::seq::{index::sample, SliceRandom};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

/// `[scene]` of a packing-shapes variant.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Distinct shapes spawned; the first is the goal.
    pub shapes: usize,
    pub container_min: [f64; 3],
    pub container_max: [f64; 3],
    pub footprint: [f64; 3],
    pub scale: [f64; 3],
    pub zone_zmax: f64,
}

pub struct PackingShapes {
    p: Params,
}

impl PackingShapes {
    pub fn new(v: &VariantConfig, p: Params) -> Result<Self, TaskError> {
        let bad = |message: String| TaskError::Config {
            file: v.file.clone(),
            message,
        };
        let shapes = v
            .shapes
            .as_ref()
            .ok_or_else(|| bad("a packing-shapes variant needs a [shapes] table".into()))?;
        for split in [Split::Train, Split::Val, Split::Test] {
            if shapes.get(split).len() < p.shapes || v.colors.get(split).len() < p.shapes {
                return Err(bad(format!(
                    "{split} needs at least {} shapes and colours",
                    p.shapes
                )));
            }
        }
        Ok(Self { p })
    }
}

impl SceneBuilder for PackingShapes {
    fn build(
        &self,
        world: &mut World,
        rng: &mut ChaCha8Rng,
        ctx: &SceneContext,
    ) -> Result<Scene, String> {
        let p = &self.p;
        let pal = palette();
        let set = ctx
            .variant
            .shapes
            .as_ref()
            .ok_or("no shape lists")?
            .get(ctx.split);
        let mut warnings = Vec::new();
        let wanted = ctx
            .request
            .get("shape")
            .and_then(|name| requested_shape(name, set, ctx.split, &mut warnings));
        let mut shapes: Vec<usize> = match wanted {
            Some(w) => {
                let rest: Vec<usize> = set.iter().copied().filter(|s| *s != w).collect();
                std::iter::once(w)
                    .chain(
                        sample(rng, rest.len(), (p.shapes - 1).min(rest.len()))
                            .iter()
                            .map(|i| rest[i]),
                    )
                    .collect()
            }
            None => sample(rng, set.len(), p.shapes)
                .iter()
                .map(|i| set[i])
                .collect(),
        };
        shapes.truncate(p.shapes);
        let mut colours = ctx.variant.colors.get(ctx.split).clone();
        colours.shuffle(rng);

        let zone_size = random_size(rng, p.container_min, p.container_max);
        let zone = random_pose(world, zone_size, rng).ok_or("no room for the brown box")?;
        world.add_container(zone_size, zone, pal.container);

        let mut goal_object = None;
        for (i, &shape) in shapes.iter().enumerate() {
            let Some(pose) = random_pose(world, p.footprint, rng) else {
                if i == 0 {
                    return Err("no room for the goal shape".into());
                }
                continue;
            };
            let id = world.add_kit_shape(
                shape,
                p.scale,
                pose,
                rgb(&colours[i % colours.len()]),
                false,
            );
            if i == 0 {
                goal_object = Some(GoalObject {
                    id,
                    symmetry: 0.0,
                    points: zone_points(p.scale),
                });
            }
        }
        let object = goal_object.ok_or("no goal shape")?;
        let slots: Slots = [("shape".to_string(), pal.shapes[shapes[0]].clone())].into();
        let instruction = crate::tasks::fill_template(&ctx.variant.template, &slots)
            .map_err(|e| e.to_string())?;
        let goal = Goal {
            objects: vec![object],
            matches: vec![vec![true]],
            targets: vec![zone],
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
            goal_objects: 1,
            warnings,
        })
    }
}
