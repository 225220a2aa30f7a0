//! Observations of the tabletop: the top-down colour and height maps (spec `tasks.md` §3),
//! pixel ↔ world conversion, and pictures for people.

mod observation;
mod pixel;

pub use observation::{Observation, OBS_CHANNELS};
pub use pixel::{pixel_to_world, world_to_pixel, Pixel, BOUNDS, OBS_H, OBS_W, PIXEL_SIZE};
