//! The one step every loop takes: the task's primitive acts, the goal bookkeeping advances once,
//! and the step's reward is the change of the task's cumulative credit. [`super::run_episode`]
//! and [`crate::Env::step`] both call it.

use crate::sim::{PrimitiveOutcome, World};
use crate::tasks::{ObjectLabel, PickRole, Task};
use crate::vocab::Action;

/// What one action did.
#[derive(Debug, Clone)]
pub struct Applied {
    pub outcome: PrimitiveOutcome,
    /// What the pick held, against the goal state before the action.
    pub pick_role: PickRole,
    /// Colour and kind of what the pick held.
    pub picked_object: Option<ObjectLabel>,
    /// This action's reward: the change of the cumulative credit.
    pub reward: f64,
    /// The cumulative credit after it.
    pub total_reward: f64,
}

/// Applies `action` with the task's primitive and scores it.
pub fn apply_action(task: &mut dyn Task, world: &mut World, action: &Action) -> Applied {
    let before = task.reward();
    // What a grounded pick would hold, from the goal state before the action.
    let pending = task.pending_goal_objects(world);
    // The primitive settles the world afterwards (spec §5.4).
    let outcome = world.act(task.primitive(), &action.pick, &action.place);
    let pick_role = PickRole::of(outcome.picked, &pending);
    let picked_object = outcome.picked.and_then(|id| ObjectLabel::of(world, id));
    let total_reward = task.after_action(world);
    Applied {
        outcome,
        pick_role,
        picked_object,
        reward: total_reward - before,
        total_reward,
    }
}
