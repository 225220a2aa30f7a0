//! Column matrices ([`Columns`]: im2col and its adjoint, the one implementation for inference
//! and training), and the inference-only convolutions on them (no gradient tracked; training
//! uses the fused op of [`crate::nn::ops::conv`]), with the bias added as the result is written:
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
use crate::nn::kernels::gemm::{sgemm, Mat};
use crate::nn::kernels::scratch::{output_buffer, with_scratch};
use crate::nn::plan::{self, Algorithm, ConvShape, Mode};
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
    let epilogue = bias.map_or(direct::Epilogue::None, |b| direct::Epilogue::Bias(b, false));
    // Every value is written by the kernel.
    // SAFETY: every value is written below before any is read.
    let mut out = unsafe { output_buffer(b * n_out) };
    let done = with_f32s(x, |xd| {
        with_f32s(w_mat, |wd| {
            let packed = direct::pack(&d, wd);
            let run =
                |(img, y): (&[f32], &mut [f32])| direct::forward(&d, img, &packed, epilogue, y);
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

/// Images with at most this many output pixels are copied into column matrices through a
/// table of taps ([`Geometry::tap_table`]).
const TAP_TABLE_UP_TO: usize = 64;

/// The geometry of one convolution's column matrices (`[C·k·k, columns]`, row `r` = channel
/// `r / k²`, tap `(r / k mod k, r mod k)`), shared by the inference bands ([`conv2d_im2col`]) and
/// the training op ([`crate::nn::ops::conv`]), with the adjoint (col2im) the backward needs.
#[derive(Debug, Clone, Copy)]
pub struct Columns {
    c: usize,
    h: usize,
    w: usize,
    k: usize,
    s: usize,
    p: usize,
    ho: usize,
    wo: usize,
}

impl Columns {
    /// Images `[C, H, W]`, a `k × k` kernel at stride `s ≥ 1`, zero padding `p` (the kernel
    /// must fit: `H + 2p ≥ k`, `W + 2p ≥ k`).
    pub fn new(c: usize, h: usize, w: usize, k: usize, s: usize, p: usize) -> Self {
        let s1 = s.max(1);
        Self {
            c,
            h,
            w,
            k,
            s: s1,
            p,
            ho: (h + 2 * p).saturating_sub(k) / s1 + 1,
            wo: (w + 2 * p).saturating_sub(k) / s1 + 1,
        }
    }

    /// Rows of the column matrix, `C·k²`.
    pub fn kk(&self) -> usize {
        self.c * self.k * self.k
    }

    /// Output pixels per image.
    pub fn npix(&self) -> usize {
        self.ho * self.wo
    }

    /// A 1×1, stride-1, unpadded convolution reads the image itself as its column matrix.
    fn plain(&self) -> bool {
        self.k == 1 && self.s == 1 && self.p == 0
    }

    /// Row `r` of the column matrix for the virtual rows `vr0 .. vr0 + nr` (image `vr / Ho`,
    /// output row `vr mod Ho`) of the batch `x [B, C, H, W]`: `dst` gets `nr · Wo` values, every
    /// one written (a copy or a zero).
    pub fn fill_row(&self, x: &[f32], r: usize, (vr0, nr): (usize, usize), dst: &mut [f32]) {
        let (k, hw) = (self.k, self.h * self.w);
        let (ci, ky, kx) = (r / (k * k), (r / k) % k, r % k);
        let (lo, hi) = self.valid_cols(kx);
        for j in 0..nr {
            let (bi, oy) = ((vr0 + j) / self.ho, (vr0 + j) % self.ho);
            let dst = &mut dst[j * self.wo..][..self.wo];
            let iy = (oy * self.s + ky) as isize - self.p as isize;
            if iy < 0 || iy >= self.h as isize {
                dst.fill(0.0);
                continue;
            }
            let plane = &x[(bi * self.c + ci) * hw..][..hw];
            let src = &plane[iy as usize * self.w..][..self.w];
            dst[..lo].fill(0.0);
            dst[hi..].fill(0.0);
            if lo < hi {
                let ix0 = lo * self.s + kx - self.p;
                if self.s == 1 {
                    dst[lo..hi].copy_from_slice(&src[ix0..ix0 + (hi - lo)]);
                } else {
                    let picked = src[ix0..].iter().step_by(self.s);
                    for (d, &v) in dst[lo..hi].iter_mut().zip(picked) {
                        *d = v;
                    }
                }
            }
        }
    }

    /// The column matrix `[C·k·k, G·Ho·Wo]` of the images `i0 .. i0+G` of the batch `x` side by
    /// side (image `j`'s columns at `j·Ho·Wo`), through `table` ([`Self::tap_table`]) for tiny
    /// images.
    pub fn images(
        &self,
        x: &[f32],
        (i0, imgs): (usize, usize),
        cols: &mut [f32],
        table: Option<&[i32]>,
    ) {
        let (chw, n) = (self.c * self.h * self.w, self.npix());
        let wide = imgs * n;
        if let (Some(t), false) = (table, self.plain()) {
            // Tiny images through the tap table: each row's channel and taps found once for
            // all the images, then each image's gather.
            let (kk, hw) = (self.k * self.k, self.h * self.w);
            for r in 0..self.kk() {
                let (ci, taps) = (r / kk, &t[(r % kk) * n..][..n]);
                for (j, dst) in cols[r * wide..][..wide].chunks_exact_mut(n).enumerate() {
                    let plane = &x[(i0 + j) * chw + ci * hw..][..hw];
                    for (d, &ix) in dst.iter_mut().zip(taps) {
                        *d = if ix >= 0 { plane[ix as usize] } else { 0.0 };
                    }
                }
            }
            return;
        }
        if self.plain() {
            for j in 0..imgs {
                let img = &x[(i0 + j) * chw..][..chw];
                for (r, src) in img.chunks(n).enumerate() {
                    cols[r * wide + j * n..][..n].copy_from_slice(src);
                }
            }
            return;
        }
        for r in 0..self.kk() {
            self.fill_row(
                x,
                r,
                (i0 * self.ho, imgs * self.ho),
                &mut cols[r * wide..][..wide],
            );
        }
    }

    /// im2col of one image `[C, H, W]` into `cols [C·k·k, Ho·Wo]` (every element written).
    pub fn image(&self, img: &[f32], cols: &mut [f32]) {
        self.images(img, (0, 1), cols, self.tap_table().as_deref());
    }

    /// The output columns `lo..hi` whose tap `kx` falls inside the image: `0 ≤ ox·s + kx − p < W`.
    pub fn valid_cols(&self, kx: usize) -> (usize, usize) {
        let lo = if kx >= self.p {
            0
        } else {
            (self.p - kx).div_ceil(self.s)
        };
        let hi = (self.w + self.p).saturating_sub(kx).div_ceil(self.s);
        let (lo, hi) = (lo.min(self.wo), hi.min(self.wo));
        (lo, hi.max(lo))
    }

    /// For a small image (at most `TAP_TABLE_UP_TO` output pixels): for each tap `(ky, kx)`
    /// and output pixel, the input offset in a plane, or −1 in the padding. Copying through it
    /// beats the row-by-row copies, which are a few values each there.
    pub fn tap_table(&self) -> Option<Vec<i32>> {
        if self.npix() > TAP_TABLE_UP_TO {
            return None;
        }
        let mut t = Vec::with_capacity(self.k * self.k * self.npix());
        for ky in 0..self.k {
            for kx in 0..self.k {
                for oy in 0..self.ho {
                    for ox in 0..self.wo {
                        let iy = (oy * self.s + ky) as isize - self.p as isize;
                        let ix = (ox * self.s + kx) as isize - self.p as isize;
                        let inside = (0..self.h as isize).contains(&iy)
                            && (0..self.w as isize).contains(&ix);
                        t.push(if inside {
                            (iy * self.w as isize + ix) as i32
                        } else {
                            -1
                        });
                    }
                }
            }
        }
        Some(t)
    }

    /// Adds the column-matrix gradient `gcols [C·k·k, Ho·Wo]` back onto one image's gradient
    /// `[C, H, W]` (the adjoint of [`Self::image`]).
    pub fn col2im(&self, gcols: &[f32], img: &mut [f32]) {
        match self.tap_table() {
            Some(t) => self.col2im_images(gcols, 1, img, (img.len(), 0), &t),
            None => self.col2im_at(gcols, self.npix(), 0, img),
        }
    }

    /// Adds the column-matrix gradient of `imgs` tiny images side by side (`[C·k·k,
    /// imgs·Ho·Wo]`, as [`Self::images`] through `table` made it) onto their
    /// gradients: image `j`'s channel `c` at `images[j·chw + first + c·H·W ..]`. Each row's
    /// channel and taps are found once for all the images.
    pub fn col2im_images(
        &self,
        gcols: &[f32],
        imgs: usize,
        images: &mut [f32],
        (chw, first): (usize, usize),
        table: &[i32],
    ) {
        let (kk, n, hw) = (self.k * self.k, self.npix(), self.h * self.w);
        for r in 0..self.kk() {
            let (ci, taps) = (r / kk, &table[(r % kk) * n..][..n]);
            for (j, row) in gcols[r * imgs * n..][..imgs * n]
                .chunks_exact(n)
                .enumerate()
            {
                let plane = &mut images[j * chw + first + ci * hw..][..hw];
                for (&g, &ix) in row.iter().zip(taps) {
                    if ix >= 0 {
                        plane[ix as usize] += g;
                    }
                }
            }
        }
    }

    /// As [`Self::col2im`] from the columns `off .. off + Ho·Wo` of rows `stride` long, row
    /// by row of the image (images small enough for a table of taps go through
    /// [`Self::col2im_images`]).
    pub fn col2im_at(&self, gcols: &[f32], stride: usize, off: usize, img: &mut [f32]) {
        let (k, n, hw) = (self.k, self.npix(), self.h * self.w);
        for r in 0..self.kk() {
            let row = &gcols[r * stride + off..][..n];
            let (ci, ky, kx) = (r / (k * k), (r / k) % k, r % k);
            let plane = &mut img[ci * hw..][..hw];
            let (lo, hi) = self.valid_cols(kx);
            if lo >= hi {
                continue;
            }
            for oy in 0..self.ho {
                let iy = (oy * self.s + ky) as isize - self.p as isize;
                if iy < 0 || iy >= self.h as isize {
                    continue;
                }
                let src = &row[oy * self.wo..][..self.wo];
                let dst = &mut plane[iy as usize * self.w..][..self.w];
                let ix0 = lo * self.s + kx - self.p;
                if self.s == 1 {
                    for (d, g) in dst[ix0..ix0 + (hi - lo)].iter_mut().zip(&src[lo..hi]) {
                        *d += g;
                    }
                } else {
                    let targets = dst[ix0..].iter_mut().step_by(self.s);
                    for (d, g) in targets.zip(&src[lo..hi]) {
                        *d += g;
                    }
                }
            }
        }
    }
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
    let columns = Columns::new(c, h, w, k, s, p);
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
                    let fill =
                        |r: usize, dst_row: &mut [f32]| columns.fill_row(xd, r, (vr0, nr), dst_row);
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
