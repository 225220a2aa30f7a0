//! Inference-only convolution on the CPU (no gradient tracked; training uses the fused op of
//! [`crate::nn::ops::conv`]), with the bias added as the result is written:
//! - [`conv2d_im2col`]: a hand-written im2col (row copies, zero padding, any stride) into bands
//!   of at most a few million elements, each followed by one GEMM in which the batch is folded
//!   into the columns;
//! - [`conv2d_pointwise`]: a plain 1×1 convolution as matrix products, the batch folded into
//!   the columns when its images are small.
//!
//! Narrow layers (the small presets' CLIP and streams: a few channels over a large image) go
//! to the direct kernels of [`crate::nn::kernels::direct`] instead, which read a padded copy of each
//! image rather than a `C·k²`-times larger column matrix.
//!
//! Column matrices and partial products live in per-thread scratch memory
//! ([`crate::nn::kernels::scratch`]), so a call allocates its output only.

use crate::nn::kernels::cpu_data::with_f32s;
use crate::nn::kernels::direct;
use crate::nn::plan::{self, Algorithm, ConvShape, Mode};
use crate::nn::kernels::gemm::{sgemm, Mat};
use crate::nn::kernels::scratch::{output_buffer, with_scratch};
use crate::threads::kernel_threads;
use candle_core::{DType, Device, Result, Tensor};
use rayon::prelude::*;

/// Elements of one band of the column matrix.
const BAND_ELEMS: usize = 2 << 20;

/// Below this many pixels per image, a batched 1×1 convolution gathers its images into one
/// matrix (one tall product instead of many thin ones).
const FOLD_BELOW: usize = 1024;

/// The f32 values of an optional `[O]` bias (checked against `o`).
fn bias_values(bias: Option<&Tensor>, o: usize) -> Result<Option<Vec<f32>>> {
    let Some(b) = bias else { return Ok(None) };
    let v = b.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
    if v.len() != o {
        candle_core::bail!("conv: bias has {} values for {o} channels", v.len());
    }
    Ok(Some(v))
}

/// The convolution by the direct kernels, where [`plan::conv_algorithm`] gives it to them
/// (narrow layers, one thread or one image per thread): `None` elsewhere.
#[allow(clippy::too_many_arguments)]
fn conv2d_direct(
    x: &Tensor,
    w_mat: &Tensor,
    bias: Option<&[f32]>,
    (b, c, h, w): (usize, usize, usize, usize),
    o: usize,
    k: usize,
    s: usize,
    p: usize,
) -> Option<Result<Tensor>> {
    let threads = kernel_threads();
    let shape = ConvShape {
        b,
        c,
        h,
        w,
        o,
        k,
        s,
        p,
    };
    if plan::conv_algorithm(shape, threads, Mode::Inference) != Algorithm::Direct {
        return None;
    }
    let d = direct::Shape {
        c,
        h,
        w,
        o,
        k,
        p,
        s,
    };
    let n_out = o * d.ho() * d.wo();
    let epilogue = bias.map_or(direct::Epilogue::None, |b| {
        direct::Epilogue::Bias(b, false)
    });
    // Every value is written by the kernel.
    let mut out = output_buffer(b * n_out);
    let done = with_f32s(x, |xd| {
        with_f32s(w_mat, |wd| {
            let packed = direct::pack(&d, wd);
            let run = |(img, y): (&[f32], &mut [f32])| {
                direct::forward(&d, img, &packed, epilogue, y)
            };
            if threads > 1 {
                xd.par_chunks(c * h * w)
                    .zip(out.par_chunks_mut(n_out))
                    .for_each(run);
            } else {
                xd.chunks(c * h * w)
                    .zip(out.chunks_mut(n_out))
                    .for_each(run);
            }
            Ok(())
        })
    });
    Some(done.and_then(|()| Tensor::from_vec(out, (b, o, d.ho(), d.wo()), &Device::Cpu)))
}

/// Copies `src` into `dst`, adding `b`.
fn write_biased(dst: &mut [f32], src: &[f32], b: f32) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = s + b;
    }
}

/// `x [B, C, H, W]` ⋆ `w_mat [O, C·k·k]` (+ `bias [O]`), stride `s`, zero padding `p` →
/// `[B, O, Ho, Wo]`.
pub fn conv2d_im2col(
    x: &Tensor,
    w_mat: &Tensor,
    bias: Option<&Tensor>,
    k: usize,
    s: usize,
    p: usize,
) -> Result<Tensor> {
    let x = x.to_dtype(DType::F32)?.contiguous()?;
    let w_mat = w_mat.to_dtype(DType::F32)?.contiguous()?;
    let (b, c, h, w) = x.dims4()?;
    let (o, kk) = w_mat.dims2()?;
    if kk != c * k * k {
        candle_core::bail!("conv: weight has {kk} columns, input needs {}", c * k * k);
    }
    if s == 0 || h + 2 * p < k || w + 2 * p < k {
        candle_core::bail!(
            "conv: a {h}×{w} input does not fit a {k}×{k} kernel (stride {s}, padding {p})"
        );
    }
    let bias = bias_values(bias, o)?;
    if let Some(y) = conv2d_direct(&x, &w_mat, bias.as_deref(), (b, c, h, w), o, k, s, p) {
        return y;
    }
    let ho = (h + 2 * p - k) / s + 1;
    let wo = (w + 2 * p - k) / s + 1;
    let vrows = b * ho; // virtual rows: (image, output row)
    let rows_per_band = (BAND_ELEMS / (kk * wo).max(1)).clamp(1, vrows);
    let mut out = vec![0f32; b * o * ho * wo];
    let threads = kernel_threads();
    with_f32s(&x, |xd| {
        with_f32s(&w_mat, |wd| {
            let max_cols = rows_per_band * wo;
            with_scratch((kk + o) * max_cols, |buf| {
                let mut vr0 = 0;
                while vr0 < vrows {
                    let nr = rows_per_band.min(vrows - vr0);
                    let ncol = nr * wo;
                    let (cols, rd) = buf.split_at_mut(kk * max_cols);
                    let (cols, rd) = (&mut cols[..kk * ncol], &mut rd[..o * ncol]);
                    // Every element of a column row is written: a copy or a zero.
                    let fill = |r: usize, dst_row: &mut [f32]| {
                        let (ci, ky, kx) = (r / (k * k), (r / k) % k, r % k);
                        for j in 0..nr {
                            let vr = vr0 + j;
                            let (bi, oy) = (vr / ho, vr % ho);
                            let dst = &mut dst_row[j * wo..(j + 1) * wo];
                            let iy = (oy * s + ky) as isize - p as isize;
                            if iy < 0 || iy >= h as isize {
                                dst.fill(0.0);
                                continue;
                            }
                            let src = &xd[((bi * c + ci) * h + iy as usize) * w..][..w];
                            if s == 1 {
                                // ix = ox + kx − p; the valid ox range is one copy.
                                let lo = p.saturating_sub(kx).min(wo);
                                let hi = (w + p).saturating_sub(kx).min(wo).max(lo);
                                dst[..lo].fill(0.0);
                                dst[hi..].fill(0.0);
                                if lo < hi {
                                    let ix0 = lo + kx - p;
                                    dst[lo..hi].copy_from_slice(&src[ix0..ix0 + (hi - lo)]);
                                }
                            } else {
                                for (ox, d) in dst.iter_mut().enumerate() {
                                    let ix = (ox * s + kx) as isize - p as isize;
                                    *d = if ix >= 0 && (ix as usize) < w {
                                        src[ix as usize]
                                    } else {
                                        0.0
                                    };
                                }
                            }
                        }
                    };
                    if threads > 1 && kk * ncol >= 1 << 16 {
                        cols.par_chunks_mut(ncol)
                            .enumerate()
                            .for_each(|(r, row)| fill(r, row));
                    } else {
                        cols.chunks_mut(ncol)
                            .enumerate()
                            .for_each(|(r, row)| fill(r, row));
                    }
                    sgemm(
                        rd,
                        Mat::rows(wd, o, kk),
                        Mat::rows(cols, kk, ncol),
                        false,
                        threads,
                    );
                    for oc in 0..o {
                        let bv = bias.as_ref().map_or(0.0, |v| v[oc]);
                        for j in 0..nr {
                            let vr = vr0 + j;
                            let (bi, oy) = (vr / ho, vr % ho);
                            let dst = &mut out[((bi * o + oc) * ho + oy) * wo..][..wo];
                            write_biased(dst, &rd[oc * ncol + j * wo..][..wo], bv);
                        }
                    }
                    vr0 += nr;
                }
            });
            Ok(())
        })
    })?;
    Tensor::from_vec(out, (b, o, ho, wo), &Device::Cpu)
}

/// A 1×1, stride-1, unpadded convolution: `w_mat [O, C]` × `x [B, C, H·W]` (+ `bias [O]`).
pub fn conv2d_pointwise(x: &Tensor, w_mat: &Tensor, bias: Option<&Tensor>) -> Result<Tensor> {
    let x = x.to_dtype(DType::F32)?.contiguous()?;
    let w_mat = w_mat.to_dtype(DType::F32)?.contiguous()?;
    let (b, c, h, w) = x.dims4()?;
    let (o, ci) = w_mat.dims2()?;
    if ci != c {
        candle_core::bail!("conv: a 1×1 weight for {ci} channels given {c}");
    }
    let bias = bias_values(bias, o)?;
    if let Some(y) = conv2d_direct(&x, &w_mat, bias.as_deref(), (b, c, h, w), o, 1, 1, 0) {
        return y;
    }
    let n = h * w;
    let mut out = vec![0f32; b * o * n];
    let threads = kernel_threads();
    with_f32s(&x, |xd| {
        with_f32s(&w_mat, |wd| {
            let wm = Mat::rows(wd, o, c);
            if b == 1 || n >= FOLD_BELOW {
                for (img, y) in xd.chunks(c * n).zip(out.chunks_mut(o * n)) {
                    sgemm(y, wm, Mat::rows(img, c, n), false, threads);
                    if let Some(bv) = &bias {
                        for (row, &bb) in y.chunks_mut(n).zip(bv) {
                            row.iter_mut().for_each(|v| *v += bb);
                        }
                    }
                }
                return Ok(());
            }
            // Small images: [C, B·n] in, one product, [O, B·n] out.
            let cols_n = b * n;
            with_scratch((c + o) * cols_n, |buf| {
                let (cols, rd) = buf.split_at_mut(c * cols_n);
                for (bi, img) in xd.chunks(c * n).enumerate() {
                    for (ch, plane) in img.chunks(n).enumerate() {
                        cols[ch * cols_n + bi * n..][..n].copy_from_slice(plane);
                    }
                }
                sgemm(rd, wm, Mat::rows(cols, c, cols_n), false, threads);
                for (bi, y) in out.chunks_mut(o * n).enumerate() {
                    for (oc, row) in y.chunks_mut(n).enumerate() {
                        let bv = bias.as_ref().map_or(0.0, |v| v[oc]);
                        write_biased(row, &rd[oc * cols_n + bi * n..][..n], bv);
                    }
                }
            });
            Ok(())
        })
    })?;
    Tensor::from_vec(out, (b, o, h, w), &Device::Cpu)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_tap_kernel_is_identity() {
        let dev = Device::Cpu;
        let x = Tensor::arange(0f32, 12.0, &dev)
            .unwrap()
            .reshape((1, 1, 3, 4))
            .unwrap();
        let mut w = vec![0f32; 9];
        w[4] = 1.0;
        let wm = Tensor::from_vec(w, (1, 9), &dev).unwrap();
        let y = conv2d_im2col(&x, &wm, None, 3, 1, 1).unwrap();
        assert_eq!(
            y.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            (0..12).map(|v| v as f32).collect::<Vec<_>>()
        );
    }

    /// Both convolutions against candle's `conv2d` (+ bias): narrow layers over rows of 16 or
    /// more (the direct kernels), wide ones and small images (im2col or the 1×1 products),
    /// with and without a bias, one image and several.
    #[test]
    fn both_paths_equal_candle() {
        use crate::nn::compare::formula_values as values_of;
        let dev = Device::Cpu;
        for &(b, c, h, w, o, k, s, p, with_bias) in &[
            (3, 4, 9, 20, 5, 3, 1, 1, true),
            (2, 3, 11, 40, 8, 3, 2, 1, false),
            (1, 2, 5, 17, 3, 3, 1, 1, true),
            (2, 4, 6, 16, 4, 1, 1, 0, true),
            (2, 5, 4, 33, 3, 1, 2, 0, false),
            (2, 20, 6, 18, 24, 3, 1, 1, true),
            (2, 3, 5, 6, 4, 3, 1, 1, true),
            (3, 6, 4, 5, 7, 1, 1, 0, false),
        ] {
            let x = Tensor::from_vec(values_of(&[b, c, h, w], 1), (b, c, h, w), &dev).unwrap();
            let wt = Tensor::from_vec(values_of(&[o, c, k, k], 2), (o, c, k, k), &dev).unwrap();
            let bias = Tensor::from_vec(values_of(&[o], 3), o, &dev).unwrap();
            let bias = with_bias.then_some(&bias);
            let wm = wt.reshape((o, c * k * k)).unwrap();
            let ours = if k == 1 && s == 1 {
                conv2d_pointwise(&x, &wm, bias).unwrap()
            } else {
                conv2d_im2col(&x, &wm, bias, k, s, p).unwrap()
            };
            let mut theirs = x.conv2d(&wt, p, s, 1, 1).unwrap();
            if let Some(bias) = bias {
                theirs = theirs
                    .broadcast_add(&bias.reshape((1, o, 1, 1)).unwrap())
                    .unwrap();
            }
            assert_eq!(
                ours.dims(),
                theirs.dims(),
                "b{b} c{c} {h}x{w} o{o} k{k} s{s}"
            );
            let d = crate::nn::compare::max_abs_diff(&ours, &theirs).unwrap();
            let scale = crate::nn::compare::max_abs(&theirs).unwrap().max(1e-3);
            assert!(
                d <= 1e-5 * scale,
                "b{b} c{c} {h}x{w} o{o} k{k} s{s}: {d} against {scale}"
            );
        }
    }
}
