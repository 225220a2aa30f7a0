//! What the picks of whole episodes hold ([`PickRole`], [`ObjectLabel`]): the expert's picks
//! hold goal objects in every variant; other picks are told apart.

use crate::agent::{Agent, AgentError};
use crate::episode::{run_episode_with, run_prepared_episode, EpisodeOptions, Policy, StepRecord};
use crate::render::WorldView;
use crate::sim::{ObjectId, World};
use crate::tasks::{make_task_in, task_names, Split, Task};
use crate::tasks::{palette, ObjectLabel, PickRole};
use crate::vocab::{pixel_to_world, Observation, Pixel, OBS_W};
use crate::vocab::{Action, Pose};

/// One variant of each family.
const FAMILIES: [&str; 3] = [
    "packing-boxes-pairs-seen-colors",
    "put-block-in-bowl-seen-colors",
    "packing-shapes",
];

/// Picks at the given poses in turn, putting what it holds back where it was.
struct PickAt(Vec<Pose>);

impl Agent for PickAt {
    fn name(&self) -> &str {
        "pick-at"
    }
    fn act(&mut self, _: &Observation, _: &str) -> Result<Action, AgentError> {
        let pick = self.0.remove(0);
        Ok(Action {
            pick,
            place: pick,
            pick_px: Pixel::new(0, 0),
            place_px: Pixel::new(0, 0),
            rot: crate::vocab::Rotations::EXPERT.index(0),
            pick_confidence: 1.0,
            place_confidence: 1.0,
        })
    }
}

/// A pick pose on the middle cell of `id`'s top-down mask (the expert's way of aiming).
fn pick_on(world: &World, id: ObjectId) -> Option<Pose> {
    let map = world.oracle_map();
    let cells: Vec<usize> = (0..map.owner.len())
        .filter(|&k| map.owner[k] == Some(id.0))
        .collect();
    let k = *cells.get(cells.len() / 2)?;
    let (x, y) = pixel_to_world(Pixel::new(k / OBS_W, k % OBS_W));
    Some(Pose::from_yaw([x, y, map.height[k] as f64], 0.0))
}

/// Whether the label names what the task's goal names.
fn names_the_goal(task: &dyn Task, label: &ObjectLabel) -> bool {
    names_the_goal_of(&task.slots(), label)
}

/// Whether the label names what a goal with these slot values names.
fn names_the_goal_of(slots: &crate::tasks::Slots, label: &ObjectLabel) -> bool {
    let colour = label.colour.as_deref().unwrap_or("?");
    if let Some(c) = slots.get("block_color") {
        return label.kind == "block" && c == colour;
    }
    if slots.contains_key("direction") {
        return label.kind == "rope";
    }
    match (
        slots.get("colors"),
        slots.get("pick_color"),
        slots.get("shape"),
    ) {
        (Some(colours), _, _) => {
            label.kind == "block" && colours.split([' ', ',']).any(|w| w == colour)
        }
        (_, Some(pick), Some(shape)) => label.kind.eq_ignore_ascii_case(shape) && pick == colour,
        (_, Some(pick), _) => ["block", "ring"].contains(&label.kind.as_str()) && pick == colour,
        (_, _, Some(shape)) => label.kind.eq_ignore_ascii_case(shape),
        _ => false,
    }
}

#[test]
fn the_experts_picks_hold_goal_objects_in_every_variant() {
    for name in task_names() {
        let mut task = make_task_in(&name, Split::Val).unwrap();
        for seed in [1, 3, 5] {
            let mut steps: Vec<StepRecord> = Vec::new();
            let r = run_episode_with(
                task.as_mut(),
                seed,
                Policy::Oracle,
                &EpisodeOptions::default(),
                &mut |s, _| steps.push(s.clone()),
            )
            .unwrap();
            assert!(r.success, "{name} seed {seed}");
            for s in &steps {
                assert_eq!(
                    s.pick_role,
                    PickRole::Goal,
                    "{name} seed {seed} step {}",
                    s.index
                );
                let label = s.picked_object.as_ref().unwrap();
                // The slots of the step's own goal (step-by-step tasks change them).
                let slots = crate::tasks::language::match_template(
                    &task.default_template(),
                    &s.instruction,
                )
                .unwrap_or_else(|| task.slots());
                assert!(names_the_goal_of(&slots, label), "{name}: picked {label}");
            }
            assert_eq!(
                (r.picked_goal, r.picked_other, r.missed_picks),
                (r.steps, 0, 0),
                "{name} seed {seed}"
            );
        }
    }
}

#[test]
fn a_distractor_is_other_and_a_missed_pick_is_nothing() {
    for name in FAMILIES {
        let mut task = make_task_in(name, Split::Val).unwrap();
        let mut world = World::new();
        task.reset(&mut world, 1).unwrap();
        let pending = task.pending_goal_objects(&world);
        assert!(!pending.is_empty(), "{name}");
        let (distractor, pick) = world
            .objects()
            .into_iter()
            .filter(|&id| !world.is_fixed(id) && !pending.contains(&id))
            .find_map(|id| Some((id, pick_on(&world, id)?)))
            .unwrap_or_else(|| panic!("{name}: no visible distractor"));
        assert_eq!(
            task.pick_role(&world, distractor),
            PickRole::Other,
            "{name}"
        );
        assert_eq!(task.pick_role(&world, pending[0]), PickRole::Goal, "{name}");
        let label = ObjectLabel::of(&world, distractor).unwrap();
        assert!(!names_the_goal(task.as_ref(), &label), "{name}: {label}");

        let table = Pose::from_yaw([0.26, -0.49, 0.0], 0.0);
        let mut agent = PickAt(vec![pick, table]);
        let mut steps: Vec<StepRecord> = Vec::new();
        let opts = EpisodeOptions {
            max_steps: Some(2),
            ..Default::default()
        };
        let r = run_prepared_episode(
            task.as_mut(),
            &mut world,
            1,
            Policy::Agent(&mut agent),
            &opts,
            &mut |s, _| steps.push(s.clone()),
        )
        .unwrap();
        assert_eq!(steps[0].outcome.picked, Some(distractor), "{name}");
        assert_eq!(steps[0].pick_role, PickRole::Other, "{name}");
        assert_eq!(steps[0].picked_object.as_ref(), Some(&label), "{name}");
        assert_eq!(
            (steps[1].pick_role, &steps[1].picked_object),
            (PickRole::Nothing, &None)
        );
        assert_eq!(
            (r.picked_goal, r.picked_other, r.missed_picks),
            (0, 1, 1),
            "{name}"
        );
    }
}

#[test]
fn a_goal_object_in_its_place_is_other() {
    for name in FAMILIES {
        let mut task = make_task_in(name, Split::Val).unwrap();
        let mut world = World::new();
        task.reset(&mut world, 3).unwrap();
        let before = task.pending_goal_objects(&world);
        let mut picked = None;
        let opts = EpisodeOptions {
            max_steps: Some(1),
            ..Default::default()
        };
        run_prepared_episode(
            task.as_mut(),
            &mut world,
            3,
            Policy::Oracle,
            &opts,
            &mut |s, _| {
                assert_eq!(s.pick_role, PickRole::Goal);
                picked = s.outcome.picked;
            },
        )
        .unwrap();
        let id = picked.unwrap();
        assert!(before.contains(&id), "{name}");
        // The expert put it in its place: picking it again is not what the goal asks for.
        assert!(!task.pending_goal_objects(&world).contains(&id), "{name}");
        assert_eq!(task.pick_role(&world, id), PickRole::Other, "{name}");
    }
}

#[test]
fn role_follows_the_pending_list() {
    let (a, b) = (ObjectId(3), ObjectId(4));
    assert_eq!(PickRole::of(Some(a), &[a]), PickRole::Goal);
    assert_eq!(PickRole::of(Some(b), &[a]), PickRole::Other);
    assert_eq!(PickRole::of(None, &[a]), PickRole::Nothing);
    assert_eq!(PickRole::Other.to_string(), "other");
}

#[test]
fn labels_name_colour_and_kind() {
    let pal = palette();
    let mut w = World::new();
    let at = Pose::from_yaw([0.5, 0.0, 0.02], 0.0);
    let gray = pal.rgb("gray").unwrap();
    let block = w.add_block([0.04; 3], at, gray, 0.01);
    let bowl = w.add_bowl(
        Pose::from_yaw([0.5, 0.3, 0.0], 0.0),
        pal.rgb("red").unwrap(),
    );
    let heart = w.add_kit_shape(
        18,
        [0.003, 0.003, 0.001],
        Pose::from_yaw([0.4, -0.3, 0.0], 0.0),
        [1, 2, 3],
        false,
    );
    let label = |id| ObjectLabel::of(&w, id).unwrap().to_string();
    assert_eq!(label(block), "gray block");
    assert_eq!(label(bowl), "red bowl");
    assert_eq!(
        label(heart),
        "heart",
        "a colour outside the palette is left out"
    );
    assert_eq!(ObjectLabel::of(&w, ObjectId(99)), None);
    // The task's own scenes are made of palette colours.
    let mut task = make_task_in("put-block-in-bowl-seen-colors", Split::Val).unwrap();
    task.reset(&mut w, 10001).unwrap();
    for id in w.objects() {
        assert!(ObjectLabel::of(&w, id).unwrap().colour.is_some(), "{id:?}");
    }
}
