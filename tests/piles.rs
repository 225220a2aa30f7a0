//! separating-piles and the spatula push: the push moves a pile, a pile stays put and in one
//! piece over 1000 physics steps, reward 0 at reset and 1 once the expert is done.

use cliport::episode::{run_episode, EpisodeOptions, Policy};
use cliport::sim::{ObjectKind, Primitive, World};
use cliport::tasks::{make_task, make_task_in, Slots, Split};
use cliport::vocab::Pose;

const PILES: [&str; 2] = [
    "separating-piles-seen-colors",
    "separating-piles-unseen-colors",
];

fn blocks(w: &World) -> Vec<cliport::sim::ObjectId> {
    w.objects()
        .into_iter()
        .filter(|&id| matches!(w.kind(id), Some(ObjectKind::Block { .. })))
        .collect()
}

#[test]
fn a_push_moves_the_blocks_in_its_path_and_only_those() {
    let mut w = World::new();
    let size = [0.01; 3];
    // A row of blocks across the push path at x = 0.45, and one well aside.
    let row: Vec<_> = (0..3)
        .map(|k| {
            w.add_block(
                size,
                Pose::from_yaw([0.45, -0.01 + 0.01 * k as f64, 0.005], 0.0),
                [255, 0, 0],
                0.001,
            )
        })
        .collect();
    let aside = w.add_block(
        size,
        Pose::from_yaw([0.5, 0.2, 0.005], 0.0),
        [0, 0, 255],
        0.001,
    );
    w.settle();
    let before = w.pose(aside);
    // Push along +x from the row to x = 0.65: the blade stops 5 cm short, at 0.60.
    let out = w.act(
        Primitive::Push,
        &Pose::from_yaw([0.45, 0.0, 0.0], 0.0),
        &Pose::from_yaw([0.65, 0.0, 0.0], 0.0),
    );
    assert_eq!(
        out.picked,
        Some(row[1]),
        "the push is aimed at the middle block"
    );
    for &b in &row {
        let p = w.pose(b).position;
        assert!(
            p[0] > 0.58 && p[0] < 0.63,
            "pushed to the blade's end: {p:?}"
        );
        assert!(p[2] < 0.01, "still on the table: {p:?}");
    }
    let moved = w.pose(aside).position;
    let d = (moved[0] - before.position[0]).hypot(moved[1] - before.position[1]);
    assert!(d < 1e-4, "untouched: moved {d} m");
    assert!(
        w.tool_pose().position[2] > 0.3,
        "the spatula is lifted away"
    );
}

#[test]
fn a_pile_neither_moves_nor_explodes_over_1000_steps() {
    for name in PILES {
        let mut t = make_task_in(name, Split::Test).unwrap();
        let mut w = World::new();
        t.reset(&mut w, 10001).unwrap();
        let ids = blocks(&w);
        assert_eq!(ids.len(), 50);
        let start: Vec<_> = ids.iter().map(|&id| w.pose(id).position).collect();
        for _ in 0..1000 {
            w.step();
        }
        for (k, &id) in ids.iter().enumerate() {
            let p = w.pose(id).position;
            let d = (p[0] - start[k][0]).hypot(p[1] - start[k][1]);
            assert!(
                d < 0.002 && p[2] > 0.0 && p[2] < 0.011,
                "{name}: {p:?} from {:?}",
                start[k]
            );
            assert!(w.speed(id) < 0.01);
        }
    }
}

#[test]
fn reward_is_zero_at_reset_and_one_when_the_expert_is_done() {
    for name in PILES {
        for (split, seed) in [(Split::Train, 6), (Split::Test, 10007)] {
            let mut t = make_task_in(name, split).unwrap();
            assert_eq!(t.primitive(), Primitive::Push);
            let mut w = World::new();
            t.reset(&mut w, seed).unwrap();
            // The pile starts between the squares, not in the target one (at most a few blocks).
            assert!(t.score(&w) < 0.2, "{name} {seed}");
            let r =
                run_episode(t.as_mut(), seed, Policy::Oracle, &EpisodeOptions::default()).unwrap();
            assert!(r.success, "{name} {seed}: {}", r.total_reward);
            assert_eq!(r.missed_picks, 0);
        }
    }
}

#[test]
fn requested_colours_and_bad_ones() {
    let mut t = make_task("separating-piles-seen-colors").unwrap();
    let mut w = World::new();
    let req: Slots = [
        ("block_color".to_string(), "yellow".to_string()),
        ("square_color".to_string(), "blue".to_string()),
    ]
    .into();
    let warnings = t.reset_with(&mut w, 10001, &req).unwrap();
    assert!(warnings.is_empty(), "{warnings:?}");
    assert_eq!(
        t.instruction(),
        "push the pile of yellow blocks into the blue square"
    );
    let zones = w
        .objects()
        .into_iter()
        .filter(|&id| matches!(w.kind(id), Some(ObjectKind::Zone { .. })))
        .count();
    assert_eq!(zones, 2);
    let req: Slots = [("square_color".to_string(), "plaid".to_string())].into();
    let warnings = t.reset_with(&mut w, 10001, &req).unwrap();
    assert!(warnings.iter().any(|w| w.contains("plaid")), "{warnings:?}");
    let g = cliport::tasks::ground_instruction(
        "push the pile of pink blocks into the white square",
        None,
    )
    .unwrap();
    assert_eq!(g.task, "separating-piles-unseen-colors");
}
