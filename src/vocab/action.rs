//! The pick-and-place action (spec `tasks.md` §4).

use super::{Pixel, Pose, RotIndex};
use serde::{Deserialize, Serialize};

/// One pick and one place. `pick_px`/`place_px` are heightmap cells of the observation;
/// `rot` is θ among its rotation set, and the place pose carries a yaw of −θ.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Action {
    pub pick: Pose,
    pub place: Pose,
    pub pick_px: Pixel,
    pub place_px: Pixel,
    pub rot: RotIndex,
    /// The policy's probability of its pick (1.0 for the scripted expert).
    pub pick_confidence: f32,
    /// The policy's probability of its place (1.0 for the scripted expert).
    pub place_confidence: f32,
}
