//! Tasks: scenes from a seed, language goals, partial-credit rewards and the scripted expert
//! (spec `tasks.md` §6–§9, §11).
//!
//! The code implements task *families* ([`families`]); the benchmark's *variants*
//! (`packing-boxes-pairs-seen-colors`, …) are data in `tasks/*.toml`, compiled into the binary.
//! [`make_task`] turns a variant name into a [`Task`].

mod config;
mod error;
pub mod families;
mod frames;
mod goal;
pub mod language;
mod metric;
mod oracle;
mod palette;
mod partition;
mod pick_role;
mod placement;
mod split;
mod template;
mod variant_task;

use std::collections::BTreeMap;

pub use config::{variant, variants, Family, MaxSteps, PerSplit, VariantConfig};
pub use error::TaskError;
pub use goal::{Goal, GoalObject, Metric, Progress};
pub use language::{fill_template, ground_instruction, Grounding};
pub use metric::{pose_matches, zone_points};
pub use palette::{palette, Palette};
pub use partition::kd_partition;
pub use pick_role::{ObjectLabel, PickRole};
pub use placement::{free_mask, random_pose, random_size};
pub use split::{split_seeds, Split, FIRST_TEST_SEED};
pub use template::{Template, TemplateError};
pub use variant_task::VariantTask;

use crate::sim::{ObjectId, World};
use crate::vocab::Action;

/// Slot values of a goal: placeholder name → text (`{"colors": "blue and yellow"}`).
pub type Slots = BTreeMap<String, String>;

/// One benchmark task: builds its scene, states its goal, scores the world, knows the expert move.
///
/// Call order per episode: [`Task::reset`] (or [`Task::reset_with`]), then per step
/// `instruction` → act → the episode layer's `apply_action` (the task's primitive, then
/// [`Task::after_action`]) → [`Task::done`]. [`Task::score`] and [`Task::reward`] only read.
pub trait Task: Send {
    /// The variant name (`"packing-shapes"`).
    fn name(&self) -> &str;
    /// Empties `world` and builds this task's scene for `seed`; the world is settled afterwards.
    fn reset(&mut self, world: &mut World, seed: u64) -> Result<(), TaskError> {
        self.reset_with(world, seed, &Slots::new()).map(|_| ())
    }
    /// Like [`Task::reset`], but the goal uses the requested slot values where given
    /// (`{"colors": "gray"}` → the relevant boxes are gray). Returns warnings about requests
    /// that could not be honoured (unknown colour, …); the scene is built anyway.
    fn reset_with(
        &mut self,
        world: &mut World,
        seed: u64,
        slots: &Slots,
    ) -> Result<Vec<String>, TaskError>;
    /// The current goal in the task's own template (the "completed" string once all goals are done).
    fn instruction(&self) -> String;
    /// Placeholder values of the current goal.
    fn slots(&self) -> Slots;
    /// The task's own template, e.g. `"pack all the {colors} blocks into the brown box"`.
    fn default_template(&self) -> String;
    /// Advances the goal bookkeeping after one action on `world` (a met goal is done, the next
    /// one becomes current) and returns the cumulative partial credit in [0, 1] (spec §7.4).
    /// The episode layer's step function (`apply_action`) calls it once per action.
    fn after_action(&mut self, world: &World) -> f64;
    /// Cumulative partial credit handed out so far (0 after reset).
    fn reward(&self) -> f64;
    /// The cumulative credit `world` would earn now, without advancing anything.
    fn score(&self, world: &World) -> f64;
    /// No goal left, or more than 0.99 handed out.
    fn done(&self) -> bool;
    /// The scripted expert's next action (spec §8); `None` when it gives up (nothing visible).
    fn oracle(&mut self, world: &World) -> Option<Action>;
    /// The objects of the current goal not yet in their goal place: what a grounded pick holds
    /// next (empty once no goal is left). Later goals' objects are not listed.
    fn pending_goal_objects(&self, world: &World) -> Vec<ObjectId>;
    /// What a pick of `id` in `world` (the world before the action) means for the goal:
    /// [`PickRole::Goal`] for an object still to be placed, else [`PickRole::Other`].
    fn pick_role(&self, world: &World, id: ObjectId) -> PickRole {
        PickRole::of(Some(id), &self.pending_goal_objects(world))
    }
    /// Step budget of the current episode (some tasks set it at reset).
    fn max_steps(&self) -> usize;
    /// The motion primitive an action drives (suction pick-and-place unless the task pushes).
    fn primitive(&self) -> crate::sim::Primitive {
        crate::sim::Primitive::Suction
    }
    /// Fixes the split (train colours/shapes vs eval ones) for later resets. Without it the split
    /// follows the seed: even seeds are training seeds, odd seeds val/test (spec §13).
    fn set_split(&mut self, _split: Option<Split>) {}
}

/// Names of all task variants, sorted.
pub fn task_names() -> Vec<String> {
    variants().iter().map(|v| v.name.clone()).collect()
}

/// The task variant called `name`; an unknown name is an error listing the valid ones.
pub fn make_task(name: &str) -> Result<Box<dyn Task>, TaskError> {
    Ok(Box::new(VariantTask::new(variant(name)?.clone())?))
}

/// Like [`make_task`] with the split fixed (see [`Task::set_split`]).
pub fn make_task_in(name: &str, split: Split) -> Result<Box<dyn Task>, TaskError> {
    let mut task = make_task(name)?;
    task.set_split(Some(split));
    Ok(task)
}
