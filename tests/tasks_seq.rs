//! The step-by-step families (stack-block-pyramid-seq, towers-of-hanoi-seq, assembling-kits-seq):
//! reward 0 on the initial scene and 1 once the expert is done, one instruction per goal whose
//! slot values fill the task's template, requested slots, and the families' own facts.

use cliport::episode::apply_action;
use cliport::episode::{
    run_episode_with, run_prepared_episode, EpisodeOptions, Policy, StepRecord,
};
use cliport::sim::{ObjectKind, World};
use cliport::tasks::{fill_template, make_task, make_task_in, Slots, Split, Task};

const SEQ_TASKS: [&str; 6] = [
    "stack-block-pyramid-seq-seen-colors",
    "stack-block-pyramid-seq-unseen-colors",
    "towers-of-hanoi-seq-seen-colors",
    "towers-of-hanoi-seq-unseen-colors",
    "assembling-kits-seq-seen-colors",
    "assembling-kits-seq-unseen-colors",
];

fn expert_episode(task: &mut dyn Task, seed: u64) -> (Vec<StepRecord>, f64) {
    let mut steps = Vec::new();
    let r = run_episode_with(
        task,
        seed,
        Policy::Oracle,
        &EpisodeOptions::default(),
        &mut |s, _| steps.push(s.clone()),
    )
    .unwrap();
    (steps, r.total_reward)
}

#[test]
fn reward_is_zero_at_reset_and_one_when_the_expert_is_done() {
    for name in SEQ_TASKS {
        for (split, seed) in [(Split::Train, 4), (Split::Test, 10011)] {
            let mut t = make_task_in(name, split).unwrap();
            let mut w = World::new();
            t.reset(&mut w, seed).unwrap();
            assert_eq!(t.score(&w), 0.0, "{name} {seed}: initial scene");
            let (steps, total) = expert_episode(t.as_mut(), seed);
            assert!((total - 1.0).abs() < 1e-9, "{name} {seed}: {total}");
            // Partial credit grows by one goal's weight per expert step.
            let per_goal = 1.0 / steps.len() as f64;
            for (k, s) in steps.iter().enumerate() {
                assert!(
                    (s.reward - per_goal * (k + 1) as f64).abs() < 1e-9,
                    "{name} {seed} step {k}: {}",
                    s.reward
                );
            }
            assert_eq!(t.instruction(), make_task(name).unwrap().instruction_done());
        }
    }
}

/// The completed string of a task, through its first goal's bookkeeping ending.
trait Done {
    fn instruction_done(&self) -> String;
}

impl Done for Box<dyn Task> {
    fn instruction_done(&self) -> String {
        let v = cliport::tasks::variant(self.name()).unwrap();
        v.completed.clone()
    }
}

#[test]
fn each_goal_has_its_own_instruction_filled_from_the_slots() {
    for name in SEQ_TASKS {
        let mut t = make_task_in(name, Split::Test).unwrap();
        let template = t.default_template();
        let (steps, _) = expert_episode(t.as_mut(), 10003);
        let mut seen = std::collections::BTreeSet::new();
        for s in &steps {
            seen.insert(s.instruction.clone());
        }
        assert!(seen.len() >= 4, "{name}: {seen:?}");
        // Replaying the goals: slots() follow the current goal.
        let mut t = make_task_in(name, Split::Test).unwrap();
        let mut w = World::new();
        t.reset(&mut w, 10003).unwrap();
        for s in &steps {
            assert_eq!(fill_template(&template, &t.slots()).unwrap(), s.instruction);
            assert_eq!(t.instruction(), s.instruction);
            let a = t.oracle(&w).unwrap();
            apply_action(t.as_mut(), &mut w, &a);
        }
    }
}

#[test]
fn pyramid_instructions_follow_the_original() {
    let mut t = make_task_in("stack-block-pyramid-seq-seen-colors", Split::Test).unwrap();
    let (steps, _) = expert_episode(t.as_mut(), 10001);
    let c: Vec<String> = steps
        .iter()
        .map(|s| {
            s.instruction
                .trim_start_matches("put the ")
                .split(' ')
                .next()
                .unwrap()
                .to_string()
        })
        .collect();
    let want = [
        format!("put the {} block on the lightest brown block", c[0]),
        format!("put the {} block on the middle brown block", c[1]),
        format!("put the {} block on the darkest brown block", c[2]),
        format!("put the {} block on the {} and {} blocks", c[3], c[0], c[1]),
        format!("put the {} block on the {} and {} blocks", c[4], c[1], c[2]),
        format!("put the {} block on the {} and {} blocks", c[5], c[3], c[4]),
    ];
    let got: Vec<&str> = steps.iter().map(|s| s.instruction.as_str()).collect();
    assert_eq!(got, want);
    let distinct: std::collections::BTreeSet<_> = c.iter().collect();
    assert_eq!(distinct.len(), 6);
}

#[test]
fn hanoi_rings_stay_on_the_rods() {
    let mut t = make_task_in("towers-of-hanoi-seq-unseen-colors", Split::Test).unwrap();
    let mut w = World::new();
    t.reset(&mut w, 10005).unwrap();
    let rings: Vec<_> = w
        .objects()
        .into_iter()
        .filter(|&id| matches!(w.kind(id), Some(ObjectKind::Ring { .. })))
        .collect();
    assert_eq!(rings.len(), 3);
    let first = w.pose(rings[0]).position;
    // Spawned on the first rod, smallest on top, all settled onto the plate.
    for &r in &rings {
        let p = w.pose(r).position;
        assert!((p[0] - first[0]).hypot(p[1] - first[1]) < 0.01, "{p:?}");
    }
    assert!(w.pose(rings[0]).position[2] > w.pose(rings[1]).position[2]);
    assert!(w.pose(rings[1]).position[2] > w.pose(rings[2]).position[2]);
    assert!((w.pose(rings[2]).position[2] - 0.015).abs() < 0.002);
    let r = run_prepared_episode(
        t.as_mut(),
        &mut w,
        10005,
        Policy::Oracle,
        &EpisodeOptions::default(),
        &mut |_, _| {},
    )
    .unwrap();
    assert!(r.success);
    // All three on the last rod, largest at the bottom, 1 cm apart.
    let last = w.pose(rings[2]).position;
    for (k, &id) in rings.iter().enumerate() {
        let p = w.pose(id).position;
        assert!((p[0] - last[0]).hypot(p[1] - last[1]) < 0.01, "{p:?}");
        assert!(
            (p[2] - (0.015 + 0.01 * (2 - k) as f64)).abs() < 0.002,
            "{p:?}"
        );
    }
}

#[test]
fn kits_have_a_hole_per_piece_and_test_shapes_outside_training() {
    for (split, seed, range) in [(Split::Train, 2, 0..14), (Split::Test, 10001, 14..20)] {
        let mut t = make_task_in("assembling-kits-seq-seen-colors", split).unwrap();
        let mut w = World::new();
        t.reset(&mut w, seed).unwrap();
        let (mut holes, mut pieces) = (Vec::new(), Vec::new());
        for id in w.objects() {
            if let Some(ObjectKind::KitShape { shape, .. }) = w.kind(id) {
                assert!(range.contains(shape), "{split}: shape {shape}");
                if w.is_fixed(id) {
                    holes.push(*shape);
                } else {
                    pieces.push(*shape);
                }
            }
        }
        assert_eq!(holes.len(), 5);
        assert_eq!(holes, pieces);
        assert_eq!(t.max_steps(), 5, "no spare attempts");
    }
}

#[test]
fn requests_shape_the_first_goal_and_bad_ones_warn() {
    let mut w = World::new();
    let mut t = make_task("stack-block-pyramid-seq-seen-colors").unwrap();
    let req: Slots = [
        ("pick_color".to_string(), "gray".to_string()),
        ("place".to_string(), "the lightest brown block".to_string()),
    ]
    .into();
    let warnings = t.reset_with(&mut w, 10001, &req).unwrap();
    assert!(warnings.is_empty(), "{warnings:?}");
    assert_eq!(
        t.instruction(),
        "put the gray block on the lightest brown block"
    );
    let req: Slots = [("pick_color".to_string(), "gold".to_string())].into();
    let warnings = t.reset_with(&mut w, 10001, &req).unwrap();
    assert!(warnings.iter().any(|w| w.contains("gold")), "{warnings:?}");

    let mut t = make_task("towers-of-hanoi-seq-seen-colors").unwrap();
    let req: Slots = [
        ("pick_color".to_string(), "pink".to_string()),
        ("place".to_string(), "middle of the stand".to_string()),
    ]
    .into();
    let warnings = t.reset_with(&mut w, 10001, &req).unwrap();
    assert!(warnings.iter().any(|w| w.contains("pink")), "{warnings:?}");
    assert!(
        warnings.iter().any(|w| w.contains("first move")),
        "{warnings:?}"
    );
    assert_eq!(
        t.instruction(),
        "move the pink ring to the darker brown side"
    );

    let mut t = make_task("assembling-kits-seq-unseen-colors").unwrap();
    let req: Slots = [
        ("pick_color".to_string(), "white".to_string()),
        ("shape".to_string(), "heart".to_string()),
    ]
    .into();
    let warnings = t.reset_with(&mut w, 10001, &req).unwrap();
    assert!(warnings.is_empty(), "{warnings:?}");
    assert!(
        t.instruction().starts_with("put the white heart in the "),
        "{}",
        t.instruction()
    );
    let r = run_prepared_episode(
        t.as_mut(),
        &mut w,
        10001,
        Policy::Oracle,
        &EpisodeOptions::default(),
        &mut |_, _| {},
    )
    .unwrap();
    assert!(r.success, "{r:?}");
    let req: Slots = [("shape".to_string(), "spoon".to_string())].into();
    let warnings = t.reset_with(&mut w, 10001, &req).unwrap();
    assert!(warnings.iter().any(|w| w.contains("spoon")), "{warnings:?}");
}

#[test]
fn instructions_find_the_step_by_step_tasks() {
    use cliport::tasks::ground_instruction;
    for (text, task) in [
        (
            "put the green block on the lightest brown block",
            "stack-block-pyramid-seq-seen-colors",
        ),
        (
            "move the red ring to the middle of the stand",
            "towers-of-hanoi-seq-seen-colors",
        ),
        (
            "move the pink ring to the darker brown side",
            "towers-of-hanoi-seq-unseen-colors",
        ),
        (
            "put the red square in the right square hole",
            "assembling-kits-seq-seen-colors",
        ),
    ] {
        let g = ground_instruction(text, None).unwrap();
        assert_eq!(g.task, task, "{text}");
        assert!(g.warnings.is_empty(), "{text}: {:?}", g.warnings);
    }
}
