//! The vocabulary every layer speaks: poses, heightmap pixels, observations, actions and the one
//! rotation convention. It imports nothing of the crate; everything else imports it.

mod action;
mod observation;
mod pixel;
mod pose;
mod rotation;

pub use action::Action;
pub use observation::{Observation, OBS_CHANNELS};
pub use pixel::{pixel_to_world, world_to_pixel, Pixel, BOUNDS, OBS_H, OBS_W, PIXEL_SIZE};
pub use pose::Pose;
pub use rotation::{RotIndex, Rotations};
