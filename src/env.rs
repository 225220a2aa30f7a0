//! `Env`: the tabletop as a step-wise environment for programs that embed cliport and drive
//! their own loop (`reset` → `observe` → `step(action)` → reward / done). The commands use the
//! whole-episode loop of [`crate::episode`]; both rest on the same `Task` and `World` calls.
//! What the agent sees is chosen by [`Env::with_observation`]: the top-down maps (default) or
//! the fused D415 camera renders; the expert and the rewards read the world either way.

use crate::episode::{apply_action, Applied};
use crate::render::{ObservationSource, Observer};
use crate::sim::World;
use crate::tasks::{make_task_in, Split, Task, TaskError};
use crate::vocab::Action;
use crate::vocab::Observation;

/// What one [`Env::step`] did.
#[derive(Debug, Clone)]
pub struct StepOutcome {
    /// The observation after the action.
    pub obs: Observation,
    /// Reward gained by this action.
    pub reward: f64,
    /// Cumulative reward of the episode, in [0, 1].
    pub total_reward: f64,
    /// The goal is reached or the step budget is spent.
    pub done: bool,
    /// What the action did (what its pick held, the primitive's outcome).
    pub applied: Applied,
}

/// One task's scenes, one episode at a time.
pub struct Env {
    task: Box<dyn Task>,
    world: World,
    steps: usize,
    observer: Observer,
}

impl Env {
    /// An environment for `task` (see [`crate::tasks::task_names`]) with the colours and shapes
    /// of `split`. Call [`Env::reset`] before stepping.
    pub fn new(task: &str, split: Split) -> Result<Self, TaskError> {
        Ok(Self {
            task: make_task_in(task, split)?,
            world: World::new(),
            steps: 0,
            observer: Observer::new(ObservationSource::TopDown),
        })
    }

    /// The same environment observing through `source` from now on.
    pub fn with_observation(mut self, source: ObservationSource) -> Self {
        self.observer = Observer::new(source);
        self
    }

    /// What the observations are made of.
    pub fn observation_source(&self) -> ObservationSource {
        self.observer.source()
    }

    /// Builds the scene of `seed` (same seed → same scene) and returns the first observation.
    pub fn reset(&mut self, seed: u64) -> Result<Observation, TaskError> {
        self.world = World::new();
        self.task.reset(&mut self.world, seed)?;
        self.steps = 0;
        Ok(self.observe())
    }

    /// The agent's observation of the current scene (see [`Env::with_observation`]).
    pub fn observe(&self) -> Observation {
        self.observer.observe(&self.world)
    }

    /// The current language goal.
    pub fn instruction(&self) -> String {
        self.task.instruction()
    }

    /// The scripted expert's next action, if it sees something to do.
    pub fn oracle_action(&mut self) -> Option<Action> {
        self.task.oracle(&self.world)
    }

    /// Applies `action` with the task's primitive (suction or push) and scores it, as a step of
    /// [`crate::episode::run_episode`] does ([`apply_action`]).
    pub fn step(&mut self, action: &Action) -> StepOutcome {
        let applied = apply_action(self.task.as_mut(), &mut self.world, action);
        self.steps += 1;
        StepOutcome {
            obs: self.observe(),
            reward: applied.reward,
            total_reward: applied.total_reward,
            done: self.task.done() || self.steps >= self.task.max_steps(),
            applied,
        }
    }

    pub fn task(&self) -> &dyn Task {
        self.task.as_ref()
    }

    pub fn world(&self) -> &World {
        &self.world
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expert_solves_an_episode_step_by_step() {
        let mut env = Env::new("put-block-in-bowl-seen-colors", Split::Test).unwrap();
        let first = env.reset(10001).unwrap();
        assert!(first.height.iter().any(|h| *h > 0.01), "scene has objects");
        let mut last = None;
        for _ in 0..env.task().max_steps() {
            let Some(a) = env.oracle_action() else { break };
            let out = env.step(&a);
            let done = out.done;
            last = Some(out);
            if done {
                break;
            }
        }
        let last = last.expect("the expert acted");
        assert!(last.total_reward > 0.99, "reward {}", last.total_reward);
        assert!(last.done);
    }

    #[test]
    fn same_seed_same_first_observation() {
        let mut a = Env::new("packing-boxes-pairs-seen-colors", Split::Test).unwrap();
        let mut b = Env::new("packing-boxes-pairs-seen-colors", Split::Test).unwrap();
        assert_eq!(a.reset(10003).unwrap(), b.reset(10003).unwrap());
        assert_eq!(a.instruction(), b.instruction());
    }

    /// A push task steps with its own primitive (the blade), as `run_episode` does: the expert's
    /// pushes solve the episode through `Env` too.
    #[test]
    fn a_push_task_steps_with_the_push() {
        let mut env = Env::new("separating-piles-seen-colors", Split::Test).unwrap();
        env.reset(10001).unwrap();
        let mut total = 0.0;
        for _ in 0..env.task().max_steps() {
            let Some(a) = env.oracle_action() else { break };
            let out = env.step(&a);
            total = out.total_reward;
            if out.done {
                break;
            }
        }
        assert!(total > 0.99, "reward {total}");
    }

    /// Reading the reward changes nothing: `reward()` and `score(&world)` may be called any
    /// number of times between steps.
    #[test]
    fn reading_the_reward_is_free_of_side_effects() {
        let mut env = Env::new("towers-of-hanoi-seq-seen-colors", Split::Test).unwrap();
        env.reset(10001).unwrap();
        let a = env.oracle_action().unwrap();
        let out = env.step(&a);
        let (task, world) = (env.task(), env.world());
        for _ in 0..3 {
            assert_eq!(task.reward(), out.total_reward);
            assert_eq!(task.score(world), out.total_reward);
        }
        let instruction = env.instruction();
        let b = env.oracle_action().unwrap();
        let next = env.step(&b);
        assert!(next.total_reward >= out.total_reward);
        assert_ne!(
            env.instruction(),
            instruction,
            "the next goal of the sequence is current"
        );
    }

    /// Through the cameras the observation changes, not the scene: the same seed gives the
    /// same first observation bit for bit, the expert's action is the top-down env's.
    #[test]
    fn camera_observations_are_deterministic_and_leave_the_expert_alone() {
        let name = "put-block-in-bowl-seen-colors";
        let mut top = Env::new(name, Split::Test).unwrap();
        let mut a = Env::new(name, Split::Test)
            .unwrap()
            .with_observation(ObservationSource::Cameras);
        let mut b = Env::new(name, Split::Test)
            .unwrap()
            .with_observation(ObservationSource::Cameras);
        assert_eq!(a.observation_source(), ObservationSource::Cameras);
        let (oa, ob, ot) = (
            a.reset(10001).unwrap(),
            b.reset(10001).unwrap(),
            top.reset(10001).unwrap(),
        );
        assert!(oa
            .height
            .iter()
            .zip(&ob.height)
            .all(|(x, y)| x.to_bits() == y.to_bits()));
        assert_eq!(oa.color, ob.color);
        assert_ne!(
            oa, ot,
            "the cameras see the scene differently from the ray casts"
        );
        assert!(
            oa.height.iter().any(|h| *h > 0.01),
            "the cameras see the objects"
        );
        let (ea, et) = (a.oracle_action().unwrap(), top.oracle_action().unwrap());
        assert_eq!(ea.pick, et.pick);
        assert_eq!(ea.place, et.place);
    }

    #[test]
    fn unknown_task_is_an_error() {
        assert!(Env::new("stack-everything", Split::Test).is_err());
    }
}
