//! Which motion primitive an action drives: suction pick-and-place or spatula push.

use super::suction::PrimitiveOutcome;
use super::world::World;
use crate::vocab::Pose;
use serde::Deserialize;

/// The motion primitive of a task (spec §5.3, §5.5); an action's pick and place poses are the
/// push's start and end for [`Primitive::Push`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Primitive {
    /// Suction pick-and-place ([`World::pick_place`]).
    #[default]
    Suction,
    /// Spatula push ([`World::push`]).
    Push,
}

impl World {
    /// Carries out one action with `primitive`.
    pub fn act(&mut self, primitive: Primitive, pick: &Pose, place: &Pose) -> PrimitiveOutcome {
        match primitive {
            Primitive::Suction => self.pick_place(pick, place),
            Primitive::Push => self.push(pick, place),
        }
    }
}
