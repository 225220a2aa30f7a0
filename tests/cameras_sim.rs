//! The simulated D415 cameras (`render::CameraRig`): their depth fuses back to the scene's
//! heights, their fused maps agree with the top-down maps in every task family and with the
//! original benchmark's fused maps of the fidelity scenes, and a saved capture folder is one
//! `cliport fuse` and `cliport act` read.

use cliport::cameras::{read_npy_f32, Capture, DepthImage};
use cliport::render::{
    pinhole, render_camera_with, CameraRig, WorldView, PIXEL_SAMPLE, TABLE_TOP_Z,
};
use cliport::sim::World;
use cliport::tasks::{make_task_in, split_seeds, task_names, Split};
use cliport::vocab::{Observation, Pose, BOUNDS, OBS_H, OBS_W, PIXEL_SIZE};
use std::path::{Path, PathBuf};

mod support;
use support::fidelity::build_scene;

/// Occupancy (height > 5 mm) IoU of two maps: [`iou_off_band`] leaving out no cell.
fn iou(a: &[f32], b: &[f32]) -> f64 {
    iou_off_band(a, b, -1.0)
}

/// Median |Δh| over the cells occupied in `reference`.
fn median_dh(reference: &[f32], ours: &[f32]) -> f64 {
    let mut dh: Vec<f64> = reference
        .iter()
        .zip(ours)
        .filter(|(r, _)| **r > 0.005)
        .map(|(r, o)| f64::from((r - o).abs()))
        .collect();
    dh.sort_by(|a, b| a.total_cmp(b));
    dh.get(dh.len() / 2).copied().unwrap_or(0.0)
}

fn cell_of(x: f64, y: f64) -> usize {
    let row = ((y - BOUNDS[1][0]) / PIXEL_SIZE).floor() as usize;
    let col = ((x - BOUNDS[0][0]) / PIXEL_SIZE).floor() as usize;
    row * OBS_W + col
}

/// Every rendered table pixel back-projects (at the pixel's sample point) onto the table top;
/// the fused maps read the blocks' heights inside them and the table around them.
#[test]
fn rendered_depth_fuses_back_to_the_right_heights() {
    let red = [255, 87, 89];
    let mut w = World::new();
    w.add_block(
        [0.04; 3],
        Pose::from_yaw([0.45, -0.2, 0.02], 0.3),
        red,
        0.01,
    );
    w.add_block(
        [0.06, 0.05, 0.10],
        Pose::from_yaw([0.6, 0.15, 0.05], -0.7),
        red,
        0.05,
    );
    w.settle();
    let rig = CameraRig::ravens_d415();
    let frames = rig.frames(&w);
    let mut table_pixels = 0;
    for (cam, frame) in rig.set().cameras.iter().zip(&frames) {
        let DepthImage::Metres(depth) = &frame.depth else {
            panic!("renders give metres")
        };
        let [h, wd] = cam.image_size;
        assert_eq!((depth.len(), frame.color.len()), (h * wd, h * wd * 3));
        for v in (0..h).step_by(7) {
            for u in (0..wd).step_by(7) {
                let i = v * wd + u;
                if depth[i] == 0.0 || frame.color[3 * i] != 47 {
                    continue;
                }
                let [sx, sy] = PIXEL_SAMPLE.map(f64::from);
                let p = cam.back_project(u as f64 + sx, v as f64 + sy, f64::from(depth[i]));
                assert!(
                    (p.z - f64::from(TABLE_TOP_Z)).abs() < 2e-5,
                    "{}: pixel ({v}, {u}) at depth {} lands at z = {}",
                    cam.name,
                    depth[i],
                    p.z
                );
                table_pixels += 1;
            }
        }
    }
    assert!(table_pixels > 3_000, "{table_pixels}");
    // Rendered with rays through the pixels' corners, the fusion (which back-projects the
    // corners) gives the heights exactly; with the original's sampling, one row lower, its
    // points rise by about 1.5 mm, as the original's fused maps do.
    let exact: Vec<_> = rig
        .set()
        .cameras
        .iter()
        .map(|cam| {
            let mut model = pinhole(cam);
            model.sample = [0.0, 0.0];
            render_camera_with(&rig.mesh(&w), cam, model)
        })
        .collect();
    for (frames, bias) in [(&exact, (0.0, 2e-4)), (&frames, (5e-4, 2.5e-3))] {
        let obs = rig.fuse(frames).unwrap();
        for (x, y, top) in [(0.45, -0.2, 0.04), (0.6, 0.15, 0.10)] {
            let h = obs.height[cell_of(x, y)];
            let dh = f64::from(h) - top;
            assert!(
                dh >= bias.0 - 2e-4 && dh <= bias.1,
                "block at ({x}, {y}): {h} vs {top}"
            );
            assert_eq!(
                obs.rgb(cell_of(x, y) / OBS_W, cell_of(x, y) % OBS_W),
                [239, 81, 83]
            );
        }
        let table = cell_of(0.3, 0.4);
        assert!(obs.height[table] >= 0.0 && obs.height[table] < bias.1 as f32);
        assert_eq!(obs.rgb(table / OBS_W, table % OBS_W), [47, 47, 47]);
    }
    let obs = rig.fuse(&frames).unwrap();
    // The fused maps agree with the top-down maps of the same scene.
    let top = w.observe();
    let j = iou(&obs.height, &top.height);
    assert!(j > 0.95, "IoU {j}");
}

/// The first variant of each task family (`src/tasks/families/`).
fn one_variant_per_family() -> Vec<String> {
    let families = [
        "packing-boxes-pairs",
        "put-block-in-bowl",
        "packing-shapes",
        "stack-block-pyramid-seq",
        "towers-of-hanoi-seq",
        "assembling-kits-seq",
        "separating-piles",
        "align-rope",
    ];
    let names = task_names();
    families
        .iter()
        .map(|f| {
            names
                .iter()
                .find(|n| n.starts_with(f))
                .unwrap_or_else(|| panic!("no variant of {f}"))
                .clone()
        })
        .collect()
}

/// Occupancy IoU leaving out the cells where the threshold runs through a surface: those
/// whose top-down height (exact) lies within `band` of 5 mm (the 5 mm kit plate and pyramid
/// stand, which the cameras read 1–2 mm higher, as the original's fusion does); a negative
/// `band` leaves out nothing.
fn iou_off_band(cams: &[f32], top: &[f32], band: f32) -> f64 {
    let (mut inter, mut union) = (0usize, 0usize);
    for (&c, &t) in cams.iter().zip(top) {
        if (t - 0.005).abs() <= band {
            continue;
        }
        let (p, q) = (c > 0.005, t > 0.005);
        inter += (p && q) as usize;
        union += (p || q) as usize;
    }
    if union == 0 {
        1.0
    } else {
        inter as f64 / union as f64
    }
}

/// The share of the cells occupied in `a` that have a cell occupied in `b` within one cell
/// (8-neighbourhood), leaving out the cells whose top-down height (`top`) lies within `band`
/// of 5 mm.
fn within_one_cell(a: &[f32], b: &[f32], top: &[f32], band: f32) -> f64 {
    let (mut n, mut near) = (0usize, 0usize);
    for row in 0..OBS_H {
        for col in 0..OBS_W {
            let i = row * OBS_W + col;
            if a[i] <= 0.005 || (top[i] - 0.005).abs() <= band {
                continue;
            }
            n += 1;
            let hit = (row.saturating_sub(1)..=(row + 1).min(OBS_H - 1)).any(|r| {
                (col.saturating_sub(1)..=(col + 1).min(OBS_W - 1)).any(|c| b[r * OBS_W + c] > 0.005)
            });
            near += hit as usize;
        }
    }
    if n == 0 {
        1.0
    } else {
        near as f64 / n as f64
    }
}

/// Our scenes through the three cameras against our own top-down maps of the same scenes:
/// every family × 10 test seeds. Printed per family: the occupancy (height > 5 mm) IoU, the
/// same off the 5 mm band, and the agreement within one cell; asserted per family at the
/// measured level (see the README's "RGB-D cameras").
#[test]
fn camera_maps_agree_with_the_topdown_maps_in_every_family() {
    let rig = CameraRig::ravens_d415();
    let mut rows = Vec::new();
    for name in one_variant_per_family() {
        let mut task = make_task_in(&name, Split::Test).unwrap();
        let (mut plain, mut off_band, mut near, mut dh_max) =
            (f64::INFINITY, f64::INFINITY, f64::INFINITY, 0.0f64);
        let seeds = split_seeds(Split::Test, 10, None);
        for &seed in &seeds {
            let mut world = World::new();
            task.reset(&mut world, seed).unwrap();
            let cams = rig.observe(&world);
            let top = world.observe();
            plain = plain.min(iou(&cams.height, &top.height));
            off_band = off_band.min(iou_off_band(&cams.height, &top.height, 0.0005));
            let band = 0.0005;
            near = near
                .min(within_one_cell(
                    &cams.height,
                    &top.height,
                    &top.height,
                    band,
                ))
                .min(within_one_cell(
                    &top.height,
                    &cams.height,
                    &top.height,
                    band,
                ));
            dh_max = dh_max.max(median_dh(&top.height, &cams.height));
        }
        eprintln!(
            "{name}: over {} seeds, min occupancy IoU {plain:.4}, off the 5 mm band {off_band:.4}, \
             within one cell {near:.4}; worst median |dh| {:.2} mm",
            seeds.len(),
            dh_max * 1e3
        );
        rows.push((name, plain, off_band, near, dh_max));
    }
    // The floors, as measured (README): the families of large objects agree to ≥ 0.95; small
    // objects (kitting shapes, 1 cm blocks and beads) lose more to the one-cell rims where the
    // top-down rays' reach and the cameras' points differ, which the agreement within one cell
    // does not count.
    for (name, plain, off_band, near, dh) in rows {
        let floor = match name.as_str() {
            n if n.starts_with("packing-shapes") => 0.90,
            n if n.starts_with("stack-block-pyramid") => 0.91,
            n if n.starts_with("separating-piles") => 0.80,
            n if n.starts_with("align-rope") => 0.83,
            _ => 0.95,
        };
        assert!(
            off_band >= floor,
            "{name}: occupancy IoU off the 5 mm band {off_band} < {floor} (plain {plain})"
        );
        assert!(near >= 0.97, "{name}: within one cell {near}");
        assert!(dh <= 0.003, "{name}: median |dh| {dh}");
    }
}

fn fidelity_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/fidelity")
}

/// The fidelity scenes rebuilt and seen through our cameras, against the original's fused
/// maps: occupancy IoU ≥ 0.95, median |Δh| ≤ 3 mm on the cells the original sees occupied.
#[test]
fn fidelity_scenes_through_the_cameras() {
    let rig = CameraRig::ravens_d415();
    for name in ["packing-boxes-pairs-seed0", "packing-boxes-pairs-seed2"] {
        let dir = fidelity_dir();
        let scene: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join(format!("{name}.scene.json"))).unwrap(),
        )
        .unwrap();
        let reference = read_npy_f32(&dir.join(format!("{name}.heightmap.npy"))).unwrap();
        assert_eq!((reference.rows, reference.cols), (OBS_H, OBS_W));
        let world = build_scene(&scene);
        let ours = rig.observe(&world);
        let (j, dh) = (
            iou(&reference.data, &ours.height),
            median_dh(&reference.data, &ours.height),
        );
        let top = world.observe();
        eprintln!(
            "{name} through the cameras: IoU {j:.4}, median |dh| {:.2} mm (top-down maps: IoU {:.4}, median |dh| {:.2} mm)",
            dh * 1e3,
            iou(&reference.data, &top.height),
            median_dh(&reference.data, &top.height) * 1e3
        );
        assert!(j >= 0.95, "{name}: IoU {j}");
        assert!(dh <= 0.003, "{name}: median |dh| {dh}");
    }
}

/// Our render of the fidelity scene seed 0 against the original's own D415 depth images of it
/// (`tests/fixtures/cameras`): the same pixels see the same depths (the original also shows
/// the robot arm, which we do not draw, so the median is compared).
#[test]
fn our_depth_images_match_the_originals() {
    let rig = CameraRig::ravens_d415();
    let scene: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fidelity_dir().join("packing-boxes-pairs-seed0.scene.json"))
            .unwrap(),
    )
    .unwrap();
    let world = build_scene(&scene);
    let capture = Capture::read(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/cameras/packing-boxes-pairs-seed0"),
    )
    .unwrap();
    assert_eq!(capture.set.cameras, rig.set().cameras);
    for (k, (cam, theirs)) in capture.set.cameras.iter().zip(&capture.frames).enumerate() {
        let DepthImage::Millimetres(theirs) = &theirs.depth else {
            panic!("the fixture holds millimetres")
        };
        let ours = rig.render(&rig.mesh(&world), k);
        let DepthImage::Metres(ours) = &ours.depth else {
            panic!("renders give metres")
        };
        let mut d: Vec<f64> = ours
            .iter()
            .zip(theirs)
            .filter(|(o, t)| **o > 0.0 && **t > 0 && **t < 5000)
            .map(|(o, t)| (f64::from(*o) * 1e3 - f64::from(*t)).abs())
            .collect();
        assert!(
            d.len() > 50_000,
            "{}: {} pixels compared",
            cam.name,
            d.len()
        );
        d.sort_by(|a, b| a.total_cmp(b));
        let within = d.iter().filter(|&&x| x <= 1.0).count() as f64 / d.len() as f64;
        let median = d[d.len() / 2];
        eprintln!(
            "{}: |Δdepth| median {median:.2} mm, ≤ 1 mm on {:.1} % of {} pixels",
            cam.name,
            within * 100.0,
            d.len()
        );
        assert!(median <= 0.5, "{}: median |Δdepth| {median} mm", cam.name);
        assert!(within >= 0.99, "{}: {within}", cam.name);
    }
}

/// Heights of a capture folder's fusion (depth rounded to millimetres) against the in-memory
/// fusion: the same occupancy, heights within the rounding.
fn close_maps(a: &Observation, b: &Observation) {
    assert!(iou(&a.height, &b.height) > 0.97);
    let close = a
        .height
        .iter()
        .zip(&b.height)
        .filter(|(x, y)| (*x - *y).abs() < 2e-3)
        .count();
    assert!(close as f64 > 0.97 * a.height.len() as f64, "{close}");
}

#[test]
fn a_saved_rig_capture_reads_back() {
    let mut w = World::new();
    w.add_block(
        [0.04; 3],
        Pose::from_yaw([0.5, 0.0, 0.02], 0.2),
        [78, 121, 167],
        0.01,
    );
    w.settle();
    let rig = CameraRig::ravens_d415();
    let dir = tempfile::tempdir().unwrap();
    rig.save(&w, dir.path()).unwrap();
    let back = cliport::cameras::fuse_capture(dir.path()).unwrap();
    close_maps(&rig.observe(&w), &back);
}

#[cfg(feature = "cli")]
#[test]
fn run_saves_camera_captures_that_fuse_and_act_read() {
    use std::process::Command;
    let out = tempfile::tempdir().unwrap();
    let caps = out.path().join("caps");
    let instruction = "put the red blocks in a green bowl";
    let run = Command::new(env!("CARGO_BIN_EXE_cliport"))
        .args([
            "--threads",
            "1",
            "run",
            "--agent",
            "oracle",
            "--max-steps",
            "1",
        ])
        .args(["--observation", "cameras", "--save-cameras"])
        .arg(&caps)
        .arg(instruction)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("observation: cameras"), "{stdout}");
    let step = caps.join("step-001");
    for f in [
        "cameras.json",
        "front-color.png",
        "front-depth.png",
        "left-depth.png",
        "right-color.png",
    ] {
        assert!(step.join(f).is_file(), "no {f}");
    }
    assert!(caps.join("final/cameras.json").is_file());
    let depth = image::open(step.join("front-depth.png")).unwrap();
    assert!(matches!(depth, image::DynamicImage::ImageLuma16(_)));
    let json = out.path().join("act.json");
    let act = Command::new(env!("CARGO_BIN_EXE_cliport"))
        .args(["--threads", "1", "act"])
        .arg(&step)
        .arg(instruction)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        act.status.success(),
        "{}",
        String::from_utf8_lossy(&act.stderr)
    );
    let action: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(action["pick"]["pixel"]["row"].as_u64().unwrap() < OBS_H as u64);
    let fused = out.path().join("obs.safetensors");
    let fuse = Command::new(env!("CARGO_BIN_EXE_cliport"))
        .arg("fuse")
        .arg(&step)
        .arg("--out")
        .arg(&fused)
        .output()
        .unwrap();
    assert!(
        fuse.status.success(),
        "{}",
        String::from_utf8_lossy(&fuse.stderr)
    );
    let obs = cliport::cameras::read_observation(&fused).unwrap();
    assert!(
        obs.height.iter().any(|&h| h > 0.01),
        "the capture shows the objects"
    );

    // --save-cameras without the cameras is refused before anything is written.
    let none = out.path().join("none");
    let refused = Command::new(env!("CARGO_BIN_EXE_cliport"))
        .args([
            "run",
            "--agent",
            "oracle",
            "--max-steps",
            "1",
            "--save-cameras",
        ])
        .arg(&none)
        .arg(instruction)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success() && stderr.contains("--observation cameras"),
        "{stderr}"
    );
    assert!(!none.exists());
}

/// `cliport act` on a refused capture writes neither its --json nor its --save-dir.
#[cfg(feature = "cli")]
#[test]
fn act_on_a_refused_capture_writes_nothing() {
    use std::process::Command;
    let mut w = World::new();
    w.add_block(
        [0.04; 3],
        Pose::from_yaw([0.5, 0.0, 0.02], 0.2),
        [78, 121, 167],
        0.01,
    );
    let dir = tempfile::tempdir().unwrap();
    CameraRig::ravens_d415().save(&w, dir.path()).unwrap();
    std::fs::write(dir.path().join("left-depth.png"), b"not a png").unwrap();
    let json = dir.path().join("out/act.json");
    let pics = dir.path().join("pics");
    let act = Command::new(env!("CARGO_BIN_EXE_cliport"))
        .args(["--threads", "1", "act"])
        .arg(dir.path())
        .arg("pack the blue block")
        .arg("--json")
        .arg(&json)
        .arg("--save-dir")
        .arg(&pics)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&act.stderr);
    assert!(
        !act.status.success() && stderr.contains("left-depth.png"),
        "{stderr}"
    );
    assert!(!json.exists() && !json.parent().unwrap().exists() && !pics.exists());
}
