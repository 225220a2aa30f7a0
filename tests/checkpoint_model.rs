//! Loading CLIPort weights from files: round trips, presets, and clear errors for broken files.
//! `cargo test --release --test checkpoint_model`

use candle_core::{DType, Device, Tensor};
use cliport::agent::{Agent, CliportAgent};
use cliport::checkpoint::StateDict;
use cliport::clip::ClipTokenizer;
use cliport::model::keys::formula_state_dict;
use cliport::model::load::{convert_weights, load_cliport};
use cliport::model::{BnMode, Cliport, LoadError, ModelConfig};
use cliport::vocab::{Observation, Pixel};
use std::path::PathBuf;

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().expect("temp dir")
}

fn write(sd: &StateDict, dir: &tempfile::TempDir, name: &str) -> PathBuf {
    let p = dir.path().join(name);
    sd.save_safetensors(&p).expect("save");
    p
}

/// A deterministic test image `[1, 6, 320, 160]`: stripes of colour and a raised square.
fn image() -> Tensor {
    let mut hwc = vec![0f32; 320 * 160 * 6];
    for r in 0..320 {
        for c in 0..160 {
            let i = (r * 160 + c) * 6;
            hwc[i] = ((r * 7 + c * 3) % 256) as f32;
            hwc[i + 1] = ((r * 2 + c * 11) % 256) as f32;
            hwc[i + 2] = ((r + c) % 256) as f32;
            let h = if (100..140).contains(&r) && (60..100).contains(&c) {
                0.04
            } else {
                0.0
            };
            hwc[i + 3..i + 6].copy_from_slice(&[h; 3]);
        }
    }
    Tensor::from_vec(hwc, (320, 160, 6), &Device::Cpu)
        .unwrap()
        .permute((2, 0, 1))
        .unwrap()
        .unsqueeze(0)
        .unwrap()
}

fn tokens() -> Tensor {
    let ids = ClipTokenizer::bundled()
        .unwrap()
        .encode("pack the red block into the brown box")
        .unwrap();
    Tensor::from_vec(ids, (1, 77), &Device::Cpu).unwrap()
}

fn outputs(m: &Cliport) -> (Vec<f32>, Vec<f32>) {
    let l = m.encode(&tokens()).unwrap();
    let img = image();
    let pick = m
        .attention
        .forward(&img, &l.attention, BnMode::Batch)
        .unwrap();
    let place = m
        .transport
        .forward(&img, Pixel::new(120, 80), &l.key, &l.query, BnMode::Batch)
        .unwrap();
    let v = |t: Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    (v(pick), v(place))
}

#[test]
fn tiny_formula_weights_round_trip_through_safetensors_exactly() {
    let cfg = ModelConfig::tiny();
    let dir = tmp();
    let path = write(&formula_state_dict(&cfg).unwrap(), &dir, "tiny.safetensors");
    let (loaded, report) = load_cliport(&path, None).expect("load");
    assert_eq!(
        loaded.config().name,
        "tiny",
        "preset detected from the keys"
    );
    assert_eq!(
        report.shared_tensors, 0,
        "formula CLIP copies differ, nothing to share"
    );
    let reference = Cliport::formula(&cfg).unwrap();
    assert_eq!(outputs(&loaded), outputs(&reference));
}

#[test]
fn identical_clip_copies_are_shared_and_give_the_same_outputs() {
    let cfg = ModelConfig::tiny();
    let sd = formula_state_dict(&cfg).unwrap();
    // Make the key/query CLIP copies equal to the attention's, as in a released checkpoint.
    let mut shared = sd.clone();
    for (k, t) in sd.iter() {
        if let Some(s) = k.strip_prefix("attention.attn_stream_two.clip_rn50.") {
            for p in [
                "transport.key_stream_two.clip_rn50.",
                "transport.query_stream_two.clip_rn50.",
            ] {
                shared.insert(format!("{p}{s}"), t.clone());
            }
        }
    }
    let dir = tmp();
    let path = write(&shared, &dir, "shared.safetensors");
    let (m, report) = load_cliport(&path, Some(&cfg)).unwrap();
    let per_copy = cfg
        .clip
        .state_dict_keys()
        .iter()
        .filter(|(k, _)| !k.ends_with("num_batches_tracked"))
        .count();
    assert_eq!(report.shared_tensors, 2 * per_copy);
    assert_eq!(report.shared_text, [true, true]);
    // The same weights built without sharing give identical outputs.
    let vb = shared
        .clone()
        .upcast_f32()
        .unwrap()
        .into_var_builder(DType::F32, &Device::Cpu);
    let unshared = Cliport::new(&cfg, vb).unwrap();
    assert_eq!(outputs(&m), outputs(&unshared));
}

#[test]
fn convert_to_f16_and_back_stays_close() {
    let cfg = ModelConfig::tiny();
    let dir = tmp();
    let src = write(&formula_state_dict(&cfg).unwrap(), &dir, "in.safetensors");
    let out = dir.path().join("out.safetensors");
    let r = convert_weights(&src, &out, None, true).unwrap();
    assert_eq!(r.preset, "tiny");
    assert!(!dir.path().join("out.safetensors.tmp").exists());
    // The converted file states its preset, so loading it needs no key detection.
    assert_eq!(
        cliport::model::stated_config(&out).unwrap(),
        Some(cfg.clone())
    );
    let (m, rep) = load_cliport(&out, None).unwrap();
    assert!(rep.dtypes.contains_key("f16"));
    let (a, b) = (outputs(&m), outputs(&Cliport::formula(&cfg).unwrap()));
    let rel = |x: &[f32], y: &[f32]| {
        let m = y.iter().fold(0f32, |m, v| m.max(v.abs()));
        x.iter().zip(y).fold(0f32, |e, (p, q)| e.max((p - q).abs())) / m
    };
    assert!(
        rel(&a.0, &b.0) < 2e-2 && rel(&a.1, &b.1) < 2e-2,
        "{} {}",
        rel(&a.0, &b.0),
        rel(&a.1, &b.1)
    );
}

fn load_err(path: &std::path::Path, cfg: Option<&ModelConfig>) -> String {
    match load_cliport(path, cfg) {
        Ok(_) => panic!("{} loaded but should not", path.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn truncated_and_corrupt_files_give_clear_errors() {
    let cfg = ModelConfig::tiny();
    let dir = tmp();
    let good = write(&formula_state_dict(&cfg).unwrap(), &dir, "good.safetensors");
    let bytes = std::fs::read(&good).unwrap();
    let cut = dir.path().join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = load_err(&cut, Some(&cfg));
    assert!(e.contains("truncated"), "{e}");
    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"\x10\x00\x00\x00\x00\x00\x00\x00{not json at all}").unwrap();
    let e = load_err(&junk, Some(&cfg));
    assert!(e.contains("not JSON"), "{e}");
    let empty = dir.path().join("empty.safetensors");
    std::fs::write(&empty, b"").unwrap();
    assert!(load_err(&empty, Some(&cfg)).contains("no header"));
    let zip = dir.path().join("bad.ckpt");
    std::fs::write(&zip, b"PK\x03\x04 this is not really a zip").unwrap();
    assert!(load_err(&zip, Some(&cfg)).contains("zip"));
}

#[test]
fn missing_and_wrong_shape_keys_are_all_listed_at_once() {
    let cfg = ModelConfig::tiny();
    let sd = formula_state_dict(&cfg).unwrap();
    let drop1 = "attention.attn_stream_one.layer3.0.conv2.weight";
    let drop2 = "transport.query_stream_two.lang_proj2.bias";
    let reshaped = "transport.fusion_key.conv.1.weight";
    let mut entries: Vec<(String, Tensor)> = sd
        .iter()
        .filter(|(k, _)| *k != drop1 && *k != drop2)
        .map(|(k, t)| (k.to_string(), t.clone()))
        .collect();
    for e in entries.iter_mut() {
        if e.0 == reshaped {
            e.1 = Tensor::zeros((3, 7, 1, 1), DType::F32, &Device::Cpu).unwrap();
        }
    }
    entries.push((
        "transport.extra.weight".into(),
        Tensor::zeros(2, DType::F32, &Device::Cpu).unwrap(),
    ));
    let dir = tmp();
    let path = write(
        &StateDict::new(entries, "broken"),
        &dir,
        "broken.safetensors",
    );
    let e = load_err(&path, Some(&cfg));
    for needle in [
        drop1,
        drop2,
        reshaped,
        "transport.extra.weight",
        "2 missing",
        "1 unexpected",
        "1 of the wrong shape",
    ] {
        assert!(e.contains(needle), "error lacks {needle}:\n{e}");
    }
    // Without a preset: no preset fits, and the closest one is named.
    match load_cliport(&path, None) {
        Err(LoadError::NoPreset { closest, .. }) => assert_eq!(closest, "tiny"),
        other => panic!("expected NoPreset, got {:?}", other.map(|_| ())),
    }
}

#[test]
fn sample_lightning_checkpoint_is_read_but_fits_no_preset() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/parity/ckpt/sample-lightning-v1.ckpt");
    let e = load_err(&p, None);
    assert!(e.contains("fit no preset") && e.contains("missing"), "{e}");
}

#[test]
fn agent_acts_with_consistent_pixels_poses_and_affordances() {
    let model = Cliport::formula(&ModelConfig::tiny()).unwrap();
    let mut agent = CliportAgent::new(model, ClipTokenizer::bundled().unwrap());
    let mut obs = Observation::empty();
    for (i, c) in obs.color.iter_mut().enumerate() {
        *c = (i % 251) as u8;
    }
    obs.height[100 * 160 + 50] = 0.03;
    let a = agent
        .act(&obs, "put the blue block in the green bowl")
        .unwrap();
    assert!(
        a.pick_px.row < 320 && a.pick_px.col < 160 && a.place_px.row < 320 && a.place_px.col < 160
    );
    assert!(a.rot.k < 36);
    let (x, y) = cliport::vocab::pixel_to_world(a.place_px);
    assert_eq!(&a.place.position[..2], &[x, y]);
    assert_eq!(
        a.place.position[2],
        obs.height_at(a.place_px.row, a.place_px.col) as f64
    );
    let theta = a.rot.k as f64 * std::f64::consts::TAU / 36.0;
    let want = cliport::vocab::Pose::from_yaw(a.place.position, -theta);
    assert!(
        (a.place.rotation[2] - want.rotation[2]).abs() < 1e-12
            && (a.place.rotation[3] - want.rotation[3]).abs() < 1e-12
    );
    assert_eq!(a.pick.rotation, [0.0, 0.0, -0.0, 1.0]);
    let aff = agent.affordances().expect("affordances after act");
    assert_eq!(aff.pick.len(), 320 * 160);
    assert_eq!(aff.place_rot, a.rot.k);
    let s: f32 = aff.pick.iter().sum();
    assert!((s - 1.0).abs() < 1e-3, "pick probabilities sum to {s}");
    assert_eq!(
        aff.pick[a.pick_px.row * 160 + a.pick_px.col],
        a.pick_confidence
    );
    // The instruction is encoded once: a second act with it reports no encoding time.
    let (_, times) = agent
        .act_profiled(&obs, "put the blue block in the green bowl")
        .unwrap();
    assert_eq!(times.encode_text, std::time::Duration::ZERO);
    let long = "pick ".repeat(100);
    assert!(
        agent.act(&obs, &long).is_err(),
        "an instruction over 77 tokens is refused"
    );
}

#[test]
fn convert_and_inspect_commands() {
    let cfg = ModelConfig::tiny();
    let dir = tmp();
    let src = write(&formula_state_dict(&cfg).unwrap(), &dir, "in.safetensors");
    let out = dir.path().join("out.safetensors");
    let exe = env!("CARGO_BIN_EXE_cliport");
    let run = |args: &[&std::ffi::OsStr]| {
        std::process::Command::new(exe)
            .args(args)
            .output()
            .expect("run cliport")
    };
    let o = run(&["convert".as_ref(), src.as_os_str(), out.as_os_str()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("preset `tiny`"));
    // The source states nothing: its keys are matched. The output states its preset.
    for (file, says) in [
        (&src, "matches preset `tiny`"),
        (&out, "states network `tiny`"),
    ] {
        let o = run(&["inspect".as_ref(), "--summary".as_ref(), file.as_os_str()]);
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success() && text.contains(says), "{text}");
    }
    // Keys cannot tell `fast` from `tiny`; a conversion told so states `fast`.
    let fast = dir.path().join("fast.safetensors");
    let o = run(&[
        "convert".as_ref(),
        src.as_os_str(),
        fast.as_os_str(),
        "--preset".as_ref(),
        "fast".as_ref(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(&["inspect".as_ref(), "--summary".as_ref(), fast.as_os_str()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("states network `fast`") && text.contains("12 rotations"),
        "{text}"
    );
    let (m, _) = load_cliport(&fast, None).unwrap();
    assert_eq!(m.config(), &ModelConfig::fast());
    // A broken input: convert fails with a message and leaves no output behind.
    let bad = dir.path().join("bad.safetensors");
    std::fs::write(&bad, b"\x05\x00\x00\x00\x00\x00\x00\x00{}").unwrap();
    let out2 = dir.path().join("never.safetensors");
    let o = run(&["convert".as_ref(), bad.as_os_str(), out2.as_os_str()]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("error"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!out2.exists());
}
