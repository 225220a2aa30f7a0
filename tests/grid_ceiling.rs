//! What the shipped bundle's grid allows: a model that always chose the expert's cells.
//!
//! The `fast` preset sees the observation subsampled 2× (6.25 mm cells) and places with 12
//! rotations (30° apart), not the original's 3.125 mm and 36. Here the scripted expert acts,
//! but each of its actions is snapped to what such a network can output: its training labels
//! (`train::sample`'s pixel rounding and rotation label) on the model's grid, turned back into
//! an action by the agent's own mapping (`agent::decision_to_action`, with the observed height
//! at each cell). If the packing tasks
//! stayed solvable like this, the bundle's scores are limited by what it learned, not by the
//! grid it acts on. A much coarser grid shows that the test can tell: it loses packing.

use cliport::agent::decision_to_action;
use cliport::model::input_grid::{to_model, to_observation};
use cliport::model::Decision;
use cliport::vocab::Action;
use cliport::vocab::{world_to_pixel, Observation};
use cliport::Rotations;
use cliport::{Env, Split};
use std::path::PathBuf;

/// The expert's action as a network on (`stride`, `n_rot`) would output it: the training
/// labels of the action (its pixels and rotation label), on the model's grid, then the
/// agent's own mapping of a decision back to the observation and to poses.
fn snapped(a: &Action, obs: &Observation, stride: usize, n_rot: usize) -> Action {
    let cell = |p: &cliport::Pose| {
        let label = world_to_pixel(p.position[0], p.position[1]);
        to_observation(to_model(label, stride), stride)
    };
    let d = Decision {
        pick: cell(&a.pick),
        place: cell(&a.place),
        rot: Rotations::new(n_rot).of_pair(&a.pick, &a.place),
        pick_confidence: 1.0,
        place_confidence: 1.0,
        pick_probs: Vec::new(),
        place_map: Vec::new(),
    };
    decision_to_action(&d, obs)
}

/// Mean total reward of the snapped expert over `n` val episodes (seeds 1, 3, …).
fn snapped_expert_mean(task: &str, n: u64, stride: usize, n_rot: usize) -> f64 {
    let mut env = Env::new(task, Split::Val).expect("known task");
    let mut sum = 0.0;
    for i in 0..n {
        let mut obs = env.reset(2 * i + 1).expect("scene builds");
        let mut total = 0.0;
        while let Some(a) = env.oracle_action() {
            let out = env.step(&snapped(&a, &obs, stride, n_rot));
            total = out.total_reward;
            obs = out.obs;
            if out.done {
                break;
            }
        }
        sum += total;
    }
    sum / n as f64
}

fn bundle_grid() -> (usize, usize) {
    let file = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("weights")
        .join(cliport::eval::DEFAULT_BUNDLE)
        .join("model.safetensors");
    let cfg = cliport::model::stated_config(&file)
        .expect("the bundle's config reads")
        .expect("the bundle states its config");
    (cfg.obs_stride, cfg.n_rotations)
}

#[test]
fn the_bundles_grid_can_express_the_experts_actions() {
    let (stride, n_rot) = bundle_grid();
    assert_eq!(
        (stride, n_rot),
        (2, 12),
        "the grid this test was measured on"
    );
    // Measured (40 val episodes): 0.987 on both packing-boxes-pairs tasks, 0.992 on
    // put-block-in-bowl, 0.950 on packing-shapes (the expert unsnapped: 1.000 on all).
    for task in [
        "packing-boxes-pairs-seen-colors",
        "put-block-in-bowl-seen-colors",
        "packing-shapes",
    ] {
        let mean = snapped_expert_mean(task, 20, stride, n_rot);
        assert!(mean >= 0.9, "{task}: the snapped expert scores {mean:.3}");
    }
}

#[test]
fn a_coarse_grid_loses_packing() {
    // Measured (20 val episodes): 0.630 with 50 mm cells; 0.855 even with 25 mm cells and 4
    // rotations, as the expert re-plans after every step and corrects what it misplaced.
    let mean = snapped_expert_mean("packing-boxes-pairs-seen-colors", 20, 16, 12);
    assert!(mean < 0.8, "50 mm cells still pack at {mean:.3}");
}
