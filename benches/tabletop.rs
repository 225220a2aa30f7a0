//! Speed of the tabletop stages: building and settling a scene, one observation render, one
//! suction pick-and-place (with its settle). `cargo bench --bench tabletop`.

use cliport::render::WorldView;
use cliport::sim::{ObjectId, World};
use cliport::vocab::Pose;
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};

const BROWN: [u8; 3] = [156, 117, 95];
const COLORS: [[u8; 3]; 4] = [[78, 121, 167], [255, 87, 89], [89, 169, 79], [237, 201, 72]];

/// A packing-boxes-pairs-like scene: a container and ten 5 cm tall boxes around it.
fn packing_scene() -> (World, Vec<ObjectId>) {
    let mut w = World::new();
    w.add_container(
        [0.2, 0.16, 0.05],
        Pose::from_yaw([0.45, 0.05, 0.025], 0.3),
        BROWN,
    );
    let mut boxes = Vec::new();
    for i in 0..10 {
        let (x, y) = (0.3 + 0.1 * (i % 5) as f64, if i < 5 { -0.32 } else { 0.35 });
        let size = [0.04 + 0.005 * (i % 4) as f64, 0.06, 0.05];
        let pose = Pose::from_yaw([x, y, 0.025], 0.4 * i as f64);
        boxes.push(w.add_block(size, pose, COLORS[i % 4], 0.1));
    }
    w.settle();
    (w, boxes)
}

/// A put-block-in-bowl-like scene: six bowls (three fixed) and three blocks.
fn bowl_scene() -> World {
    let mut w = World::new();
    for i in 0..6 {
        let pose = Pose::from_yaw(
            [
                0.33 + 0.17 * (i % 3) as f64,
                -0.3 + 0.3 * (i / 3) as f64,
                0.0,
            ],
            i as f64,
        );
        if i < 3 {
            w.add_fixed_bowl(pose, COLORS[i % 4]);
        } else {
            w.add_bowl(pose, COLORS[i % 4]);
        }
    }
    for (i, color) in COLORS.iter().take(3).enumerate() {
        let pose = Pose::from_yaw([0.35 + 0.15 * i as f64, 0.35, 0.02], 0.3 * i as f64);
        w.add_block([0.04; 3], pose, *color, 0.01);
    }
    w.settle();
    w
}

fn bench(c: &mut Criterion) {
    c.bench_function("reset: build + settle packing scene", |b| {
        b.iter(packing_scene)
    });

    let (w, _) = packing_scene();
    c.bench_function("observe: 320x160 colour + height", |b| {
        b.iter(|| w.observe())
    });
    c.bench_function("segmentation", |b| b.iter(|| w.segmentation()));
    let bowls = bowl_scene();
    c.bench_function("observe: bowl scene", |b| b.iter(|| bowls.observe()));

    c.bench_function("pick_place: box into container (incl. settle)", |b| {
        b.iter_batched(
            packing_scene,
            |(mut w, boxes)| {
                let p = w.pose(boxes[2]);
                let pick = Pose::from_yaw([p.position[0], p.position[1], 0.05], 0.0);
                let place = Pose::from_yaw([0.45, 0.05, 0.05], 0.7);
                w.pick_place(&pick, &place)
            },
            BatchSize::SmallInput,
        )
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
