//! The slot rule on the shipped tabletop CLIP: instructions that differ in one slot (the pick
//! colour, the bowl colour, a colour to pack, the shape) get sentence features with cosine at
//! most 0.5, so the pick network can tell what is asked.

#![cfg(feature = "train")]

use cliport::agent::CliportAgent;
use cliport::clip::ClipTokenizer;
use cliport::train::clip_slots::{slot_cosines, SLOT_RULE_MAX_COSINE};

#[test]
fn the_shipped_clip_keeps_every_slot_of_an_instruction() {
    let weights = cliport::bundle::default_bundle()
        .unwrap()
        .expect("the shipped bundle");
    let (agent, _) =
        CliportAgent::load(&weights.join(cliport::bundle::BUNDLE_WEIGHTS), None).unwrap();
    let clip = agent.model().attention.semantic().clip();
    let rows = slot_cosines(clip, &ClipTokenizer::bundled().unwrap()).unwrap();
    assert_eq!(rows.len(), 4);
    for r in &rows {
        eprintln!(
            "{}: {} pairs, cosine mean {:.3}, max {:.3} ({:?})",
            r.slot, r.pairs, r.mean, r.max, r.worst
        );
    }
    for r in &rows {
        assert!(
            r.max <= SLOT_RULE_MAX_COSINE,
            "{}: cosine {:.3} for {:?}",
            r.slot,
            r.max,
            r.worst
        );
    }
}
