//! Fixture location and the comparison metric of the parity README.

#![allow(dead_code)]

use std::path::PathBuf;

/// The fixture directory: `$CLIPORT_PARITY_DIR` when set, else `tests/fixtures/parity`.
pub fn fixture_dir() -> PathBuf {
    match std::env::var_os("CLIPORT_PARITY_DIR") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/parity"),
    }
}

/// `max|ours − ref| / max|ref|` and the flat index of the largest difference.
pub fn rel_err(ours: &[f32], reference: &[f32]) -> (f32, usize) {
    assert_eq!(ours.len(), reference.len(), "length mismatch");
    let max_ref = reference.iter().fold(0f32, |m, v| m.max(v.abs()));
    let (mut worst, mut at) = (0f32, 0usize);
    for (i, (a, b)) in ours.iter().zip(reference).enumerate() {
        let d = (a - b).abs();
        if d > worst || d.is_nan() {
            worst = d;
            at = i;
        }
    }
    (worst / max_ref.max(f32::MIN_POSITIVE), at)
}
