//! Parity of the CLIPort model with the original (streams, attention, transport, act()).
//!
//! Full-size forwards are heavy: each is run once per test binary and shared (OnceLock).

use crate::common::{fixture_dir, rel_err};
use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use cliport::checkpoint::FormulaBackend;
use cliport::model::spatial::{SpatialStream, SpatialWidths};
use cliport::model::warp::{Rotation, WarpTable};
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

fn formula_vb() -> VarBuilder<'static> {
    VarBuilder::from_backend(Box::new(FormulaBackend::new()), DType::F32, Device::Cpu)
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

struct SpatialOut {
    out: Tensor,
    lat: Vec<Tensor>,
}

fn spatial_attention() -> &'static SpatialOut {
    static S: OnceLock<SpatialOut> = OnceLock::new();
    S.get_or_init(|| {
        let vb = formula_vb().pp("attention").pp("attn_stream_one");
        let s = SpatialStream::load(vb, 6, 1, &SpatialWidths::scaled(1.0)).unwrap();
        let t = std::time::Instant::now();
        let (out, lat) = s
            .forward(&get("streams.safetensors", "stream_input"))
            .unwrap();
        println!("spatial stream 320x320 forward: {:?}", t.elapsed());
        SpatialOut { out, lat }
    })
}

#[test]
fn spatial_stream_matches() {
    let s = spatial_attention();
    check(
        "spatial_out",
        &s.out,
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
        let r = get("streams.safetensors", &format!("spatial_{n}"));
        let k = r.dim(1).unwrap();
        check(
            &format!("spatial_{n}"),
            &s.lat[i].narrow(1, 0, k).unwrap(),
            &r,
            1e-4,
        );
        check(
            &format!("spatial_{n}_chmean"),
            &chmean(&s.lat[i]),
            &get("streams.safetensors", &format!("spatial_{n}_chmean")),
            1e-4,
        );
    }
}

#[test]
fn correlation_of_fixture_features_matches_logits() {
    use cliport::model::correlation::{place_logits, CorrelationMethod};
    let key = get("transport.safetensors", "key_logits_modeA");
    let kernel = get("transport.safetensors", "query_kernel_modeA");
    let t = std::time::Instant::now();
    let ours = place_logits(&key, &kernel, 32, CorrelationMethod::Fft).unwrap();
    println!("FFT correlation + resize + crop: {:?}", t.elapsed());
    let reference = get("transport.safetensors", "logits_modeA").squeeze(0).unwrap();
    check("transport logits from fixture key/kernel", &ours, &reference, 5e-4);
}
