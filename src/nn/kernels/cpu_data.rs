//! The one way the hand-written CPU kernels read a tensor: its contiguous f32 values,
//! borrowed from candle's storage without a copy.

use candle_core::{CpuStorage, Layout, Result, Storage, Tensor};

/// The values a contiguous layout covers in an f32 CPU storage.
pub fn f32s<'a>(s: &'a CpuStorage, l: &Layout) -> Result<&'a [f32]> {
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("expected a contiguous tensor"),
    }
}

/// As [`f32s`] for a storage of any device (an error unless it is the CPU's).
pub fn storage_f32s<'a>(s: &'a Storage, l: &Layout) -> Result<&'a [f32]> {
    match s {
        Storage::Cpu(c) => f32s(c, l),
        _ => candle_core::bail!("this kernel runs on the CPU only"),
    }
}

/// Runs `f` on a contiguous f32 CPU tensor's values (its storage read-locked meanwhile).
pub fn with_f32s<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
    let (storage, layout) = t.storage_and_layout();
    f(storage_f32s(&storage, layout)?)
}
