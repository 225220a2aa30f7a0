//! A test agent: always the same action, a pick on the empty table corner (it holds nothing)
//! with the pick pixel and rotation a test chooses, so tests can tell actions apart.

use super::{Agent, AgentError};
use crate::vocab::{Action, Pose};
use crate::vocab::{Observation, Pixel, RotIndex};

pub(crate) struct Fixed {
    pub pick: Pixel,
    pub rot: RotIndex,
}

impl Agent for Fixed {
    fn name(&self) -> &str {
        "fixed"
    }
    fn act(&mut self, _: &Observation, _: &str) -> Result<Action, AgentError> {
        let pose = Pose::from_yaw([0.26, -0.49, 0.0], 0.0);
        Ok(Action {
            pick: pose,
            place: pose,
            pick_px: self.pick,
            place_px: Pixel::new(5, 5),
            rot: self.rot,
            pick_confidence: 1.0,
            place_confidence: 1.0,
        })
    }
}
