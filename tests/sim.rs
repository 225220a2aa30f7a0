//! Simulator behaviour: settling, the suction primitive, determinism.

use cliport::agent::Pose;
use cliport::sim::{ObjectKind, Touch, World, KIT_SHAPE_COUNT};

const RED: [u8; 3] = [255, 87, 89];
const BROWN: [u8; 3] = [156, 117, 95];

fn yaw_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d)
}

fn planar(a: &Pose, b: &Pose) -> f64 {
    let dx = a.position[0] - b.position[0];
    let dy = a.position[1] - b.position[1];
    (dx * dx + dy * dy).sqrt()
}

#[test]
fn block_settles_on_the_table() {
    let mut w = World::new();
    let id = w.add_block([0.04; 3], Pose::from_yaw([0.5, 0.1, 0.02], 0.4), RED, 0.01);
    let s = w.settle();
    assert!(s.settled, "{s:?}");
    let p = w.pose(id);
    assert!((p.position[2] - 0.02).abs() < 5e-4, "z = {}", p.position[2]);
    assert!(planar(&p, &Pose::from_yaw([0.5, 0.1, 0.0], 0.0)) < 1e-4);
    assert!(yaw_diff(p.yaw(), 0.4) < 1e-3);
}

/// The tool pose that brings an object at `obj` (picked at `pick_point`, tool yaw 0) onto
/// `target` — what the scripted expert computes (spec §8.6).
fn place_for(obj: &Pose, pick_point: [f64; 3], target: &Pose) -> Pose {
    let yaw = target.yaw() - obj.yaw();
    let off = [
        obj.position[0] - pick_point[0],
        obj.position[1] - pick_point[1],
    ];
    let (s, c) = yaw.sin_cos();
    let rx = c * off[0] - s * off[1];
    let ry = s * off[0] + c * off[1];
    Pose::from_yaw(
        [
            target.position[0] - rx,
            target.position[1] - ry,
            target.position[2],
        ],
        yaw,
    )
}

#[test]
fn pick_place_moves_a_block_onto_the_target_pose() {
    let mut w = World::new();
    let id = w.add_block([0.04; 3], Pose::from_yaw([0.4, -0.2, 0.02], 0.3), RED, 0.01);
    w.settle();
    let obj = w.pose(id);
    let pick_point = [0.41, -0.195, 0.04];
    let target = Pose::from_yaw([0.6, 0.25, 0.02], -1.1);
    let place = place_for(&obj, pick_point, &target);
    let out = w.pick_place(&Pose::from_yaw(pick_point, 0.0), &place);
    assert_eq!(out.picked, Some(id));
    assert!(out.settle.settled);
    let p = w.pose(id);
    assert!(
        planar(&p, &target) < 0.002,
        "planar error {}",
        planar(&p, &target)
    );
    assert!(
        yaw_diff(p.yaw(), target.yaw()) < 1f64.to_radians(),
        "yaw {}",
        p.yaw()
    );
    assert!((p.position[2] - 0.02).abs() < 1e-3);
}

#[test]
fn picking_the_table_or_a_fixed_object_holds_nothing() {
    let mut w = World::new();
    let c = w.add_container(
        [0.2, 0.2, 0.05],
        Pose::from_yaw([0.5, 0.0, 0.025], 0.0),
        BROWN,
    );
    let b = w.add_block([0.04; 3], Pose::from_yaw([0.4, 0.3, 0.02], 0.0), RED, 0.01);
    w.settle();
    let before = w.pose(b);
    let out = w.pick_place(
        &Pose::from_yaw([0.6, -0.3, 0.0], 0.0),
        &Pose::from_yaw([0.4, 0.3, 0.0], 0.0),
    );
    assert_eq!(out.touched, Touch::Table);
    assert_eq!(out.picked, None);
    // The container wall top.
    let out = w.pick_place(
        &Pose::from_yaw([0.6, 0.0, 0.05], 0.0),
        &Pose::from_yaw([0.4, 0.3, 0.0], 0.0),
    );
    assert_eq!(out.touched, Touch::Object(c));
    assert_eq!(out.picked, None);
    assert!(planar(&w.pose(b), &before) < 1e-4);
}

#[test]
fn boxes_placed_into_the_container_stay_inside() {
    let mut w = World::new();
    let cpose = Pose::from_yaw([0.45, 0.1, 0.025], 0.5);
    w.add_container([0.16, 0.12, 0.05], cpose, BROWN);
    let a = w.add_block(
        [0.07, 0.05, 0.05],
        Pose::from_yaw([0.65, -0.3, 0.025], 1.0),
        RED,
        0.1,
    );
    let b = w.add_block(
        [0.06, 0.045, 0.05],
        Pose::from_yaw([0.35, -0.3, 0.025], -0.7),
        RED,
        0.1,
    );
    w.settle();
    // Targets: two cells of the container, in its frame (x: −0.07..0.07 usable).
    let (s, c) = 0.5f64.sin_cos();
    let at = |lx: f64, ly: f64| [0.45 + c * lx - s * ly, 0.1 + s * lx + c * ly, 0.025];
    for (id, lx, ly) in [(a, -0.035, 0.0), (b, 0.04, 0.0)] {
        let obj = w.pose(id);
        let pick = [obj.position[0] + 0.005, obj.position[1] - 0.004, 0.05];
        let target = Pose::from_yaw(at(lx, ly), 0.5);
        let out = w.pick_place(&Pose::from_yaw(pick, 0.0), &place_for(&obj, pick, &target));
        assert_eq!(out.picked, Some(id));
        let p = w.pose(id);
        assert!(
            planar(&p, &target) < 0.002,
            "{id:?}: planar error {}",
            planar(&p, &target)
        );
        assert!(yaw_diff(p.yaw(), 0.5) < 1f64.to_radians());
        assert!(
            p.position[2] < 0.03,
            "{id:?} rests on the floor, z = {}",
            p.position[2]
        );
    }
}

#[test]
fn kit_shapes_bowls_and_removal() {
    let mut w = World::new();
    let mut ids = Vec::new();
    for s in 0..KIT_SHAPE_COUNT {
        let x = 0.3 + 0.1 * (s % 5) as f64;
        let y = -0.4 + 0.2 * (s / 5) as f64;
        ids.push(w.add_kit_shape(
            s,
            [0.003, 0.003, 0.001],
            Pose::from_yaw([x, y, 0.01], 0.2),
            RED,
            false,
        ));
    }
    let bowl = w.add_bowl(Pose::from_yaw([0.5, 0.42, 0.0], 0.0), BROWN);
    let s = w.settle();
    assert!(s.settled, "{s:?}");
    for &id in &ids {
        let p = w.pose(id);
        assert!(
            p.position[2].abs() < 1e-3,
            "kit piece bottom on the table: {}",
            p.position[2]
        );
        assert!(matches!(w.kind(id), Some(ObjectKind::KitShape { .. })));
    }
    assert!(w.pose(bowl).position[2].abs() < 1e-3);
    w.remove(ids[3]);
    assert!(!w.contains(ids[3]));
    assert_eq!(w.objects().len(), KIT_SHAPE_COUNT);
    w.settle();
}

#[test]
fn block_dropped_in_a_bowl_stays_in_it() {
    let mut w = World::new();
    let bowl = w.add_fixed_bowl(Pose::from_yaw([0.5, 0.0, 0.0], 0.7), BROWN);
    let id = w.add_block([0.04; 3], Pose::from_yaw([0.4, -0.3, 0.02], 0.0), RED, 0.01);
    w.settle();
    let target = w.pose(bowl);
    let obj = w.pose(id);
    let pick = [obj.position[0], obj.position[1], 0.04];
    let place = Pose::from_yaw([target.position[0], target.position[1], 0.0], 0.0);
    let out = w.pick_place(&Pose::from_yaw(pick, 0.0), &place);
    assert!(out.placed());
    assert!(planar(&w.pose(id), &target) < 0.05);
}

#[test]
fn same_calls_give_identical_worlds() {
    let run = || {
        let mut w = World::new();
        w.add_container(
            [0.15, 0.15, 0.05],
            Pose::from_yaw([0.5, 0.2, 0.025], 0.2),
            BROWN,
        );
        let a = w.add_block(
            [0.05, 0.07, 0.05],
            Pose::from_yaw([0.4, -0.2, 0.025], 0.9),
            RED,
            0.1,
        );
        w.add_bowl(Pose::from_yaw([0.6, -0.3, 0.0], 0.0), BROWN);
        w.settle();
        let obj = w.pose(a);
        let pick = [obj.position[0], obj.position[1], 0.05];
        w.pick_place(
            &Pose::from_yaw(pick, 0.0),
            &Pose::from_yaw([0.5, 0.2, 0.05], 0.4),
        );
        (w.observe(), w.pose(a), w.steps_taken())
    };
    let (o1, p1, s1) = run();
    let (o2, p2, s2) = run();
    assert_eq!(o1, o2);
    assert_eq!(p1, p2);
    assert_eq!(s1, s2);
}
