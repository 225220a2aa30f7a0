//! What a pick held, judged against the task's goal (the grounding measure of `eval` and
//! `run`): did the agent pick what the instruction names, something else, or nothing?

use super::palette;
use crate::sim::{ObjectId, ObjectKind, World};
use std::fmt;

/// What one pick held, judged against the goal as it stood before the action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PickRole {
    /// An object of the current goal not yet in its goal place (a block of a named colour still
    /// to be packed, a pick-colour block not yet in a bowl of the bowl colour, the named shape).
    Goal,
    /// Any other object: a distractor, or a goal object already in its place.
    Other,
    /// The pick held nothing (table, a fixed object, off the table).
    Nothing,
}

impl PickRole {
    /// The role of a pick that held `picked`, given the goal objects still to be placed before
    /// the action ([`crate::tasks::Task::pending_goal_objects`]).
    pub fn of(picked: Option<ObjectId>, pending: &[ObjectId]) -> Self {
        match picked {
            None => Self::Nothing,
            Some(id) if pending.contains(&id) => Self::Goal,
            Some(_) => Self::Other,
        }
    }

    /// `goal`, `other` or `nothing`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Goal => "goal",
            Self::Other => "other",
            Self::Nothing => "nothing",
        }
    }
}

impl fmt::Display for PickRole {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// An object as the instructions name it: palette colour and kind (`gray block`, `red bowl`,
/// `blue heart`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ObjectLabel {
    /// The palette name of its colour; `None` for a colour outside the palette.
    pub colour: Option<String>,
    /// `block`, `bowl`, `box`, `cuboid` or the kitting shape's name (`letter E shape`).
    pub kind: String,
}

impl ObjectLabel {
    /// The label of object `id`, if it exists in `world`.
    pub fn of(world: &World, id: ObjectId) -> Option<Self> {
        let pal = palette();
        let kind = match world.kind(id)? {
            ObjectKind::Block { .. } => "block".to_string(),
            ObjectKind::FixedCuboid { .. } => "cuboid".to_string(),
            ObjectKind::Container { .. } => "box".to_string(),
            ObjectKind::Bowl => "bowl".to_string(),
            ObjectKind::Stand => "stand".to_string(),
            ObjectKind::Ring { .. } => "ring".to_string(),
            ObjectKind::Zone { .. } | ObjectKind::Marker => "square".to_string(),
            ObjectKind::Bead => "rope".to_string(),
            ObjectKind::KitShape { shape, .. } => pal
                .shapes
                .get(*shape)
                .cloned()
                .unwrap_or_else(|| format!("kit shape {shape}")),
        };
        let colour = world
            .color(id)
            .and_then(|c| pal.name_of(c))
            .map(str::to_string);
        Some(Self { colour, kind })
    }
}

impl fmt::Display for ObjectLabel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.colour {
            Some(c) => write!(f, "{c} {}", self.kind),
            None => f.write_str(&self.kind),
        }
    }
}
