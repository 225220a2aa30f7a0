//! Demonstration episodes on disk: one safetensors file per episode ([`write_episode`], [`read_episode`]) and a
//! folder of them ([`Dataset`]). The format is described in the README ("Episode files").

pub mod augment;
mod dataset;
mod episode_file;
mod error;

pub use dataset::Dataset;
pub use episode_file::{
    episode_file_name, parse_episode, read_episode, write_episode, EpisodeData, FORMAT, MAX_STEPS,
};
pub use error::DataError;
