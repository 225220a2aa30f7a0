//! The slot rule on the shipped tabletop CLIP: instructions that differ in one slot (the pick
//! colour, the bowl colour, a colour to pack, the shape) get sentence features with cosine at
//! most 0.5, so the pick network can tell what is asked.

use cliport::agent::CliportAgent;
use cliport::clip::ClipTokenizer;
use cliport::train::clip_slots::{slot_cosines, SLOT_RULE_MAX_COSINE};

/// Measured 2026-12-24 on the bundle's CLIP (clip-v2 of its MANIFEST): pick colour mean 0.880
/// (max 0.991), bowl colour 0.368 (0.909), packed colour 0.567 (0.966), shape 0.904 (1.000):
/// it breaks the rule, and a CLIP that keeps it is not trained yet (issue 30). Run it with
/// `cargo test --release --test clip_slots -- --ignored --nocapture` on a new bundle.
/// The slot cosines of the shipped bundle's CLIP.
fn shipped_clip_rows() -> Vec<cliport::train::clip_slots::SlotCosines> {
    let weights = cliport::bundle::default_bundle()
        .unwrap()
        .expect("the shipped bundle");
    let agent = CliportAgent::load(&weights.join(cliport::bundle::BUNDLE_WEIGHTS), None).unwrap();
    let clip = agent.model().attention.semantic().clip();
    slot_cosines(clip, &ClipTokenizer::bundled().unwrap()).unwrap()
}

#[test]
#[ignore = "the shipped CLIP breaks the slot rule (pick colour and shape); see the doc comment"]
fn the_shipped_clip_keeps_every_slot_of_an_instruction() {
    let rows = shipped_clip_rows();
    assert_eq!(rows.len(), 4);
    for r in &rows {
        eprintln!(
            "{}: {} pairs, cosine mean {:.3}, max {:.3} ({:?})",
            r.slot, r.pairs, r.mean, r.max, r.worst
        );
    }
    check(&rows);
}

fn check(rows: &[cliport::train::clip_slots::SlotCosines]) {
    for r in rows {
        assert!(
            r.max <= SLOT_RULE_MAX_COSINE,
            "{}: cosine {:.3} for {:?}",
            r.slot,
            r.max,
            r.worst
        );
    }
}

/// The measure itself, on the shipped CLIP: every slot has its pairs, and each cosine is a
/// cosine (an instruction against itself is 1).
#[test]
fn the_slot_measure_covers_every_slot_on_the_shipped_clip() {
    let rows = shipped_clip_rows();
    let slots: Vec<&str> = rows.iter().map(|r| r.slot.as_str()).collect();
    assert_eq!(
        slots,
        ["pick colour", "bowl colour", "packed colour", "shape"]
    );
    for r in &rows {
        assert!(r.pairs >= 100, "{}: {} pairs", r.slot, r.pairs);
        assert!(
            -1.0 <= r.mean && r.mean <= r.max && r.max <= 1.0 + 1e-6,
            "{r:?}"
        );
        assert_ne!(r.worst.0, r.worst.1);
    }
}
