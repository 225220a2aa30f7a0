//! Simulator behaviour: settling, the suction primitive, determinism.

use cliport::render::WorldView;
use cliport::sim::{ObjectKind, Touch, World, KIT_SHAPE_COUNT};
use cliport::vocab::Pose;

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

// ---------- oracle-like episodes: the accuracy the scripted expert relies on ----------

mod episodes {
    use super::*;
    use cliport::sim::ObjectId;
    use cliport::vocab::{pixel_to_world, Pixel, OBS_W};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// KD partition of spec §6.5 (container-local boxes: (centre, size)).
    fn kd(
        lo: [f64; 3],
        hi: [f64; 3],
        m: f64,
        rng: &mut ChaCha8Rng,
        out: &mut Vec<([f64; 3], [f64; 3])>,
    ) {
        let axes: Vec<usize> = (0..3).filter(|&a| hi[a] - lo[a] > 2.0 * m).collect();
        if axes.is_empty() {
            let c = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
            let s = [0, 1, 2].map(|a| hi[a] - lo[a]);
            out.push((c, s));
            return;
        }
        let a = axes[rng.random_range(0..axes.len())];
        let cut = rng.random_range(lo[a] + m..hi[a] - m);
        let (mut h1, mut l2) = (hi, lo);
        h1[a] = cut - 0.005;
        l2[a] = cut + 0.005;
        kd(lo, h1, m, rng, out);
        kd(l2, hi, m, rng, out);
    }

    fn local_to_world(frame: &Pose, p: [f64; 3]) -> [f64; 3] {
        let (s, c) = frame.yaw().sin_cos();
        let o = frame.position;
        [
            o[0] + c * p[0] - s * p[1],
            o[1] + s * p[0] + c * p[1],
            o[2] + p[2],
        ]
    }

    /// A random pose whose circle of `radius` is free of `taken` circles and inside the table.
    fn free_pose(
        rng: &mut ChaCha8Rng,
        radius: f64,
        taken: &mut Vec<([f64; 2], f64)>,
        z: f64,
    ) -> Option<Pose> {
        for _ in 0..500 {
            let x = rng.random_range(0.25 + radius..0.75 - radius);
            let y = rng.random_range(-0.5 + radius..0.5 - radius);
            if taken
                .iter()
                .all(|(c, r)| ((c[0] - x).powi(2) + (c[1] - y).powi(2)).sqrt() > r + radius)
            {
                taken.push(([x, y], radius));
                return Some(Pose::from_yaw(
                    [x, y, z],
                    rng.random_range(0.0..std::f64::consts::TAU),
                ));
            }
        }
        None
    }

    /// The expert's pick: a uniformly random cell of the object's mask, at its height.
    fn pick_on(w: &World, id: ObjectId, rng: &mut ChaCha8Rng) -> Option<[f64; 3]> {
        let map = w.oracle_map();
        let cells: Vec<usize> = (0..map.owner.len())
            .filter(|&i| map.owner[i] == Some(id.0))
            .collect();
        if cells.is_empty() {
            return None;
        }
        let i = cells[rng.random_range(0..cells.len())];
        let (x, y) = pixel_to_world(Pixel::new(i / OBS_W, i % OBS_W));
        Some([x, y, map.height[i] as f64])
    }

    /// Zone metric of §7.3 for a box: fraction of its 2 cm sample points inside the zone.
    fn zone_fraction(
        w: &World,
        id: ObjectId,
        size: [f64; 3],
        zone: &Pose,
        zsize: [f64; 3],
        zmax: f64,
    ) -> f64 {
        let p = w.pose(id);
        let q = p.rotation;
        let rot = |v: [f64; 3]| {
            // Rotate v by quaternion q (x, y, z, w).
            let (x, y, z, s) = (q[0], q[1], q[2], q[3]);
            let t = [
                2.0 * (y * v[2] - z * v[1]),
                2.0 * (z * v[0] - x * v[2]),
                2.0 * (x * v[1] - y * v[0]),
            ];
            [
                v[0] + s * t[0] + (y * t[2] - z * t[1]),
                v[1] + s * t[1] + (z * t[0] - x * t[2]),
                v[2] + s * t[2] + (x * t[1] - y * t[0]),
            ]
        };
        let grid = |d: f64| {
            let mut v = Vec::new();
            let mut t = -d / 2.0;
            while t < d / 2.0 {
                v.push(t);
                t += 0.02;
            }
            v
        };
        let (zs, zc) = zone.yaw().sin_cos();
        let (mut inside, mut all) = (0, 0);
        for &a in &grid(size[0]) {
            for &b in &grid(size[1]) {
                for &c in &grid(size[2]) {
                    let r = rot([a, b, c]);
                    let wp = [
                        p.position[0] + r[0],
                        p.position[1] + r[1],
                        p.position[2] + r[2],
                    ];
                    let d = [
                        wp[0] - zone.position[0],
                        wp[1] - zone.position[1],
                        wp[2] - zone.position[2],
                    ];
                    let lx = zc * d[0] + zs * d[1];
                    let ly = -zs * d[0] + zc * d[1];
                    all += 1;
                    if lx.abs() < zsize[0] / 2.0 && ly.abs() < zsize[1] / 2.0 && d[2] < zmax {
                        inside += 1;
                    }
                }
            }
        }
        inside as f64 / all as f64
    }

    /// packing-boxes-pairs with its expert (§11.2, §8): every box must end inside the zone.
    #[test]
    fn packing_boxes_episodes_succeed() {
        let (mut ok, mut total, mut steps) = (0, 0, 0u64);
        let (mut worst_pos, mut worst_yaw) = (0.0f64, 0.0f64);
        let start = std::time::Instant::now();
        for seed in 0..30u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut w = World::new();
            let zsize: [f64; 3] = [
                rng.random_range(0.05..0.3),
                rng.random_range(0.05..0.3),
                0.05,
            ];
            let mut taken = Vec::new();
            let cr = 0.5 * (zsize[0].powi(2) + zsize[1].powi(2)).sqrt();
            let Some(zone) = free_pose(&mut rng, cr, &mut taken, 0.025) else {
                continue;
            };
            w.add_container(zsize, zone, BROWN);
            let mut cells = Vec::new();
            kd(
                [0.01, 0.01, 0.0],
                [zsize[0] - 0.01, zsize[1] - 0.01, zsize[2]],
                0.05,
                &mut rng,
                &mut cells,
            );
            let mut boxes = Vec::new();
            for (c, s) in &cells {
                let r = 0.5 * (s[0].powi(2) + s[1].powi(2)).sqrt();
                let Some(pose) = free_pose(&mut rng, r, &mut taken, s[2] / 2.0) else {
                    continue;
                };
                let local = [
                    c[0] - zsize[0] / 2.0,
                    c[1] - zsize[1] / 2.0,
                    c[2] - zsize[2] / 2.0,
                ];
                let target = Pose::from_yaw(local_to_world(&zone, local), zone.yaw());
                boxes.push((w.add_block(*s, pose, RED, 0.1), *s, target));
            }
            w.settle();
            let steps0 = w.steps_taken();
            // Farthest first.
            boxes.sort_by(|a, b| {
                let d = |x: &(ObjectId, [f64; 3], Pose)| planar(&w.pose(x.0), &x.2);
                d(b).total_cmp(&d(a))
            });
            for (id, _, target) in &boxes {
                let obj = w.pose(*id);
                let Some(pick) = pick_on(&w, *id, &mut rng) else {
                    continue;
                };
                let out = w.pick_place(&Pose::from_yaw(pick, 0.0), &place_for(&obj, pick, target));
                assert_eq!(
                    out.picked,
                    Some(*id),
                    "seed {seed}: the pick touched {:?}",
                    out.touched
                );
            }
            steps += w.steps_taken() - steps0;
            for (id, _, target) in &boxes {
                let p = w.pose(*id);
                worst_pos = worst_pos.max(planar(&p, target));
                // Boxes are symmetric under a half turn.
                let dy = yaw_diff(p.yaw(), target.yaw());
                worst_yaw = worst_yaw.max(dy.min(std::f64::consts::PI - dy));
            }
            let frac: f64 = boxes
                .iter()
                .map(|(id, s, _)| zone_fraction(&w, *id, *s, &zone, zsize, 0.0525))
                .sum::<f64>()
                / boxes.len().max(1) as f64;
            total += 1;
            if frac > 0.99 {
                ok += 1;
            } else {
                eprintln!(
                    "seed {seed}: {} boxes, zone fraction {frac:.3}",
                    boxes.len()
                );
            }
        }
        eprintln!(
            "packing episodes: {ok}/{total} succeeded, {steps} physics steps, {:.1} ms each",
            start.elapsed().as_secs_f64() * 1e3 / total as f64
        );
        eprintln!(
            "worst placement error: {:.2} mm, {:.2}°",
            worst_pos * 1e3,
            worst_yaw.to_degrees()
        );
        assert!(ok as f64 >= 0.97 * total as f64, "{ok}/{total}");
        assert!(worst_pos < 0.003 && worst_yaw < 1f64.to_radians());
    }

    /// put-block-in-bowl with its expert (§11.1): the block must end within 5 cm of the bowl origin.
    #[test]
    fn block_in_bowl_episodes_succeed() {
        let mut ok = 0;
        for seed in 0..40u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(1000 + seed);
            let mut w = World::new();
            let mut taken = Vec::new();
            let bowl_pose = free_pose(&mut rng, 0.085, &mut taken, 0.0).unwrap();
            let bowl = w.add_fixed_bowl(bowl_pose, BROWN);
            let block_pose = free_pose(&mut rng, 0.03, &mut taken, 0.02).unwrap();
            let block = w.add_block([0.04; 3], block_pose, RED, 0.01);
            // Distractor bowls and blocks around.
            for i in 0..4 {
                if i % 2 == 0 {
                    if let Some(p) = free_pose(&mut rng, 0.085, &mut taken, 0.0) {
                        w.add_bowl(p, [78, 121, 167]);
                    }
                } else if let Some(p) = free_pose(&mut rng, 0.03, &mut taken, 0.02) {
                    w.add_block([0.04; 3], p, [89, 169, 79], 0.01);
                }
            }
            w.settle();
            let obj = w.pose(block);
            let pick = pick_on(&w, block, &mut rng).unwrap();
            let target = w.pose(bowl);
            let place = place_for(&obj, pick, &Pose::from_yaw(target.position, obj.yaw()));
            let out = w.pick_place(&Pose::from_yaw(pick, 0.0), &place);
            assert_eq!(out.picked, Some(block));
            let d = planar(&w.pose(block), &target);
            if d < 0.05 {
                ok += 1;
            } else {
                eprintln!("seed {seed}: block ended {d:.3} m from the bowl origin");
            }
        }
        assert!(ok >= 39, "{ok}/40");
    }

    /// packing-shapes (§11.3): a kit piece placed at the container centre ends inside it.
    #[test]
    fn kit_shape_into_container_episodes_succeed() {
        let mut ok = 0;
        for seed in 0..40u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(2000 + seed);
            let mut w = World::new();
            let mut taken = Vec::new();
            let zsize: [f64; 3] = [
                rng.random_range(0.1..0.15),
                rng.random_range(0.1..0.15),
                0.05,
            ];
            let zone = free_pose(&mut rng, 0.11, &mut taken, 0.025).unwrap();
            w.add_container(zsize, zone, BROWN);
            let shape = (seed as usize) % 20;
            let p = free_pose(&mut rng, 0.06, &mut taken, 0.01).unwrap();
            let id = w.add_kit_shape(shape, [0.003, 0.003, 0.001], p, RED, false);
            w.settle();
            let obj = w.pose(id);
            let Some(pick) = pick_on(&w, id, &mut rng) else {
                panic!("shape {shape} invisible")
            };
            let target = Pose::from_yaw([zone.position[0], zone.position[1], 0.0], zone.yaw());
            let out = w.pick_place(&Pose::from_yaw(pick, 0.0), &place_for(&obj, pick, &target));
            assert_eq!(out.picked, Some(id), "shape {shape}");
            let e = w.pose(id);
            let (s, c) = zone.yaw().sin_cos();
            let d = [
                e.position[0] - zone.position[0],
                e.position[1] - zone.position[1],
            ];
            let (lx, ly) = (c * d[0] + s * d[1], -s * d[0] + c * d[1]);
            if lx.abs() < zsize[0] / 2.0 && ly.abs() < zsize[1] / 2.0 {
                ok += 1;
            } else {
                eprintln!("seed {seed} shape {shape}: ended at local ({lx:.3}, {ly:.3})");
            }
        }
        assert!(ok >= 39, "{ok}/40");
    }
}

#[test]
fn a_rigid_bowl_can_be_picked_and_placed() {
    let mut w = World::new();
    w.add_container(
        [0.2, 0.2, 0.05],
        Pose::from_yaw([0.5, 0.2, 0.025], 0.0),
        BROWN,
    );
    let bowl = w.add_bowl(Pose::from_yaw([0.4, -0.25, 0.0], 0.4), [78, 121, 167]);
    w.settle();
    // Onto the table, then into the container (compound against compound).
    for (i, target) in [[0.65, -0.3], [0.5, 0.2]].into_iter().enumerate() {
        let p = w.pose(bowl);
        let (s, co) = p.yaw().sin_cos();
        let centre = [
            p.position[0] + co * -0.0254 - s * 0.0088,
            p.position[1] + s * -0.0254 + co * 0.0088,
        ];
        let pick = Pose::from_yaw([centre[0], centre[1], 0.01], 0.0);
        // The tool goes to the target; the origin keeps its offset from the pick point.
        let place = Pose::from_yaw([target[0], target[1], 0.0], 0.0);
        let off = [p.position[0] - centre[0], p.position[1] - centre[1]];
        let out = w.pick_place(&pick, &place);
        assert_eq!(out.picked, Some(bowl), "move {i}");
        assert!(out.settle.settled);
        let e = w.pose(bowl);
        let want = Pose::from_yaw([target[0] + off[0], target[1] + off[1], 0.0], 0.0);
        assert!(planar(&e, &want) < 0.003, "move {i}: {}", planar(&e, &want));
        // Upright: the quaternion's x, y parts stay small.
        assert!(
            e.rotation[0].abs() < 0.02 && e.rotation[1].abs() < 0.02,
            "{:?}",
            e.rotation
        );
    }
    assert!(
        w.pose(bowl).position[2] > 0.0005,
        "rests on the container floor"
    );
}

#[test]
fn a_box_released_over_a_wall_edge_tips_over() {
    let mut w = World::new();
    w.add_container(
        [0.2, 0.2, 0.05],
        Pose::from_yaw([0.5, 0.0, 0.025], 0.0),
        BROWN,
    );
    let id = w.add_block(
        [0.05, 0.05, 0.05],
        Pose::from_yaw([0.5, -0.3, 0.025], 0.0),
        RED,
        0.1,
    );
    w.settle();
    // Centre 1.5 cm inside the wall at x = 0.6: the box rests on the wall top, overhanging.
    let out = w.pick_place(
        &Pose::from_yaw([0.5, -0.3, 0.05], 0.0),
        &Pose::from_yaw([0.585, 0.0, 0.05], 0.0),
    );
    assert_eq!(out.picked, Some(id));
    let released = out.released_at.expect("placed");
    assert!(
        released.position[2] > 0.07,
        "released on the wall top: {released:?}"
    );
    assert!(out.settle.settled, "{:?}", out.settle);
    let p = w.pose(id);
    eprintln!("after tipping: {p:?}, {} steps", out.settle.steps);
    // It has fallen off the wall edge into the box: lower, and no longer where it was released.
    assert!(
        p.position[2] < released.position[2] - 0.01,
        "z {}",
        p.position[2]
    );
}

#[test]
fn the_object_turns_by_place_yaw_minus_pick_yaw() {
    let mut w = World::new();
    let id = w.add_block(
        [0.06, 0.04, 0.05],
        Pose::from_yaw([0.4, 0.0, 0.025], 0.2),
        RED,
        0.1,
    );
    w.settle();
    // Picked at its centre with the tool at yaw 0.5, placed with the tool at yaw 1.2.
    let out = w.pick_place(
        &Pose::from_yaw([0.4, 0.0, 0.05], 0.5),
        &Pose::from_yaw([0.6, 0.2, 0.05], 1.2),
    );
    assert_eq!(out.picked, Some(id));
    let p = w.pose(id);
    assert!(yaw_diff(p.yaw(), 0.2 + 1.2 - 0.5) < 1e-3, "yaw {}", p.yaw());
    assert!(planar(&p, &Pose::from_yaw([0.6, 0.2, 0.0], 0.0)) < 1e-3);
}
