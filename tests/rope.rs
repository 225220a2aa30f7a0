//! align-rope and the rope: the beads stay joined and at rest, the expert's moves drag the rope
//! without breaking it, reward 0 at reset and the expert's score.

use cliport::episode::apply_action;
use cliport::sim::{ObjectId, ObjectKind, World};
use cliport::tasks::{make_task_in, Split};

fn beads(w: &World) -> Vec<ObjectId> {
    w.objects()
        .into_iter()
        .filter(|&id| matches!(w.kind(id), Some(ObjectKind::Bead)))
        .collect()
}

/// Largest distance between neighbouring bead centres.
fn max_gap(w: &World, ids: &[ObjectId]) -> f64 {
    ids.windows(2)
        .map(|p| {
            let (a, b) = (w.pose(p[0]).position, w.pose(p[1]).position);
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max)
}

fn in_workspace(w: &World, ids: &[ObjectId]) -> bool {
    ids.iter().all(|&id| {
        let p = w.pose(id).position;
        p[0] > 0.2 && p[0] < 0.8 && p[1] > -0.55 && p[1] < 0.55 && p[2] > -0.001 && p[2] < 0.05
    })
}

#[test]
fn the_rope_stays_joined_and_still_over_1000_steps() {
    let mut t = make_task_in("align-rope", Split::Test).unwrap();
    let mut w = World::new();
    t.reset(&mut w, 10001).unwrap();
    let ids = beads(&w);
    assert_eq!(ids.len(), 20);
    assert!(max_gap(&w, &ids) < 0.02, "gap {}", max_gap(&w, &ids));
    assert!(in_workspace(&w, &ids));
    let start: Vec<_> = ids.iter().map(|&id| w.pose(id).position).collect();
    for _ in 0..1000 {
        w.step();
    }
    for (k, &id) in ids.iter().enumerate() {
        let p = w.pose(id).position;
        let d = (p[0] - start[k][0]).hypot(p[1] - start[k][1]);
        assert!(d < 0.005, "bead {k} moved {d} m at rest");
        assert!(w.speed(id) < 0.01);
    }
    assert!(max_gap(&w, &ids) < 0.02);
}

#[test]
fn expert_moves_keep_the_rope_joined() {
    let mut t = make_task_in("align-rope", Split::Test).unwrap();
    for seed in [10001, 10003] {
        let mut w = World::new();
        t.reset(&mut w, seed).unwrap();
        assert_eq!(t.score(&w), 0.0, "{seed}: initial scene");
        let ids = beads(&w);
        let mut total = 0.0;
        for step in 0..t.max_steps() {
            if t.done() {
                break;
            }
            let Some(a) = t.oracle(&w) else { break };
            total = apply_action(t.as_mut(), &mut w, &a).total_reward;
            assert!(
                max_gap(&w, &ids) < 0.02,
                "{seed} step {step}: the rope tore"
            );
            assert!(
                in_workspace(&w, &ids),
                "{seed} step {step}: a bead flew off"
            );
        }
        assert!(total > 0.99, "{seed}: the expert scored {total}");
    }
}

#[test]
fn directions_follow_the_original_and_bad_ones_warn() {
    use cliport::tasks::Slots;
    let mut t = cliport::tasks::make_task("align-rope").unwrap();
    let mut w = World::new();
    let req: Slots = [(
        "direction".to_string(),
        "back right corner to back left corner".to_string(),
    )]
    .into();
    assert!(t.reset_with(&mut w, 10001, &req).unwrap().is_empty());
    assert_eq!(
        t.instruction(),
        "align the rope from back right corner to back left corner"
    );
    let req: Slots = [("direction".to_string(), "left to right".to_string())].into();
    let warnings = t.reset_with(&mut w, 10001, &req).unwrap();
    assert!(
        warnings.iter().any(|w| w.contains("left to right")),
        "{warnings:?}"
    );
    let g = cliport::tasks::ground_instruction(
        "align the rope from front left tip to front right tip",
        None,
    )
    .unwrap();
    assert_eq!(g.task, "align-rope");
    assert!(g.warnings.is_empty());
    assert_eq!(t.max_steps(), 20);
}
