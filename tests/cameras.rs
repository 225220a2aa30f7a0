//! RGB-D cameras in: fusing the original benchmark's three D415 renders against its own fused
//! maps, refusing bad capture folders with the file at fault, and `cliport act` on a capture.

use cliport::cameras::{npy_f32_bytes, read_npy_f32, CameraSet, Capture, DepthImage};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn capture_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/cameras/packing-boxes-pairs-seed0")
}

fn fidelity(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/fidelity")
        .join(name)
}

#[test]
fn the_three_d415_views_fuse_into_the_originals_maps() {
    let capture = Capture::read(&capture_dir()).unwrap();
    assert_eq!(capture.set, CameraSet::ravens_d415());
    let obs = capture.observation().unwrap();
    let reference = read_npy_f32(&fidelity("packing-boxes-pairs-seed0.heightmap.npy")).unwrap();
    assert_eq!((reference.rows, reference.cols), (320, 160));
    let colormap = image::open(fidelity("packing-boxes-pairs-seed0.colormap.png"))
        .unwrap()
        .to_rgb8();
    assert_eq!(colormap.dimensions(), (160, 320));
    let ref_rgb = colormap.as_raw();
    let cells = 320 * 160;
    let (mut within, mut inter, mut union, mut same_rgb) = (0usize, 0usize, 0usize, 0usize);
    for i in 0..cells {
        let (h, r) = (obs.height[i], reference.data[i]);
        within += usize::from((h - r).abs() <= 1e-3);
        let (a, b) = (h > 0.005, r > 0.005);
        inter += usize::from(a && b);
        union += usize::from(a || b);
        same_rgb += usize::from(obs.color[3 * i..3 * i + 3] == ref_rgb[3 * i..3 * i + 3]);
    }
    let within = within as f64 / cells as f64;
    let iou = inter as f64 / union.max(1) as f64;
    let same_rgb = same_rgb as f64 / cells as f64;
    println!(
        "fusion vs the original's seed-0 maps: heights within 1 mm on {:.2} % of cells, \
         occupancy IoU {iou:.4}, colour identical on {:.2} % of cells",
        100.0 * within,
        100.0 * same_rgb
    );
    assert!(within >= 0.995, "heights within 1 mm on {within}");
    assert!(iou >= 0.98, "occupancy IoU {iou}");
    assert!(same_rgb >= 0.98, "colour identical on {same_rgb}");
    // The convention: heights above the table; the table itself is ≈ 0.
    let table = obs.height[10 * 160 + 5];
    assert!(table.abs() < 2e-3, "a table cell is at {table}");

    // Time: the fusion of three 640×480 frames (images already decoded), best of 15.
    let mut best = f64::INFINITY;
    for _ in 0..15 {
        let t = Instant::now();
        let maps = capture.fuse().unwrap();
        best = best.min(t.elapsed().as_secs_f64());
        assert_eq!(maps.height.len(), cells);
    }
    println!(
        "fusing 3 × 640×480 frames: {:.2} ms (best of 15)",
        best * 1e3
    );
}

#[test]
fn depth_in_metres_from_npy_fuses_like_the_millimetre_pngs() {
    let dir = copy_capture();
    let capture = Capture::read(dir.path()).unwrap();
    let DepthImage::Millimetres(mm) = &capture.frames[0].depth else {
        panic!("the fixture's depth is in millimetres")
    };
    let metres: Vec<f32> = mm.iter().map(|&v| f32::from(v) / 1000.0).collect();
    std::fs::remove_file(dir.path().join("front-depth.png")).unwrap();
    std::fs::write(
        dir.path().join("front-depth.npy"),
        npy_f32_bytes(480, 640, &metres),
    )
    .unwrap();
    let from_npy = Capture::read(dir.path()).unwrap();
    assert!(matches!(from_npy.frames[0].depth, DepthImage::Metres(_)));
    let (a, b) = (
        capture.observation().unwrap(),
        from_npy.observation().unwrap(),
    );
    let close = a
        .height
        .iter()
        .zip(&b.height)
        .filter(|(x, y)| (*x - *y).abs() < 1e-4)
        .count();
    assert!(close as f64 >= 0.999 * a.height.len() as f64, "{close}");
}

/// A copy of the fixture capture folder to break.
fn copy_capture() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for entry in std::fs::read_dir(capture_dir()).unwrap() {
        let entry = entry.unwrap();
        let to = dir.path().join(entry.file_name());
        std::fs::copy(entry.path(), &to).unwrap();
        let mut perms = std::fs::metadata(&to).unwrap().permissions();
        #[allow(clippy::permissions_set_readonly_false)]
        perms.set_readonly(false);
        std::fs::set_permissions(&to, perms).unwrap();
    }
    dir
}

fn edit_json(dir: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = dir.join("cameras.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(&path, serde_json::to_string(&v).unwrap()).unwrap();
}

/// The error reading the broken folder, which must name `file`.
fn refused(dir: &Path, file: &str, words: &[&str]) {
    let e = match Capture::read(dir).and_then(|c| c.observation()) {
        Ok(_) => panic!("the capture with a broken `{file}` was accepted"),
        Err(e) => e.to_string(),
    };
    println!("{e}");
    assert!(e.contains(file), "the error does not name `{file}`: {e}");
    for w in words {
        assert!(e.contains(w), "the error does not say `{w}`: {e}");
    }
}

#[test]
fn bad_capture_folders_are_refused_naming_the_file() {
    // A missing colour image.
    let d = copy_capture();
    std::fs::remove_file(d.path().join("front-color.png")).unwrap();
    refused(d.path(), "front-color.png", &["missing"]);
    // A missing depth image.
    let d = copy_capture();
    std::fs::remove_file(d.path().join("right-depth.png")).unwrap();
    refused(d.path(), "right-depth.png", &["missing"]);
    // An unreadable image.
    let d = copy_capture();
    std::fs::write(d.path().join("left-depth.png"), b"not a png").unwrap();
    refused(d.path(), "left-depth.png", &["PNG"]);
    let d = copy_capture();
    std::fs::write(d.path().join("left-color.png"), b"\x89PNG\r\n\x1a\n broken").unwrap();
    refused(d.path(), "left-color.png", &["PNG"]);
    // An image size that disagrees with cameras.json.
    let d = copy_capture();
    image::RgbImage::new(320, 240)
        .save(d.path().join("right-color.png"))
        .unwrap();
    refused(d.path(), "right-color.png", &["320×240", "[480, 640]"]);
    let d = copy_capture();
    edit_json(d.path(), |v| {
        v["cameras"][0]["image_size"] = serde_json::json!([240, 640])
    });
    refused(d.path(), "front-depth.png", &["640×480", "[240, 640]"]);
    // A depth PNG of the wrong pixel type.
    let d = copy_capture();
    image::RgbImage::new(640, 480)
        .save(d.path().join("front-depth.png"))
        .unwrap();
    refused(d.path(), "front-depth.png", &["16-bit"]);
    // A camera listed without images.
    let d = copy_capture();
    edit_json(d.path(), |v| {
        let mut top = v["cameras"][0].clone();
        top["name"] = "top".into();
        v["cameras"].as_array_mut().unwrap().push(top);
    });
    refused(d.path(), "top-color.png", &["top", "top-depth.png"]);
    // A non-unit quaternion.
    let d = copy_capture();
    edit_json(d.path(), |v| {
        v["cameras"][1]["rotation_xyzw"] = serde_json::json!([0.0, 0.0, 0.0, 1.002])
    });
    refused(d.path(), "cameras.json", &["left", "unit quaternion"]);
    // NaN depth in a float32 .npy.
    let d = copy_capture();
    std::fs::remove_file(d.path().join("front-depth.png")).unwrap();
    let mut depth = vec![1.0f32; 480 * 640];
    depth[3 * 640 + 7] = f32::NAN;
    std::fs::write(
        d.path().join("front-depth.npy"),
        npy_f32_bytes(480, 640, &depth),
    )
    .unwrap();
    refused(d.path(), "front-depth.npy", &["NaN", "row 3, column 7"]);
    // A .npy that is not float32 metres.
    let d = copy_capture();
    std::fs::remove_file(d.path().join("front-depth.png")).unwrap();
    let mut bytes = npy_f32_bytes(480, 640, &vec![1.0; 480 * 640]);
    let at = bytes.windows(3).position(|w| w == b"<f4").unwrap();
    bytes[at + 2] = b'8';
    std::fs::write(d.path().join("front-depth.npy"), bytes).unwrap();
    refused(d.path(), "front-depth.npy", &["'<f4'"]);
    // Bounds that hold no cell.
    let d = copy_capture();
    edit_json(d.path(), |v| v["bounds"][0] = serde_json::json!([0.5, 0.5]));
    refused(d.path(), "cameras.json", &["no cell"]);
    let d = copy_capture();
    edit_json(d.path(), |v| v["pixel_size"] = serde_json::json!(2.0));
    refused(d.path(), "cameras.json", &["no cell"]);
    // A cameras.json that is not a camera set.
    let d = copy_capture();
    edit_json(d.path(), |v| {
        v["cameras"][0]["intrinsic"] = serde_json::json!(1)
    });
    refused(d.path(), "cameras.json", &["intrinsic"]);
    let d = copy_capture();
    std::fs::remove_file(d.path().join("cameras.json")).unwrap();
    refused(d.path(), "cameras.json", &["cannot read"]);
}

#[cfg(feature = "cli")]
#[test]
fn act_on_the_fixture_capture_prints_poses_inside_the_bounds() {
    use std::process::Command;
    let out_dir = tempfile::tempdir().unwrap();
    let json = out_dir.path().join("action.json");
    let pics = out_dir.path().join("pics");
    let out = Command::new(env!("CARGO_BIN_EXE_cliport"))
        .arg("act")
        .arg(capture_dir())
        .arg("pack all the brown and gray blocks into the brown box")
        .arg("--json")
        .arg(&json)
        .arg("--save-dir")
        .arg(&pics)
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stderr}");
    println!("{stdout}");
    assert!(stdout.contains("weights/tabletop-fast"), "{stdout}");
    assert!(
        stdout.contains("pick:  x ") && stdout.contains("place: x "),
        "{stdout}"
    );
    let action: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let bounds = CameraSet::ravens_d415().bounds;
    for which in ["pick", "place"] {
        let p = &action[which];
        let pos: Vec<f64> = p["position"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        for axis in 0..3 {
            assert!(
                pos[axis] >= bounds[axis][0] && pos[axis] < bounds[axis][1],
                "{which} {pos:?} outside {bounds:?}"
            );
        }
        let q: f64 = p["rotation_xyzw"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap().powi(2))
            .sum();
        assert!((q - 1.0).abs() < 1e-6, "{which} quaternion |q|² = {q}");
        let conf = p["confidence"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&conf), "{conf}");
        assert!(p["pixel"]["row"].as_u64().unwrap() < 320);
        assert!(p["pixel"]["col"].as_u64().unwrap() < 160);
    }
    for name in ["color.png", "height.png", "act.png"] {
        assert!(pics.join(name).is_file(), "no {name}");
    }

    // `fuse` writes the observation; a refused capture writes nothing.
    let obs = out_dir.path().join("obs.safetensors");
    let out = Command::new(env!("CARGO_BIN_EXE_cliport"))
        .arg("fuse")
        .arg(capture_dir())
        .arg("--out")
        .arg(&obs)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let read = cliport::cameras::read_observation(&obs).unwrap();
    assert_eq!(
        read,
        cliport::cameras::fuse_capture(&capture_dir()).unwrap()
    );
    let broken = copy_capture();
    std::fs::remove_file(broken.path().join("left-color.png")).unwrap();
    let obs2 = out_dir.path().join("none/obs.safetensors");
    let pics2 = out_dir.path().join("none-pics");
    let out = Command::new(env!("CARGO_BIN_EXE_cliport"))
        .arg("fuse")
        .arg(broken.path())
        .arg("--out")
        .arg(&obs2)
        .arg("--save-dir")
        .arg(&pics2)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("left-color.png"),
        "{stderr}"
    );
    assert!(!obs2.exists() && !obs2.parent().unwrap().exists() && !pics2.exists());
}
