//! Tasks through the episode loop: determinism, scene contents per split, requested slot values,
//! templates, and episode files written from real episodes.

use cliport::data::{read_episode, write_episode, Dataset, EpisodeData};
use cliport::episode::{run_episode, run_episode_with, EpisodeOptions, Policy, StepRecord};
use cliport::sim::{ObjectKind, World};
use cliport::tasks::{make_task, make_task_in, palette, task_names, Slots, Split, Task};

fn record(
    task: &mut dyn Task,
    seed: u64,
    opts: &EpisodeOptions,
) -> (Vec<StepRecord>, cliport::episode::EpisodeResult) {
    let mut steps = Vec::new();
    let r = run_episode_with(task, seed, Policy::Oracle, opts, &mut |s, _| {
        steps.push(s.clone())
    })
    .unwrap();
    (steps, r)
}

#[test]
fn same_seed_gives_identical_observations_and_rewards() {
    for name in task_names() {
        let mut a = make_task(&name).unwrap();
        let mut b = make_task(&name).unwrap();
        let (sa, ra) = record(a.as_mut(), 10003, &EpisodeOptions::default());
        // A different episode in between must not matter.
        let _ = record(b.as_mut(), 10005, &EpisodeOptions::default());
        let (sb, rb) = record(b.as_mut(), 10003, &EpisodeOptions::default());
        assert_eq!(sa.len(), sb.len(), "{name}");
        for (x, y) in sa.iter().zip(&sb) {
            assert!(x.obs == y.obs, "{name}: observation {} differs", x.index);
            assert_eq!(x.action, y.action, "{name}");
            assert_eq!(x.reward, y.reward, "{name}");
            assert_eq!(x.instruction, y.instruction, "{name}");
        }
        assert_eq!(ra.rewards, rb.rewards, "{name}");
        assert!(ra.final_observation == rb.final_observation, "{name}");
        // And a different seed gives a different scene.
        let (sc, _) = record(a.as_mut(), 10007, &EpisodeOptions::default());
        assert!(
            sc[0].obs != sa[0].obs,
            "{name}: seeds 10003 and 10007 gave the same scene"
        );
    }
}

fn colours_of_rigid_blocks(world: &World) -> Vec<[u8; 3]> {
    world
        .objects()
        .into_iter()
        .filter(|&id| matches!(world.kind(id), Some(ObjectKind::Block { .. })))
        .filter_map(|id| world.color(id))
        .collect()
}

#[test]
fn unseen_variants_switch_colours_only_outside_training() {
    let pal = palette();
    let mut seen_orange_train = false;
    let mut seen_eval_goal = 0;
    for k in 0..20u64 {
        // Goal colours of the unseen variant on train seeds come from the train list.
        let mut t = make_task_in("put-block-in-bowl-unseen-colors", Split::Train).unwrap();
        let mut w = World::new();
        t.reset(&mut w, 2 * k).unwrap();
        let s = t.slots();
        let train = ["blue", "red", "green", "yellow", "brown", "gray", "cyan"];
        assert!(
            train.contains(&s["pick_color"].as_str()) && train.contains(&s["bowl_color"].as_str()),
            "{s:?}"
        );
        seen_orange_train |= s["pick_color"] == "orange";
        // On test seeds they come from the eval list.
        let mut t = make_task_in("put-block-in-bowl-unseen-colors", Split::Test).unwrap();
        t.reset(&mut w, 10001 + 2 * k).unwrap();
        let s = t.slots();
        let eval = ["blue", "red", "green", "orange", "purple", "pink", "white"];
        assert!(
            eval.contains(&s["pick_color"].as_str()) && eval.contains(&s["bowl_color"].as_str()),
            "{s:?}"
        );
        if !["blue", "red", "green"].contains(&s["pick_color"].as_str()) {
            seen_eval_goal += 1;
            let goal_rgb = pal.rgb(&s["pick_color"]).unwrap();
            assert!(colours_of_rigid_blocks(&w).contains(&goal_rgb));
        }
    }
    assert!(!seen_orange_train);
    assert!(
        seen_eval_goal > 0,
        "20 test scenes never used an eval-only colour"
    );
}

#[test]
fn packing_shapes_uses_test_shapes_outside_training() {
    let pal = palette();
    let test_names: Vec<&str> = pal.shapes[14..].iter().map(|s| s.as_str()).collect();
    let mut t = make_task("packing-shapes").unwrap();
    let mut w = World::new();
    for k in 0..10u64 {
        t.reset(&mut w, 10001 + 2 * k).unwrap();
        assert!(
            test_names.contains(&t.slots()["shape"].as_str()),
            "{:?}",
            t.slots()
        );
        assert_eq!(t.max_steps(), 1);
        t.reset(&mut w, 2 * k).unwrap();
        assert!(
            !test_names.contains(&t.slots()["shape"].as_str()),
            "{:?}",
            t.slots()
        );
        let shapes = w
            .objects()
            .into_iter()
            .filter(|&id| matches!(w.kind(id), Some(ObjectKind::KitShape { .. })))
            .count();
        assert_eq!(shapes, 5);
    }
}

#[test]
fn put_block_in_bowl_scene_follows_the_spec() {
    let mut t = make_task("put-block-in-bowl-seen-colors").unwrap();
    let mut w = World::new();
    for seed in [0u64, 2, 4, 6, 8] {
        t.reset(&mut w, seed).unwrap();
        let s = t.slots();
        assert_ne!(s["pick_color"], s["bowl_color"]);
        let goal_bowls = w
            .objects()
            .into_iter()
            .filter(|&id| matches!(w.kind(id), Some(ObjectKind::Bowl)) && w.is_fixed(id))
            .count();
        assert!((1..=3).contains(&goal_bowls));
        let pick = palette().rgb(&s["pick_color"]).unwrap();
        let goal_blocks = colours_of_rigid_blocks(&w)
            .iter()
            .filter(|c| **c == pick)
            .count();
        assert!(goal_blocks >= 1 && goal_blocks <= goal_bowls);
        assert_eq!(t.max_steps(), goal_blocks + 1);
        // Six distractors (blocks or movable bowls) unless the table ran out of room.
        let movable = w
            .objects()
            .into_iter()
            .filter(|&id| !w.is_fixed(id))
            .count();
        assert!(movable - goal_blocks <= 6);
        assert_eq!(
            t.instruction(),
            format!(
                "put the {} blocks in a {} bowl",
                s["pick_color"], s["bowl_color"]
            )
        );
    }
}

#[test]
fn requested_slots_shape_the_scene() {
    let mut t = make_task("packing-boxes-pairs-seen-colors").unwrap();
    let mut w = World::new();
    let req: Slots = [("colors".to_string(), "gray".to_string())].into();
    let warnings = t.reset_with(&mut w, 10001, &req).unwrap();
    assert!(warnings.is_empty(), "{warnings:?}");
    assert_eq!(
        t.instruction(),
        "pack all the gray blocks into the brown box"
    );
    let gray = palette().rgb("gray").unwrap();
    assert!(colours_of_rigid_blocks(&w).contains(&gray));

    let req: Slots = [("colors".to_string(), "gold".to_string())].into();
    let warnings = t.reset_with(&mut w, 10001, &req).unwrap();
    assert!(warnings.iter().any(|w| w.contains("gold")), "{warnings:?}");

    let mut t = make_task("put-block-in-bowl-seen-colors").unwrap();
    let req: Slots = [
        ("pick_color".to_string(), "orange".to_string()),
        ("bowl_color".to_string(), "red".to_string()),
    ]
    .into();
    let warnings = t.reset_with(&mut w, 10001, &req).unwrap();
    assert!(
        warnings.iter().any(|w| w.contains("orange")),
        "orange is not a seen colour: {warnings:?}"
    );
    assert_eq!(t.instruction(), "put the orange blocks in a red bowl");
    let (_, r) = {
        let mut steps = Vec::new();
        let r = cliport::episode::run_prepared_episode(
            t.as_mut(),
            &mut w,
            10001,
            Policy::Oracle,
            &EpisodeOptions::default(),
            &mut |s, _| steps.push(s.clone()),
        )
        .unwrap();
        (steps, r)
    };
    assert!(r.success, "{r:?}");
}

#[test]
fn templates_are_filled_from_slots_each_step() {
    let mut t = make_task("packing-boxes-pairs-unseen-colors").unwrap();
    let opts = EpisodeOptions {
        max_steps: Some(1),
        template: Some("put the {colors} things in the box".into()),
        ..Default::default()
    };
    let (steps, r) = record(t.as_mut(), 10001, &opts);
    assert_eq!(steps.len(), 1);
    assert_eq!(
        steps[0].instruction,
        format!("put the {} things in the box", t.slots()["colors"])
    );
    assert!(r.instruction.starts_with("put the "));
    let bad = EpisodeOptions {
        max_steps: None,
        template: Some("put the {shape} in".into()),
        ..Default::default()
    };
    let e = run_episode(t.as_mut(), 10001, Policy::Oracle, &bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("shape") && e.contains("colors"), "{e}");
}

#[test]
fn default_templates_use_only_slot_keys() {
    for name in task_names() {
        let mut t = make_task(&name).unwrap();
        let template = t.default_template();
        let mut w = World::new();
        t.reset(&mut w, 1).unwrap();
        assert_eq!(
            cliport::tasks::fill_template(&template, &t.slots()).unwrap(),
            t.instruction(),
            "{name}"
        );
    }
}

#[test]
fn episode_files_round_trip_from_a_real_episode() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = make_task("put-block-in-bowl-unseen-colors").unwrap();
    for (i, seed) in [10001u64, 10003].into_iter().enumerate() {
        let (steps, r) = record(t.as_mut(), seed, &EpisodeOptions::default());
        let ep = EpisodeData::from_run("test", steps, &r);
        assert_eq!(ep.observations.len(), ep.steps() + 1);
        let path = dir.path().join(cliport::data::episode_file_name(i, seed));
        write_episode(&path, &ep).unwrap();
        assert_eq!(read_episode(&path).unwrap(), ep);
    }
    let ds = Dataset::open(dir.path()).unwrap();
    assert_eq!(ds.len(), 2);
    assert_eq!(ds.load(1).unwrap().seed, 10003);
    let empty = tempfile::tempdir().unwrap();
    assert!(Dataset::open(empty.path())
        .unwrap_err()
        .to_string()
        .contains("cliport demos"));
}

#[test]
fn expert_gives_up_when_nothing_is_visible() {
    let mut t = make_task("put-block-in-bowl-seen-colors").unwrap();
    let mut w = World::new();
    t.reset(&mut w, 10001).unwrap();
    let pick = palette().rgb(&t.slots()["pick_color"]).unwrap();
    for id in w.objects() {
        if w.color(id) == Some(pick) && !w.is_fixed(id) {
            w.remove(id);
        }
    }
    assert!(t.oracle(&w).is_none());
    assert!(t.done(), "goals are dropped once the expert gives up");
    let r = cliport::episode::run_prepared_episode(
        t.as_mut(),
        &mut w,
        10001,
        Policy::Oracle,
        &EpisodeOptions::default(),
        &mut |_, _| {},
    )
    .unwrap();
    assert_eq!((r.steps, r.success), (0, false));
}
