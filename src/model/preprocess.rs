//! Input normalisation inside each stream (spec §1), applied to raw values after padding and
//! rotation.

use candle_core::{Result, Tensor};

/// Transporter colour mean/std (same for R, G, B) of `c/255`.
pub const TRANSPORTER_RGB: (f32, f32) = (0.188_776_31, 0.072_764_66);
/// Transporter height mean/std in metres.
pub const TRANSPORTER_DEPTH: (f32, f32) = (0.005_092_61, 0.009_039_67);
/// CLIP per-channel mean and std of `c/255` (the spec's literals, rounded to f32 on use).
#[allow(clippy::excessive_precision)]
pub const CLIP_MEAN: [f32; 3] = [0.481_454_66, 0.457_827_5, 0.408_210_73];
#[allow(clippy::excessive_precision)]
pub const CLIP_STD: [f32; 3] = [0.268_629_54, 0.261_302_58, 0.275_777_11];

/// `x / 255` as a true division (PyTorch divides; candle's `x / 255.0` multiplies by 1/255).
fn div255(x: &Tensor) -> Result<Tensor> {
    x.broadcast_div(&Tensor::new(255f32, x.device())?)
}

fn affine(x: &Tensor, first_ch: usize, n: usize, mean: &[f32], std: &[f32]) -> Result<Tensor> {
    let dev = x.device();
    let m = Tensor::from_slice(mean, (1, n, 1, 1), dev)?;
    let s = Tensor::from_slice(std, (1, n, 1, 1), dev)?;
    x.narrow(1, first_ch, n)?
        .broadcast_sub(&m)?
        .broadcast_div(&s)
}

/// Spatial-stream normalisation of a raw `[N, 6, H, W]` tensor.
pub fn transporter(x: &Tensor) -> Result<Tensor> {
    let (rm, rs) = TRANSPORTER_RGB;
    let (dm, ds) = TRANSPORTER_DEPTH;
    let rgb = affine(&div255(&x.narrow(1, 0, 3)?)?, 0, 3, &[rm; 3], &[rs; 3])?;
    let c = x.dim(1)?;
    let depth = affine(x, 3, c - 3, &vec![dm; c - 3], &vec![ds; c - 3])?;
    Tensor::cat(&[rgb, depth], 1)
}

/// CLIP normalisation of the colour channels of a raw `[N, ≥3, H, W]` tensor → `[N, 3, H, W]`.
pub fn clip_rgb(x: &Tensor) -> Result<Tensor> {
    affine(&div255(&x.narrow(1, 0, 3)?)?, 0, 3, &CLIP_MEAN, &CLIP_STD)
}
