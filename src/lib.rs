//! CLIPort — the language-conditioned pick-and-place agent — as one Rust library.
//!
//! Modules follow the episode loop: [`sim`] (rapier world) → [`render`] (observation) →
//! [`agent`] (action) → back into [`sim`]; [`tasks`] define scenes, language and rewards;
//! [`episode`] is the loop itself.

pub mod agent;
pub mod checkpoint;
pub mod clip;
pub mod data;
pub mod episode;
pub mod eval;
pub mod model;
pub mod render;
pub mod sim;
pub mod tasks;
pub mod train;
pub mod viz;
