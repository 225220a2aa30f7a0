//! The renders of a world (spec §3): the policy's observation, the scripted expert's exact
//! map and what it derives (segmentation, the cells a pick could be drawn from). A trait on
//! [`World`], so `world.observe()` reads as before while the simulator knows nothing of
//! rendering.

use super::topdown::{top_down, top_down_with, Background, RaySampling, TopDown};
use crate::sim::{ObjectId, World, OBS_Z_MAX, TASK_Z_MAX};
use crate::vocab::{Observation, Pixel, OBS_H, OBS_W};

/// The top-down renders of a [`World`].
pub trait WorldView {
    /// Raw top-down maps up to `z_max` (heights, albedos, owners).
    fn top_down(&self, z_max: f32) -> TopDown;
    /// [`Self::top_down`] with a chosen background and ray sampling.
    fn top_down_with(&self, z_max: f32, background: Background, sampling: RaySampling) -> TopDown;
    /// The scripted expert's exact top-down map (spec §2.2) over the task bounds (z < 0.30):
    /// one ray per cell at the cell's lower corner, so every cell an object owns is a point on
    /// that object's top ([`crate::vocab::pixel_to_world`] of the cell, at its height).
    fn oracle_map(&self) -> TopDown;
    /// The cells (`row · OBS_W + col`, increasing) the scripted expert draws a pick from when it
    /// picks the object owning cell `px` in [`Self::oracle_map`] (that object's visible top);
    /// empty when no object owns `px`. This is the soft pick label of the expert's action.
    fn pick_cells(&self, px: Pixel) -> Vec<u32>;
    /// The policy observation (spec §3): colour (shaded albedo, table 47) and height maps over
    /// the observation bounds, by vertical ray casts.
    fn observe(&self) -> Observation;
    /// Per heightmap cell (row-major `[OBS_H][OBS_W]`), the topmost object below z = 0.30 at
    /// the cell's lower corner (`None` = table), as in [`Self::oracle_map`]: picking at
    /// `pixel_to_world(cell)` of a cell owned by an object touches that object.
    fn segmentation(&self) -> Vec<Option<ObjectId>>;
}

impl WorldView for World {
    fn top_down(&self, z_max: f32) -> TopDown {
        top_down(self.scene_items(), z_max)
    }

    fn top_down_with(&self, z_max: f32, background: Background, sampling: RaySampling) -> TopDown {
        top_down_with(self.scene_items(), z_max, background, sampling)
    }

    fn oracle_map(&self) -> TopDown {
        self.top_down_with(TASK_Z_MAX, Background::Table, RaySampling::Corner)
    }

    fn pick_cells(&self, px: Pixel) -> Vec<u32> {
        let map = self.oracle_map();
        let k = px.row * OBS_W + px.col;
        match map.owner.get(k).copied().flatten() {
            Some(id) => (0..map.owner.len() as u32)
                .filter(|&i| map.owner[i as usize] == Some(id))
                .collect(),
            None => Vec::new(),
        }
    }

    fn observe(&self) -> Observation {
        self.top_down(OBS_Z_MAX).to_observation()
    }

    fn segmentation(&self) -> Vec<Option<ObjectId>> {
        let td = self.oracle_map();
        debug_assert_eq!(td.owner.len(), OBS_H * OBS_W);
        td.owner.into_iter().map(|o| o.map(ObjectId)).collect()
    }
}
