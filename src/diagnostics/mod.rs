//! Measurement for the tests, benches and `cliport bench` (feature `diagnostics`): tensor
//! distances for parity, process CPU time and memory, per-stage act() profiles, multiply-add
//! counts (from [`crate::nn::work`]), CLIP timings. Nothing here changes what the model computes.

pub mod clip_bench;
pub mod process;
pub mod stages;

pub use stages::{profile_decide, StageMacs, StageTimes};
