//! The fidelity fixtures' scenes (`tests/fixtures/fidelity/*.scene.json`) rebuilt with the
//! simulator's own builders, for the renderer tests that compare against the original.

use cliport::sim::World;
use cliport::vocab::Pose;

fn f3(v: &serde_json::Value) -> [f64; 3] {
    let a = v.as_array().expect("array");
    [
        a[0].as_f64().unwrap(),
        a[1].as_f64().unwrap(),
        a[2].as_f64().unwrap(),
    ]
}

fn f4(v: &serde_json::Value) -> [f64; 4] {
    let a = v.as_array().expect("array");
    [
        a[0].as_f64().unwrap(),
        a[1].as_f64().unwrap(),
        a[2].as_f64().unwrap(),
        a[3].as_f64().unwrap(),
    ]
}

/// Rebuilds a fixture scene with the simulator's own builders.
pub fn build_scene(scene: &serde_json::Value) -> World {
    let mut w = World::new();
    for obj in scene["objects"].as_array().expect("objects") {
        let pose = Pose {
            position: f3(&obj["pos"]),
            rotation: f4(&obj["orn_xyzw"]),
        };
        let cuboids = obj["cuboids"].as_array().expect("cuboids");
        let rgba = f4(&cuboids[0]["rgba"]);
        let color = [0, 1, 2].map(|i| (rgba[i] * 255.0).round().clamp(0.0, 255.0) as u8);
        match obj["kind"].as_str() {
            Some("container") => {
                let floor = f3(&cuboids[0]["size_xyz"]);
                let wall = f3(&cuboids[1]["size_xyz"]);
                w.add_container([floor[0], floor[1], wall[2]], pose, color);
            }
            Some("box") => {
                w.add_block(f3(&cuboids[0]["size_xyz"]), pose, color, 0.1);
            }
            other => panic!("unknown fixture object kind {other:?}"),
        }
    }
    w.settle();
    w
}
