//! `cliport::checkpoint`: torch zip and safetensors readers and the key/shape check.

use crate::torch_writer::{self, contiguous_strides, f16_storage, f32_storage, i64_storage, View};
use candle_core::{DType, Tensor};
use cliport::checkpoint::{read_torch_zip, read_weights, CheckpointError};
use std::path::{Path, PathBuf};

fn samples() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/parity/ckpt")
}

fn values(t: &Tensor) -> Vec<f64> {
    t.to_dtype(DType::F64)
        .and_then(|t| t.flatten_all())
        .and_then(|t| t.to_vec1::<f64>())
        .expect("numeric tensor")
}

#[test]
fn sample_checkpoints_read_back_as_expected() {
    let expected = read_weights(&samples().join("sample-lightning.expected.safetensors"))
        .expect("expected safetensors");
    for name in ["sample-lightning.ckpt", "sample-lightning-v1.ckpt"] {
        let sd = read_weights(&samples().join(name)).expect(name);
        assert_eq!(sd.len(), expected.len(), "{name}: number of tensors");
        for (k, want) in expected.iter() {
            let got = sd.get(k).unwrap_or_else(|| panic!("{name}: {k} missing"));
            assert_eq!(got.dims(), want.dims(), "{name}: {k} shape");
            assert_eq!(got.dtype(), want.dtype(), "{name}: {k} dtype");
            assert_eq!(values(got), values(want), "{name}: {k} values");
        }
        // The raw reader keeps the stored half precision of the CLIP tensors.
        let raw = read_torch_zip(&samples().join(name)).expect(name);
        let clip_key = "attention.attn_stream_two.clip_rn50.visual.conv1.weight";
        assert_eq!(raw.get(clip_key).map(|t| t.dtype()), Some(DType::F16));
    }
}

/// A checkpoint with f16/f32/i64 storages, a storage shared by an offset view and a transposed
/// (non-contiguous) view, and non-tensor entries.
fn write_tiny(path: &Path, new_layout: bool) {
    let a: Vec<f32> = (0..24).map(|i| i as f32 * 0.5 - 3.0).collect();
    let h: Vec<f32> = (0..6).map(|i| i as f32 * 0.25).collect();
    let views = vec![
        View {
            key: "net.w".into(),
            storage: 0,
            offset: 0,
            shape: vec![2, 3, 4],
            strides: contiguous_strides(&[2, 3, 4]),
        },
        // rows 1..3 of a [6,4] view: offset 4
        View {
            key: "net.rows".into(),
            storage: 0,
            offset: 4,
            shape: vec![2, 4],
            strides: vec![4, 1],
        },
        // transpose of the [6,4] matrix: [4,6] with strides (1,4)
        View {
            key: "net.t".into(),
            storage: 0,
            offset: 0,
            shape: vec![4, 6],
            strides: vec![1, 4],
        },
        View {
            key: "clip.half".into(),
            storage: 1,
            offset: 0,
            shape: vec![2, 3],
            strides: vec![3, 1],
        },
        View {
            key: "bn.num_batches_tracked".into(),
            storage: 2,
            offset: 0,
            shape: vec![],
            strides: vec![],
        },
    ];
    let storages = vec![f32_storage(&a), f16_storage(&h), i64_storage(&[7])];
    torch_writer::write(path, &views, &storages, new_layout).expect("write checkpoint");
}

#[test]
fn written_checkpoints_with_views() {
    let dir = tempfile::tempdir().expect("tempdir");
    for new_layout in [false, true] {
        let path = dir.path().join(format!("tiny-{new_layout}.ckpt"));
        write_tiny(&path, new_layout);
        let sd = read_weights(&path).expect("read tiny checkpoint");
        assert_eq!(
            sd.keys().collect::<Vec<_>>(),
            vec![
                "net.w",
                "net.rows",
                "net.t",
                "clip.half",
                "bn.num_batches_tracked"
            ]
        );
        let a: Vec<f64> = (0..24).map(|i| i as f64 * 0.5 - 3.0).collect();
        let get = |k: &str| sd.get(k).unwrap_or_else(|| panic!("{k}"));
        assert_eq!(values(get("net.w")), a);
        assert_eq!(values(get("net.rows")), a[4..12].to_vec());
        let t: Vec<f64> = (0..4)
            .flat_map(|c| (0..6).map(move |r| r * 4 + c))
            .map(|i| a[i])
            .collect();
        assert_eq!(values(get("net.t")), t);
        assert_eq!(get("clip.half").dtype(), DType::F32, "f16 is upcast");
        assert_eq!(
            values(get("clip.half")),
            vec![0.0, 0.25, 0.5, 0.75, 1.0, 1.25]
        );
        assert_eq!(get("bn.num_batches_tracked").dtype(), DType::I64);
        assert_eq!(values(get("bn.num_batches_tracked")), vec![7.0]);
    }
}

fn expect_format_error(path: &Path, what: &str) {
    match read_weights(path) {
        // A broken format rule (truncated data, bad header) is a `Rule` error naming it.
        Err(CheckpointError::Format { .. } | CheckpointError::Rule { .. }) => {}
        other => panic!("{what}: expected a Format or Rule error, got {other:?}"),
    }
}

#[test]
fn broken_files_give_format_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    let good = dir.path().join("good.ckpt");
    write_tiny(&good, true);
    let bytes = std::fs::read(&good).expect("read");

    let truncated = dir.path().join("truncated.ckpt");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).expect("write");
    expect_format_error(&truncated, "truncated zip");

    // Garbage pickle.
    let views = vec![];
    let bad_pickle = dir.path().join("badpickle.ckpt");
    torch_writer::write(&bad_pickle, &views, &[], false).expect("write");
    let mut raw = std::fs::read(&bad_pickle).expect("read");
    let pos = raw
        .windows(2)
        .position(|w| w == [0x80, 2])
        .expect("pickle start");
    raw[pos + 2] = 0xff;
    std::fs::write(&bad_pickle, &raw).expect("write");
    expect_format_error(&bad_pickle, "corrupt pickle");

    // A storage shorter than its tensor.
    let short = dir.path().join("short.ckpt");
    let mut s = f32_storage(&[1.0, 2.0, 3.0, 4.0]);
    let views = vec![View {
        key: "w".into(),
        storage: 0,
        offset: 0,
        shape: vec![4],
        strides: vec![1],
    }];
    s.bytes.truncate(8);
    // The pickle says 2 elements now; the view needs 4.
    torch_writer::write(&short, &views, &[s], false).expect("write");
    expect_format_error(&short, "view beyond its storage");

    // Neither a zip nor safetensors.
    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"this is not a weight file at all").expect("write");
    expect_format_error(&junk, "junk");

    // Truncated safetensors.
    let st = dir.path().join("t.safetensors");
    read_weights(&good)
        .expect("good")
        .save_safetensors(&st)
        .expect("save");
    let raw = std::fs::read(&st).expect("read");
    std::fs::write(&st, &raw[..raw.len() - 10]).expect("write");
    expect_format_error(&st, "truncated safetensors");

    // Missing file.
    assert!(matches!(
        read_weights(&dir.path().join("nope.ckpt")),
        Err(CheckpointError::Io { .. })
    ));
}

#[test]
fn key_check_reports_everything() {
    let sd = read_weights(&samples().join("sample-lightning.ckpt")).expect("sample");
    let mut expected: Vec<(String, Vec<usize>)> = sd
        .iter()
        .map(|(k, t)| (k.to_string(), t.dims().to_vec()))
        .collect();
    assert!(sd.check(&expected).is_ok());
    expected[0].1 = vec![1, 2, 3];
    let dropped = expected.remove(1);
    expected.push(("attention.extra.weight".into(), vec![4]));
    let err = sd.check(&expected).expect_err("mismatch");
    let msg = err.to_string();
    assert!(
        msg.contains("1 missing, 1 unexpected, 1 of the wrong shape"),
        "{msg}"
    );
    assert!(
        msg.contains("attention.extra.weight") && msg.contains(&dropped.0),
        "{msg}"
    );
    // Prefix selection.
    let clip = sd
        .with_prefix("attention.attn_stream_two.clip_rn50")
        .expect("prefix");
    assert_eq!(clip.len(), 2);
    assert!(clip.get("visual.conv1.weight").is_some());
}
