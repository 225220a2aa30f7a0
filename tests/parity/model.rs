//! Parity of the CLIPort model with the original (streams, attention, transport, act()).
//!
//! Full-size forwards are heavy: each is run once per test binary and shared (OnceLock).

use crate::common::{fixture_dir, rel_err};
use candle_core::{DType, Device, Tensor};
use cliport::model::two_stream::{
    argmax_first, pick_from_logits, place_from_logits, softmax, KeyShapes,
};
use cliport::model::{
    BnMode, Cliport, Decision, EncodedInstruction, ModelConfig, TransportFeatures,
};
use cliport::nn::ops::warp::{Rotation, WarpTable};
use cliport::vocab::Pixel;
use std::collections::HashMap;
use std::sync::OnceLock;

fn load(name: &str) -> HashMap<String, Tensor> {
    let p = fixture_dir().join(name);
    candle_core::safetensors::load(&p, &Device::Cpu)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn fixture(file: &'static str) -> &'static HashMap<String, Tensor> {
    static CACHE: OnceLock<
        std::sync::Mutex<HashMap<&'static str, &'static HashMap<String, Tensor>>>,
    > = OnceLock::new();
    let m = CACHE.get_or_init(Default::default);
    let mut g = m.lock().unwrap();
    g.entry(file)
        .or_insert_with(|| Box::leak(Box::new(load(file))))
}

fn get(file: &'static str, key: &str) -> Tensor {
    fixture(file)
        .get(key)
        .unwrap_or_else(|| panic!("{file} has no {key}"))
        .clone()
}

fn vec_f32(t: &Tensor) -> Vec<f32> {
    t.to_dtype(DType::F32)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap()
}

/// Compares and prints `max|Δ|/max|ref|`; panics above `limit`.
fn check(what: &str, ours: &Tensor, reference: &Tensor, limit: f32) -> f32 {
    assert_eq!(ours.dims(), reference.dims(), "{what}: shape");
    let (e, at) = rel_err(&vec_f32(ours), &vec_f32(reference));
    println!("{what}: rel err {e:.3e} (worst at flat {at})");
    assert!(
        e <= limit,
        "{what}: rel err {e:.3e} > {limit:.0e} at flat index {at}"
    );
    e
}

/// Per-channel spatial mean of `[1, C, H, W]` → `[C]`.
fn chmean(t: &Tensor) -> Tensor {
    t.squeeze(0)
        .unwrap()
        .flatten_from(1)
        .unwrap()
        .mean(1)
        .unwrap()
}

/// The attention image padded to 320×320 as `[1, 6, 320, 320]` (raw values).
fn padded_attention_image() -> Tensor {
    let img = get("attention.safetensors", "image"); // [320,160,6]
    img.permute((2, 0, 1))
        .unwrap()
        .unsqueeze(0)
        .unwrap()
        .pad_with_zeros(3, 80, 80)
        .unwrap()
}

#[test]
fn angle_zero_warp_matches_stream_input() {
    let x = padded_attention_image();
    let rot = Rotation {
        angle_deg: 0.0,
        pivot: (160.0, 160.0),
        h: 320,
        w: 320,
    };
    let ours = WarpTable::full(rot).apply(&x).unwrap();
    check(
        "stream_input (angle-0 warp)",
        &ours,
        &get("streams.safetensors", "stream_input"),
        1e-4,
    );
}

#[test]
fn rotated_crops_match() {
    let img = get("attention.safetensors", "image");
    let x = img.permute((2, 0, 1)).unwrap().unsqueeze(0).unwrap();
    let x = x
        .pad_with_zeros(2, 32, 32)
        .unwrap()
        .pad_with_zeros(3, 32, 32)
        .unwrap();
    let p0 = get("transport.safetensors", "p0")
        .to_dtype(DType::I64)
        .unwrap()
        .to_vec1::<i64>()
        .unwrap();
    let pv = (p0[0] as usize + 32, p0[1] as usize + 32);
    let rots: Vec<Rotation> = (0..36)
        .map(|i| Rotation {
            angle_deg: i as f64 * 10.0,
            pivot: (pv.0 as f64, pv.1 as f64),
            h: 384,
            w: 224,
        })
        .collect();
    let crops = WarpTable::new(&rots, pv.0 - 32, 64, pv.1 - 32, 64)
        .apply(&x)
        .unwrap();
    let crops = crops
        .reshape((6, 36, 64, 64))
        .unwrap()
        .transpose(0, 1)
        .unwrap();
    check(
        "crops",
        &crops,
        &get("transport.safetensors", "crops"),
        1e-4,
    );
}

/// The formula-weight `cliport` model and the (key, shape) requests it made, built once per
/// test binary.
fn built() -> &'static (Cliport, KeyShapes) {
    static M: OnceLock<(Cliport, KeyShapes)> = OnceLock::new();
    M.get_or_init(|| {
        let t = std::time::Instant::now();
        let m = Cliport::formula_with_requests(&ModelConfig::cliport()).unwrap();
        println!("formula model built in {:?}", t.elapsed());
        m
    })
}

fn model() -> &'static Cliport {
    &built().0
}

/// keys.tsv rows: (key, shape); `scalar` → `[]`.
fn keys_tsv() -> Vec<(String, Vec<usize>)> {
    let text = std::fs::read_to_string(fixture_dir().join("keys.tsv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split('\t').collect();
            let shape = if f[1] == "scalar" {
                vec![]
            } else {
                f[1].split('x').map(|d| d.parse().unwrap()).collect()
            };
            (f[0].to_string(), shape)
        })
        .collect()
}

#[test]
fn parameter_names_and_shapes_are_exactly_keys_tsv() {
    let want = keys_tsv();
    assert_eq!(want.len(), 1940);
    // The listing used for load checks is keys.tsv itself, in order.
    assert_eq!(
        cliport::model::keys::state_dict_keys(&ModelConfig::cliport()),
        want
    );
    // The model requests every float key once with its shape, and nothing else.
    let floats: Vec<(String, Vec<usize>)> = want
        .into_iter()
        .filter(|(k, _)| !k.ends_with("num_batches_tracked"))
        .collect();
    let requested = &built().1;
    let mut seen = std::collections::BTreeMap::new();
    for (k, s) in requested {
        if let Some(prev) = seen.insert(k.clone(), s.clone()) {
            assert_eq!(&prev, s, "{k} requested with two shapes");
        }
    }
    let want_map: std::collections::BTreeMap<String, Vec<usize>> = floats.iter().cloned().collect();
    let missing: Vec<&String> = want_map.keys().filter(|k| !seen.contains_key(*k)).collect();
    let extra: Vec<&String> = seen.keys().filter(|k| !want_map.contains_key(*k)).collect();
    let wrong: Vec<&String> = want_map
        .iter()
        .filter(|(k, s)| seen.get(*k).is_some_and(|t| t != *s))
        .map(|(k, _)| k)
        .collect();
    assert!(
        missing.is_empty() && extra.is_empty() && wrong.is_empty(),
        "missing {missing:?}\nextra {extra:?}\nwrong shape {wrong:?}"
    );
    println!(
        "naming: {} parameters requested = keys.tsv's {} float keys",
        seen.len(),
        floats.len()
    );
}

fn tokens() -> Tensor {
    get("attention.safetensors", "lang_tokens")
        .to_dtype(DType::U32)
        .unwrap()
}

fn instruction() -> &'static EncodedInstruction {
    static L: OnceLock<EncodedInstruction> = OnceLock::new();
    L.get_or_init(|| model().encode(&tokens()).unwrap())
}

fn image_nchw() -> Tensor {
    get("attention.safetensors", "image")
        .permute((2, 0, 1))
        .unwrap()
        .unsqueeze(0)
        .unwrap()
        .contiguous()
        .unwrap()
}

/// Everything the attention fixtures check, from one forward in both BatchNorm modes.
struct AttnRun {
    traces: HashMap<String, Tensor>,
    logits: [Tensor; 2],
}

fn attention_run() -> &'static AttnRun {
    static R: OnceLock<AttnRun> = OnceLock::new();
    R.get_or_init(|| {
        let m = model();
        let mut traces = HashMap::new();
        let t = std::time::Instant::now();
        let mut out = m
            .attention
            .forward_modes(
                &image_nchw(),
                &instruction().attention,
                &[BnMode::Batch, BnMode::Running],
                &mut |mode, n, t| {
                    let tag = match mode {
                        None => String::new(),
                        Some(BnMode::Batch) => "_modeA".into(),
                        Some(BnMode::Running) => "_modeB".into(),
                    };
                    traces.insert(format!("{n}{tag}"), t.clone());
                },
            )
            .unwrap();
        println!("attention forward (both modes): {:?}", t.elapsed());
        let b = out.pop().unwrap();
        let a = out.pop().unwrap();
        AttnRun {
            traces,
            logits: [a, b],
        }
    })
}

#[test]
fn spatial_stream_matches() {
    let r = attention_run();
    check(
        "spatial_out",
        &r.traces["spatial_out"],
        &get("streams.safetensors", "spatial_out"),
        1e-4,
    );
    let names = [
        "lat0_in_layer6",
        "lat1_in_layer7",
        "lat2_in_layer8",
        "lat3_in_layer9",
        "lat4_in_layer10",
        "lat5_in_conv2",
    ];
    for (i, n) in names.iter().enumerate() {
        let ours = &r.traces[&format!("lat{i}")];
        let rf = get("streams.safetensors", &format!("spatial_{n}"));
        let k = rf.dim(1).unwrap();
        check(
            &format!("spatial_{n}"),
            &ours.narrow(1, 0, k).unwrap(),
            &rf,
            1e-4,
        );
        check(
            &format!("spatial_{n}_chmean"),
            &chmean(ours),
            &get("streams.safetensors", &format!("spatial_{n}_chmean")),
            1e-4,
        );
    }
}

#[test]
fn semantic_stream_matches_in_both_modes() {
    let r = attention_run();
    for mode in ["modeA", "modeB"] {
        let k = format!("semantic_out_{mode}");
        check(&k, &r.traces[&k], &get("streams.safetensors", &k), 1e-4);
    }
    for n in [
        "conv1",
        "lat_fusion1",
        "lat_fusion2",
        "lat_fusion3",
        "lat_fusion4",
        "lat_fusion5",
    ] {
        let k = format!("sem_{n}_modeA");
        let ours = &r.traces[&format!("{n}_modeA")];
        let rf = get("streams.safetensors", &k);
        let c = rf.dim(1).unwrap();
        check(&k, &ours.narrow(1, 0, c).unwrap(), &rf, 1e-4);
        check(
            &format!("{k}_chmean"),
            &chmean(ours),
            &get("streams.safetensors", &format!("{k}_chmean")),
            1e-4,
        );
    }
}

/// Argmax equality with the README's near-tie rule: a different argmax is accepted when the
/// reference value there is within 1e-5·max|ref| of the reference maximum.
fn check_argmax(
    what: &str,
    ours: [usize; 3],
    reference: &Tensor,
    ref_values_at: impl Fn([usize; 3]) -> f32,
    ref_max: f32,
    ref_absmax: f32,
) {
    let r: Vec<i64> = reference.to_dtype(DType::I64).unwrap().to_vec1().unwrap();
    let r = [r[0] as usize, r[1] as usize, r[2] as usize];
    println!("{what}: ours {ours:?}, reference {r:?}");
    if ours != r {
        let v = ref_values_at(ours);
        assert!(
            v >= ref_max - 1e-5 * ref_absmax,
            "{what}: argmax {ours:?} ≠ reference {r:?} (ref value there {v}, max {ref_max})"
        );
        println!("{what}: near-tie accepted");
    }
}

fn max_abs(v: &[f32]) -> (f32, f32) {
    (
        v.iter().copied().fold(f32::MIN, f32::max),
        v.iter().fold(0f32, |m, x| m.max(x.abs())),
    )
}

#[test]
fn attention_logits_probs_and_argmax_match() {
    let r = attention_run();
    for (i, mode) in ["modeA", "modeB"].iter().enumerate() {
        let logits = r.logits[i].flatten_all().unwrap().unsqueeze(0).unwrap();
        check(
            &format!("attention logits_{mode}"),
            &logits,
            &get("attention.safetensors", &format!("logits_{mode}")),
            5e-4,
        );
        let lv = vec_f32(&logits);
        let probs = softmax(&lv);
        let pt = Tensor::from_vec(probs.clone(), (320, 160, 1), &Device::Cpu).unwrap();
        check(
            &format!("attention probs_{mode}"),
            &pt,
            &get("attention.safetensors", &format!("probs_{mode}")),
            5e-4,
        );
        let a = argmax_first(probs.iter().copied());
        let rl = vec_f32(&get("attention.safetensors", &format!("logits_{mode}")));
        let (m, am) = max_abs(&rl);
        check_argmax(
            &format!("attention argmax_{mode}"),
            [a / 160, a % 160, 0],
            &get("attention.safetensors", &format!("argmax_{mode}")),
            |p| rl[p[0] * 160 + p[1]],
            m,
            am,
        );
    }
}

fn pick_pixel() -> Pixel {
    let p0: Vec<i64> = get("transport.safetensors", "p0")
        .to_dtype(DType::I64)
        .unwrap()
        .to_vec1()
        .unwrap();
    Pixel::new(p0[0] as usize, p0[1] as usize)
}

/// Transport features and logits in modes A and B (one forward of the mode-independent parts).
fn transport_run() -> &'static [(TransportFeatures, Tensor); 2] {
    static R: OnceLock<[(TransportFeatures, Tensor); 2]> = OnceLock::new();
    R.get_or_init(|| {
        let m = model();
        let l = instruction();
        let t = std::time::Instant::now();
        let mut f = m
            .transport
            .features_modes(
                &image_nchw(),
                pick_pixel(),
                &l.key,
                &l.query,
                &[BnMode::Batch, BnMode::Running],
            )
            .unwrap();
        println!("transport features (both modes): {:?}", t.elapsed());
        let b = f.pop().unwrap();
        let a = f.pop().unwrap();
        let (la, lb) = (
            m.transport.correlate(&a).unwrap(),
            m.transport.correlate(&b).unwrap(),
        );
        [(a, la), (b, lb)]
    })
}

/// Argmax over (row, col, rotation) of `[R, H, W]` logits, first maximum in that order.
fn place_argmax(v: &[f32], r: usize, h: usize, w: usize) -> [usize; 3] {
    let order = |i: usize| -> usize { (i % r) * h * w + i / r };
    let best = argmax_first((0..r * h * w).map(|i| v[order(i)]));
    let flat = order(best);
    let pix = flat % (h * w);
    [pix / w, pix % w, flat / (h * w)]
}

#[test]
fn transport_mode_a_matches() {
    let (f, logits) = &transport_run()[0];
    check(
        "key_logits_modeA",
        &f.key,
        &get("transport.safetensors", "key_logits_modeA"),
        1e-4,
    );
    check(
        "query_kernel_modeA",
        &f.kernel,
        &get("transport.safetensors", "query_kernel_modeA"),
        1e-4,
    );
    let rf = get("transport.safetensors", "logits_modeA");
    check(
        "transport logits_modeA",
        &logits.unsqueeze(0).unwrap(),
        &rf,
        5e-4,
    );
    let rv = vec_f32(&rf);
    let (m, am) = max_abs(&rv);
    let ours = place_argmax(&vec_f32(logits), 36, 320, 160);
    check_argmax(
        "transport argmax_modeA",
        ours,
        &get("transport.safetensors", "argmax_modeA"),
        |p| rv[p[2] * 320 * 160 + p[0] * 160 + p[1]],
        m,
        am,
    );
}

#[test]
fn transport_mode_b_matches_selected_rotations() {
    let logits = &transport_run()[1].1;
    let sel: Vec<i64> = get("transport.safetensors", "selected_rotations")
        .to_dtype(DType::I64)
        .unwrap()
        .to_vec1()
        .unwrap();
    let parts: Vec<Tensor> = sel
        .iter()
        .map(|&k| logits.narrow(0, k as usize, 1).unwrap())
        .collect();
    let ours = Tensor::cat(&parts, 0).unwrap().unsqueeze(0).unwrap();
    let rf = get("transport.safetensors", "logits_modeB_selected_rotations");
    check(
        "transport logits_modeB (selected rotations)",
        &ours,
        &rf,
        5e-4,
    );
    let a = place_argmax(&vec_f32(logits), 36, 320, 160);
    let r: Vec<i64> = get("transport.safetensors", "argmax_modeB")
        .to_dtype(DType::I64)
        .unwrap()
        .to_vec1()
        .unwrap();
    println!("transport argmax_modeB: ours {a:?}, reference {r:?}");
    // Only 5 rotations of the reference map are stored: a mismatch is judged on them when the
    // reference argmax rotation is among them, else it must be exact.
    if a != [r[0] as usize, r[1] as usize, r[2] as usize] {
        let rv = vec_f32(&rf);
        let j = sel
            .iter()
            .position(|&k| k as usize == a[2])
            .expect("argmax_modeB differs on a rotation not in the fixture");
        let jr = sel
            .iter()
            .position(|&k| k == r[2])
            .expect("reference rotation not stored");
        let at =
            |j: usize, row: i64, col: i64| rv[j * 320 * 160 + row as usize * 160 + col as usize];
        let (rm, am) = (at(jr, r[0], r[1]), max_abs(&rv).1);
        assert!(
            at(j, a[0] as i64, a[1] as i64) >= rm - 1e-5 * am,
            "argmax_modeB {a:?} vs {r:?}"
        );
    }
}

#[test]
fn act_matches_the_reference_poses() {
    // act()'s decision rule on the logits computed above (the full act() path runs in the
    // agent's tests on a small preset).
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixture_dir().join("transport.json")).unwrap(),
    )
    .unwrap();
    let act = &json["act_modeA"];
    let hwc = vec_f32(&get("attention.safetensors", "image"));
    let (pick, pick_probs, pick_confidence) = pick_from_logits(&attention_run().logits[0]).unwrap();
    let (place, rot_index, place_probs, place_confidence) =
        place_from_logits(&transport_run()[0].1).unwrap();
    let d = Decision {
        pick,
        place,
        rot: cliport::Rotations::EXPERT.index(rot_index),
        pick_confidence,
        place_confidence,
        place_map: place_probs[rot_index * pick_probs.len()..][..pick_probs.len()].to_vec(),
        pick_probs,
    };
    println!(
        "act(): pick {:?} place {:?} rot {} conf {} {}",
        d.pick, d.place, d.rot.k, d.pick_confidence, d.place_confidence
    );
    let px = |v: &serde_json::Value| {
        [
            v[0].as_u64().unwrap() as usize,
            v[1].as_u64().unwrap() as usize,
        ]
    };
    assert_eq!([d.pick.row, d.pick.col], px(&act["pick"]));
    assert_eq!([d.place.row, d.place.col], px(&act["place"]));
    let theta = act["place"][2].as_f64().unwrap();
    assert!((d.rot.k as f64 * std::f64::consts::TAU / 36.0 - theta).abs() < 1e-9);
    // The observation behind the fixture's image: its height channel (channel 3 of 6).
    let obs = cliport::Observation {
        color: vec![0; hwc.len() / 2],
        height: hwc.chunks(6).map(|c| c[3]).collect(),
    };
    let a = cliport::agent::decision_to_action(&d, &obs);
    let close = |x: &[f64], y: &serde_json::Value| {
        x.iter()
            .enumerate()
            .all(|(i, v)| (v - y[i].as_f64().unwrap()).abs() < 1e-9)
    };
    assert!(close(&a.pick.position, &act["pose0_xyz"]), "{:?}", a.pick);
    assert!(
        close(&a.pick.rotation, &act["pose0_quat_xyzw"]),
        "{:?}",
        a.pick
    );
    assert!(close(&a.place.position, &act["pose1_xyz"]), "{:?}", a.place);
    assert!(
        close(&a.place.rotation, &act["pose1_quat_xyzw"]),
        "{:?}",
        a.place
    );
}

#[test]
fn correlation_of_fixture_features_matches_logits() {
    use cliport::nn::ops::correlation::{place_logits, CorrelationMethod};
    let key = get("transport.safetensors", "key_logits_modeA");
    let kernel = get("transport.safetensors", "query_kernel_modeA");
    let t = std::time::Instant::now();
    let ours = place_logits(&key, &kernel, 32, CorrelationMethod::Fft).unwrap();
    println!("FFT correlation + resize + crop: {:?}", t.elapsed());
    let reference = get("transport.safetensors", "logits_modeA")
        .squeeze(0)
        .unwrap();
    check(
        "transport logits from fixture key/kernel",
        &ours,
        &reference,
        5e-4,
    );
}
