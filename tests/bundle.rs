//! The shipped bundle end to end: `weights/tabletop-fast` is complete and small, loads offline,
//! and solves one short test-split episode of each task on a fixed seed.
//!
//! The seeds are not hand-picked scenes: for each task it is the first seed of the test split
//! (10001, 10003, …) whose episode the bundle solves within the step budget below, found with
//! `cliport eval --agent cliport --split test --episodes 100 --json …` (the MANIFEST gives the
//! success rates). A change to the model, the simulator or the scene generator that loses
//! these episodes fails the test.

use cliport::agent::Agent;
use cliport::episode::{run_episode, EpisodeOptions, Policy};
use cliport::eval::{build_agent, AgentSpec, DEFAULT_BUNDLE};
use cliport::tasks::{make_task_in, Split};
use std::path::PathBuf;

/// (task, test seed, step budget).
const SOLVED: &[(&str, u64, usize)] = &[
    ("packing-boxes-pairs-seen-colors", 10001, 8),
    ("packing-boxes-pairs-unseen-colors", 10001, 8),
    ("put-block-in-bowl-seen-colors", 10001, 8),
    ("put-block-in-bowl-unseen-colors", 10001, 8),
    ("packing-shapes", 10001, 1),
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
    let manifest = std::fs::read_to_string(dir.join("MANIFEST")).unwrap();
    for says in [
        "cliport pretrain-clip",
        "cliport demos",
        "cliport train",
        "cliport export",
        "cliport eval",
    ] {
        assert!(manifest.contains(says), "the MANIFEST lacks `{says}`");
    }
}

#[test]
fn the_bundle_solves_a_short_episode_of_each_task() {
    let mut agent = bundle_agent();
    let mut failed = Vec::new();
    for &(name, seed, steps) in SOLVED {
        let mut task = make_task_in(name, Split::Test).unwrap();
        let opts = EpisodeOptions {
            max_steps: Some(steps),
            template: None,
        };
        let r = run_episode(
            task.as_mut(),
            seed,
            Policy::Agent(agent.as_mut()),
            &opts,
            &mut |_, _| {},
        )
        .unwrap();
        if !r.success {
            failed.push(format!(
                "{name} seed {seed}: reward {:.3} after {} steps",
                r.total_reward, r.steps
            ));
        }
    }
    assert!(failed.is_empty(), "not solved: {failed:?}");
}
