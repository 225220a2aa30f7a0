//! CLIPort — the language-conditioned pick-and-place agent — as one Rust library.
//!
//! Modules follow the episode loop: [`sim`] (rapier world) → [`render`] (observation) →
//! [`agent`] (action) → back into [`sim`]; [`tasks`] define scenes, language and rewards.

pub mod agent;
pub mod checkpoint;
pub mod clip;
pub mod model;
pub mod render;
