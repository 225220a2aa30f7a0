//! CLIPort — the language-conditioned pick-and-place agent — as one Rust library.
//!
//! Modules follow the episode loop: [`sim`] (rapier world) → [`render`] (observation) →
//! [`agent`] (action) → back into [`sim`]; [`tasks`] define scenes, language and rewards;
//! [`episode`] is the loop itself, [`env`] the same world as a step-wise environment.
//!
//! ```
//! use cliport::{Env, Split};
//!
//! let mut env = Env::new("packing-boxes-pairs-seen-colors", Split::Test)?;
//! let obs = env.reset(10001)?; // 320×160 colour + height maps
//! assert_eq!(obs.height.len(), 320 * 160);
//! println!("goal: {}", env.instruction());
//! // Any `Agent` (e.g. `cliport::CliportAgent::load(path, None)`) maps (obs, instruction) to an
//! // `Action`; here the scripted expert acts.
//! let action = env.oracle_action().expect("something to pick");
//! let out = env.step(&action);
//! assert!(out.reward > 0.0);
//! # Ok::<(), cliport::tasks::TaskError>(())
//! ```

#![deny(unsafe_op_in_unsafe_fn)]

pub mod agent;
pub mod allocator;
pub mod atomic_file;
pub mod bundle;
pub mod cameras;
pub mod checkpoint;
pub mod clip;
pub mod data;
#[cfg(feature = "diagnostics")]
pub mod diagnostics;
pub mod env;
pub mod episode;
mod error;
#[cfg(feature = "eval")]
pub mod eval;
pub mod model;
pub mod nn;
pub mod prelude;
pub mod render;
pub mod sim;
pub mod tasks;
pub mod threads;
#[cfg(feature = "train")]
pub mod train;
#[cfg(feature = "pictures")]
pub mod viz;
pub mod vocab;

pub use agent::{Agent, CliportAgent};
pub use env::{Env, StepOutcome};
pub use error::{Error, Result};
pub use tasks::{Split, Task};
pub use vocab::{Action, Observation, Pixel, Pose, RotIndex, Rotations};
