//! The shipped bundle end to end: `weights/tabletop-fast` is complete and small, loads offline,
//! and solves one short test-split episode of each task on a fixed seed.
//!
//! The seeds are not hand-picked scenes: for each task it is the first seed of the test split
//! (10001, 10003, …) whose episode the bundle solved in `cliport eval --agent cliport --split
//! test --episodes 100` (MANIFEST: solved 6 % / 4 % / 71 % / 38 % / 27 % of those episodes),
//! with a step budget one above the steps that episode took (packing-shapes allows one step).
//! A change to the model, the simulator or the scene generator that loses these episodes fails
//! the test.

use cliport::agent::Agent;
use cliport::episode::{run_episode, EpisodeOptions, Policy};
use cliport::eval::{build_agent, AgentSpec, DEFAULT_BUNDLE};
use cliport::tasks::{make_task_in, Split};
use std::path::PathBuf;

/// (task, test seed, step budget, reward the episode must reach; 1.0 = solved).
const EPISODES: &[(&str, u64, usize, f64)] = &[
    ("packing-boxes-pairs-seen-colors", 10043, 8, 1.0),
    ("packing-boxes-pairs-unseen-colors", 10011, 3, 1.0),
    ("put-block-in-bowl-seen-colors", 10001, 2, 1.0),
    ("put-block-in-bowl-unseen-colors", 10001, 2, 1.0),
    ("packing-shapes", 10001, 1, 1.0),
];

fn bundle_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("weights")
        .join(DEFAULT_BUNDLE)
}

fn bundle_agent() -> Box<dyn Agent> {
    let spec = AgentSpec::Cliport {
        weights: Some(bundle_dir()),
        checkpoint: None,
    };
    build_agent(&spec)
        .expect("the shipped bundle loads")
        .expect("a learned agent")
}

#[test]
fn the_bundle_is_complete_small_and_says_how_it_was_made() {
    let dir = bundle_dir();
    let mut total = 0;
    for f in [
        "config.json",
        "model.safetensors",
        "tokenizer.json",
        "LICENSE",
        "MANIFEST",
    ] {
        let m = std::fs::metadata(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        total += m.len();
    }
    assert!(total <= 40_000_000, "the bundle holds {total} bytes");
    // The weights file states the same network as config.json, so it loads alone too.
    let weights = dir.join("model.safetensors");
    let meta = cliport::checkpoint::read_safetensors_metadata(&weights).unwrap();
    let stated: cliport::model::ModelConfig = serde_json::from_str(
        meta.get(cliport::train::export::CONFIG_METADATA)
            .expect("the export's config in the metadata"),
    )
    .unwrap();
    let folder: cliport::model::ModelConfig =
        serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).unwrap()).unwrap();
    assert_eq!(stated, folder);
    // The library's loader, as the README calls it, builds that network.
    let agent = cliport::CliportAgent::load(&weights, None).unwrap();
    assert_eq!(agent.model().config(), &folder);
    let manifest = std::fs::read_to_string(dir.join("MANIFEST")).unwrap();
    for says in [
        "B=target/release/cliport",
        " pretrain-clip --out ",
        " demos --task ",
        " train --data ",
        " export --checkpoint ",
        " eval --agent cliport ",
    ] {
        assert!(manifest.contains(says), "the MANIFEST lacks `{says}`");
    }
}

#[test]
fn the_bundle_solves_a_short_episode_of_each_task_on_a_fixed_seed() {
    let mut agent = bundle_agent();
    let mut failed = Vec::new();
    for &(name, seed, steps, reach) in EPISODES {
        let mut task = make_task_in(name, Split::Test).unwrap();
        let opts = EpisodeOptions {
            max_steps: Some(steps),
            template: None,
            ..Default::default()
        };
        let r = run_episode(task.as_mut(), seed, Policy::Agent(agent.as_mut()), &opts).unwrap();
        let ok = if reach >= 1.0 {
            r.success
        } else {
            r.total_reward >= reach
        };
        if !ok {
            failed.push(format!(
                "{name} seed {seed}: reward {:.3} after {} steps",
                r.total_reward, r.steps
            ));
        }
    }
    assert!(failed.is_empty(), "not solved: {failed:?}");
}
