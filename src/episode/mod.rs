//! The one episode loop: reset → observe → act (scripted expert or an [`Agent`]) →
//! `World::pick_place` → reward / done. `run`, `eval`, `demos` and the tests all use it; they
//! differ only in the policy they plug in and in what they do with each step.

use crate::agent::{Affordances, Agent, AgentError};
use crate::cameras::Frame;
use crate::render::{ObservationSource, Observer, WorldView};
use crate::sim::{PrimitiveOutcome, World};
use crate::tasks::{fill_template, ObjectLabel, PickRole, Task, TaskError};
use crate::vocab::{Action, Observation};

mod step;
pub use step::{apply_action, Applied};

/// Who chooses the actions.
pub enum Policy<'a> {
    /// The task's scripted expert (privileged state, spec §8).
    Oracle,
    /// A policy acting on the observation and the instruction.
    Agent(&'a mut dyn Agent),
    /// DAgger-style relabelling: the agent acts and the scripted expert labels every state the
    /// agent reaches ([`StepRecord::expert`]). After a pick that held nothing the expert acts
    /// once instead: the scene is unchanged, so the deterministic agent would only repeat it.
    Relabel(&'a mut dyn Agent),
}

/// Knobs of one episode.
#[derive(Debug, Clone, Default)]
pub struct EpisodeOptions {
    /// Step budget; `None` = the task's own `max_steps()`.
    pub max_steps: Option<usize>,
    /// A `{colors}`-style template filled from `task.slots()` at every step and given to the
    /// agent instead of `task.instruction()`; `None` = the task's own instruction.
    pub template: Option<String>,
    /// What the policy sees: the top-down maps (default) or the fused D415 camera renders.
    /// The scripted expert and the rewards read the world either way.
    pub observation: ObservationSource,
    /// With [`ObservationSource::Cameras`], keep each step's camera frames in
    /// [`StepRecord::frames`] (three 640×480 RGB-D images a step).
    pub keep_camera_frames: bool,
}

/// One action of an episode.
#[derive(Debug, Clone)]
pub struct StepRecord {
    /// 0-based step number.
    pub index: usize,
    /// The observation the action was chosen from.
    pub obs: Observation,
    /// The camera frames `obs` was fused from (only with [`EpisodeOptions::keep_camera_frames`]
    /// and [`ObservationSource::Cameras`]), in the camera set's order.
    pub frames: Option<Vec<Frame>>,
    /// The instruction the policy was given.
    pub instruction: String,
    pub action: Action,
    /// The scripted expert's action for `obs` ([`Policy::Relabel`] only; `None` otherwise).
    pub expert: Option<Action>,
    /// What the suction primitive did with it (what the tip touched, what it held).
    pub outcome: PrimitiveOutcome,
    /// Observation cells (`row · 320 + col`) the scripted expert could have drawn the pick of
    /// its action from (the visible top of the object it picks): the soft pick label. Only for
    /// steps with an expert action (the oracle's, or a relabelling label).
    pub pick_cells: Option<Vec<u32>>,
    /// What the pick held, judged against the goal before the action (goal object still to be
    /// placed, another object, nothing).
    pub pick_role: PickRole,
    /// Colour and kind of the object the pick held (`None` when it held nothing).
    pub picked_object: Option<ObjectLabel>,
    /// Cumulative reward after this action.
    pub reward: f64,
}

/// How an episode went.
#[derive(Debug, Clone)]
pub struct EpisodeResult {
    pub task: String,
    pub seed: u64,
    /// The first instruction given to the policy.
    pub instruction: String,
    /// Reward gained by each action (may be negative).
    pub rewards: Vec<f64>,
    /// Sum of `rewards` = the final cumulative partial credit.
    pub total_reward: f64,
    /// Actions taken.
    pub steps: usize,
    /// Every goal completed (total reward > 0.99, the benchmark's "done" threshold).
    pub success: bool,
    /// The observation after the last action.
    pub final_observation: Observation,
    /// The scripted expert found nothing visible to pick and gave up.
    pub oracle_gave_up: bool,
    /// Actions whose pick held nothing (the tip came down on the table or a fixed object):
    /// the scene is unchanged, so a deterministic policy repeats them.
    pub missed_picks: usize,
    /// Actions whose pick held a goal object still to be placed ([`PickRole::Goal`]).
    pub picked_goal: usize,
    /// Actions whose pick held another object: a distractor, or a goal object already placed.
    /// (Those that held nothing are `missed_picks`.)
    pub picked_other: usize,
}

/// Why an episode could not be run.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    #[error(transparent)]
    Task(#[from] TaskError),
    #[error("the agent failed at step {step}: {source}")]
    Agent { step: usize, source: AgentError },
}

/// Total reward above which an episode counts as solved (spec §7.4, §13).
pub const SUCCESS_THRESHOLD: f64 = 0.99;

/// Runs one episode of `task` from `seed` in a fresh world.
pub fn run_episode(
    task: &mut dyn Task,
    seed: u64,
    policy: Policy,
    opts: &EpisodeOptions,
) -> Result<EpisodeResult, EpisodeError> {
    run_episode_with(task, seed, policy, opts, &mut |_, _| {})
}

/// [`run_episode`], calling `on_step` after every step with its record and, for a learned
/// agent, the affordances it acted on.
pub fn run_episode_with(
    task: &mut dyn Task,
    seed: u64,
    policy: Policy,
    opts: &EpisodeOptions,
    on_step: &mut dyn FnMut(&StepRecord, Option<&Affordances>),
) -> Result<EpisodeResult, EpisodeError> {
    let mut world = World::new();
    task.reset(&mut world, seed)?;
    run_prepared_episode(task, &mut world, seed, policy, opts, on_step)
}

/// The loop of [`run_episode`] on a world the caller already reset with `task`
/// (e.g. with `Task::reset_with` and requested slot values).
pub fn run_prepared_episode(
    task: &mut dyn Task,
    world: &mut World,
    seed: u64,
    mut policy: Policy,
    opts: &EpisodeOptions,
    on_step: &mut dyn FnMut(&StepRecord, Option<&Affordances>),
) -> Result<EpisodeResult, EpisodeError> {
    let max_steps = opts.max_steps.unwrap_or_else(|| task.max_steps());
    let instruction_now = |task: &dyn Task| -> Result<String, TaskError> {
        match &opts.template {
            Some(t) => fill_template(t, &task.slots()),
            None => Ok(task.instruction()),
        }
    };
    let first_instruction = instruction_now(task)?;
    let mut rewards = Vec::new();
    let mut total = 0.0;
    let mut gave_up = false;
    let mut missed_picks = 0;
    let (mut picked_goal, mut picked_other) = (0, 0);
    let mut last_missed = false;
    let observer = Observer::new(opts.observation);
    for index in 0..max_steps {
        if task.done() {
            break;
        }
        let (obs, frames) = if opts.keep_camera_frames {
            observer.observe_with_frames(world)
        } else {
            (observer.observe(world), None)
        };
        let instruction = instruction_now(task)?;
        let act = |agent: &mut dyn Agent| {
            agent
                .act(&obs, &instruction)
                .map_err(|source| EpisodeError::Agent {
                    step: index,
                    source,
                })
        };
        let (action, expert, agent_acted) = match &mut policy {
            Policy::Oracle => match task.oracle(world) {
                Some(a) => (a, None, false),
                None => {
                    gave_up = true;
                    break;
                }
            },
            Policy::Agent(agent) => (act(&mut **agent)?, None, true),
            Policy::Relabel(agent) => {
                let Some(label) = task.oracle(world) else {
                    gave_up = true;
                    break;
                };
                if last_missed {
                    (label.clone(), Some(label), false)
                } else {
                    (act(&mut **agent)?, Some(label), true)
                }
            }
        };
        let labelled = match &policy {
            Policy::Oracle => Some(&action),
            _ => expert.as_ref(),
        };
        let pick_cells = labelled.map(|a| world.pick_cells(a.pick_px));
        let Applied {
            outcome,
            pick_role,
            picked_object,
            reward,
            total_reward,
        } = apply_action(task, world, &action);
        match pick_role {
            PickRole::Goal => picked_goal += 1,
            PickRole::Other => picked_other += 1,
            PickRole::Nothing => missed_picks += 1,
        }
        last_missed = pick_role == PickRole::Nothing;
        rewards.push(reward);
        total = total_reward;
        let affordances = match &policy {
            Policy::Agent(agent) | Policy::Relabel(agent) if agent_acted => agent.affordances(),
            _ => None,
        };
        on_step(
            &StepRecord {
                index,
                obs,
                frames,
                instruction,
                action,
                expert,
                outcome,
                pick_cells,
                pick_role,
                picked_object,
                reward: total_reward,
            },
            affordances,
        );
    }
    Ok(EpisodeResult {
        task: task.name().to_string(),
        seed,
        instruction: first_instruction,
        steps: rewards.len(),
        rewards,
        total_reward: total,
        success: total > SUCCESS_THRESHOLD,
        final_observation: observer.observe(world),
        oracle_gave_up: gave_up,
        missed_picks,
        picked_goal,
        picked_other,
    })
}

#[cfg(test)]
mod grounding_tests;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::fixed::Fixed;
    use crate::tasks::{make_task_in, Split};
    use crate::vocab::Pixel;

    #[test]
    fn picks_that_hold_nothing_are_counted() {
        let mut task = make_task_in("put-block-in-bowl-seen-colors", Split::Test).unwrap();
        let opts = EpisodeOptions {
            max_steps: Some(3),
            ..Default::default()
        };
        let mut held = Vec::new();
        let r = run_episode_with(
            task.as_mut(),
            10001,
            Policy::Agent(&mut Fixed {
                pick: Pixel::new(3, 3),
                rot: crate::vocab::Rotations::EXPERT.index(0),
            }),
            &opts,
            &mut |s, _| {
                held.push(s.outcome.picked.is_some());
                assert_eq!((s.pick_role, &s.picked_object), (PickRole::Nothing, &None));
            },
        )
        .unwrap();
        assert_eq!((r.steps, r.missed_picks), (3, 3));
        assert_eq!((r.picked_goal, r.picked_other, r.missed_picks), (0, 0, 3));
        assert_eq!(held, [false; 3]);
        let r = run_episode_with(task.as_mut(), 10001, Policy::Oracle, &opts, &mut |s, _| {
            assert!(
                s.outcome.picked.is_some(),
                "the expert's pick holds a block"
            );
            assert_eq!(s.pick_role, PickRole::Goal);
            assert_eq!(
                s.picked_object.as_ref().map(|o| o.kind.as_str()),
                Some("block")
            );
        })
        .unwrap();
        assert!(r.steps > 0);
        assert_eq!(r.missed_picks, 0);
        assert_eq!((r.picked_goal, r.missed_picks), (r.steps, 0));
    }
}
