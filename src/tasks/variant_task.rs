//! [`VariantTask`]: a task variant (toml data) driving its family's scene builder.

use super::config::VariantConfig;
use super::families::{builder_for, SceneBuilder, SceneContext};
use super::goal::Progress;
use super::oracle::expert_action;
use super::{Slots, Split, Task, TaskError};
use crate::sim::{ObjectId, World};
use crate::vocab::Action;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Attempts at building a scene before reset gives up (each with fresh draws from the stream).
const SCENE_ATTEMPTS: usize = 50;

/// A task variant: the [`Task`] every `make_task` returns.
pub struct VariantTask {
    config: VariantConfig,
    builder: Box<dyn SceneBuilder>,
    split: Option<Split>,
    rng: ChaCha8Rng,
    progress: Progress,
    slots: Slots,
    max_steps: usize,
}

impl VariantTask {
    pub fn new(config: VariantConfig) -> Result<Self, TaskError> {
        let builder = builder_for(&config)?;
        let max_steps = config.max_steps.base;
        Ok(Self {
            config,
            builder,
            split: None,
            rng: ChaCha8Rng::seed_from_u64(0),
            progress: Progress::default(),
            slots: Slots::new(),
            max_steps,
        })
    }

    pub fn config(&self) -> &VariantConfig {
        &self.config
    }

    /// The goal bookkeeping (current goal, cumulative reward).
    pub fn progress(&self) -> &Progress {
        &self.progress
    }
}

impl Task for VariantTask {
    fn name(&self) -> &str {
        &self.config.name
    }

    fn reset_with(
        &mut self,
        world: &mut World,
        seed: u64,
        slots: &Slots,
    ) -> Result<Vec<String>, TaskError> {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        let split = self.split.unwrap_or_else(|| Split::of_seed(seed));
        let ctx = SceneContext {
            variant: &self.config,
            split,
            request: slots,
        };
        let mut last = String::new();
        for _ in 0..SCENE_ATTEMPTS {
            *world = World::new();
            match self.builder.build(world, &mut self.rng, &ctx) {
                Ok(scene) => {
                    world.settle();
                    self.max_steps = self.config.max_steps.for_objects(scene.goal_objects);
                    self.slots = scene.slots;
                    self.progress = Progress::new(scene.goals, &self.config.completed);
                    return Ok(scene.warnings);
                }
                Err(reason) => last = reason,
            }
        }
        Err(TaskError::Scene {
            task: self.config.name.clone(),
            seed,
            reason: last,
        })
    }

    fn instruction(&self) -> String {
        self.progress.instruction()
    }

    fn slots(&self) -> Slots {
        // Step-by-step tasks: the current goal's values (the scene's once every goal is done).
        match self.progress.current() {
            Some(goal) if !goal.slots.is_empty() => {
                let mut s = self.slots.clone();
                s.extend(goal.slots.clone());
                s
            }
            _ => self.slots.clone(),
        }
    }

    fn default_template(&self) -> String {
        self.config.template.clone()
    }

    fn after_action(&mut self, world: &World) -> f64 {
        self.progress.update(world)
    }

    fn reward(&self) -> f64 {
        self.progress.total()
    }

    fn score(&self, world: &World) -> f64 {
        self.progress.score(world)
    }

    fn done(&self) -> bool {
        self.progress.done()
    }

    fn oracle(&mut self, world: &World) -> Option<Action> {
        let goal = self.progress.current()?;
        let action = expert_action(goal, world, &mut self.rng);
        if action.is_none() {
            self.progress.clear();
        }
        action
    }

    fn pending_goal_objects(&self, world: &World) -> Vec<ObjectId> {
        self.progress
            .current()
            .map(|goal| goal.pending_objects(world))
            .unwrap_or_default()
    }

    fn max_steps(&self) -> usize {
        self.max_steps
    }

    fn primitive(&self) -> crate::sim::Primitive {
        self.config.primitive
    }

    fn set_split(&mut self, split: Option<Split>) {
        self.split = split;
    }
}
