//! Bilinear resampling with PyTorch's two conventions (spec `model.md` §2 "Resampling operators"),
//! separable, as index selections and weighted sums (so gradients flow through it).

use crate::nn::kernels::scratch::{output_buffer, with_scratch};
use candle_core::{Device, Result, Tensor};

/// For each output index along one axis: the two source indices and their weights.
struct AxisTaps {
    i0: Vec<u32>,
    i1: Vec<u32>,
    w0: Vec<f32>,
    w1: Vec<f32>,
}

/// The outputs `lo..hi` of one axis whose taps are regular ([`AxisTaps::regular`]): output
/// `lo + r + period·t` reads inputs `phases[r].first + t` and `+ 1` with the weights
/// `phases[r].w0[t]`, `phases[r].w1[t]`. Loops over them read contiguous inputs and vectorize.
struct Regular {
    lo: usize,
    hi: usize,
    phases: Vec<Phase>,
}

struct Phase {
    first: usize,
    w0: Vec<f32>,
    w1: Vec<f32>,
}

/// One row resampled along the columns: `dst[j] = src[i0[j]]·w0[j] + src[i1[j]]·w1[j]`, the
/// regular middle in loops that vectorize (the same products and sum per output).
fn resample_row(t: &AxisTaps, reg: Option<&Regular>, src: &[f32], dst: &mut [f32]) {
    let one = |j: usize| src[t.i0[j] as usize] * t.w0[j] + src[t.i1[j] as usize] * t.w1[j];
    let Some(r) = reg else {
        for (j, d) in dst.iter_mut().enumerate() {
            *d = one(j);
        }
        return;
    };
    for j in (0..r.lo).chain(r.hi..dst.len()) {
        dst[j] = one(j);
    }
    let mid = &mut dst[r.lo..r.hi];
    match &r.phases[..] {
        [p] => {
            let (a, b) = (
                &src[p.first..][..mid.len()],
                &src[p.first + 1..][..mid.len()],
            );
            for ((((d, a), b), w0), w1) in mid.iter_mut().zip(a).zip(b).zip(&p.w0).zip(&p.w1) {
                *d = a * w0 + b * w1;
            }
        }
        [p, q] => {
            let n = p.w0.len();
            let (pa, pb) = (&src[p.first..][..n], &src[p.first + 1..][..n]);
            let (qa, qb) = (&src[q.first..][..n], &src[q.first + 1..][..n]);
            let ps = pa.iter().zip(pb).zip(p.w0.iter().zip(&p.w1));
            let qs = qa.iter().zip(qb).zip(q.w0.iter().zip(&q.w1));
            for ((pair, ((a, b), (w0, w1))), ((c, d), (v0, v1))) in
                mid.chunks_exact_mut(2).zip(ps).zip(qs)
            {
                pair[0] = a * w0 + b * w1;
                pair[1] = c * v0 + d * v1;
            }
        }
        _ => unreachable!("regular taps have a period of 1 or 2"),
    }
}

/// The adjoint of [`resample_row`]: `dst[i] = Σ_j g[j]·(w0[j]·[i0[j] = i] + w1[j]·[i1[j] = i])`
/// (every value of `dst` written).
fn unresample_row(t: &AxisTaps, reg: Option<&Regular>, g: &[f32], dst: &mut [f32]) {
    dst.fill(0.0);
    let one = |j: usize, dst: &mut [f32]| {
        dst[t.i0[j] as usize] += g[j] * t.w0[j];
        dst[t.i1[j] as usize] += g[j] * t.w1[j];
    };
    let Some(r) = reg else {
        for j in 0..g.len() {
            one(j, dst);
        }
        return;
    };
    for j in (0..r.lo).chain(r.hi..g.len()) {
        one(j, dst);
    }
    let mid = &g[r.lo..r.hi];
    match &r.phases[..] {
        [p] => {
            for (shift, wts) in [(0, &p.w0), (1, &p.w1)] {
                let d = &mut dst[p.first + shift..][..wts.len()];
                for ((d, g), w) in d.iter_mut().zip(mid).zip(wts) {
                    *d += g * w;
                }
            }
        }
        [p, q] => {
            // Phase ph's outputs are the ph-th of each pair of the middle.
            for (ph, taps) in [(0, p), (1, q)] {
                for (shift, wts) in [(0, &taps.w0), (1, &taps.w1)] {
                    let d = &mut dst[taps.first + shift..][..wts.len()];
                    for ((d, pair), w) in d.iter_mut().zip(mid.chunks_exact(2)).zip(wts) {
                        *d += pair[ph] * w;
                    }
                }
            }
        }
        _ => unreachable!("regular taps have a period of 1 or 2"),
    }
}

impl AxisTaps {
    /// The regular middle of these taps, if they have one ([`Regular`]): outputs `lo..hi`
    /// that read two neighbouring inputs `i0, i0 + 1`, with `i0` stepping by one every
    /// `period` outputs (1: a resize by a pixel or two, as 193 → 192; 2: a doubling). The
    /// first and last two outputs may be irregular (the clamped ends).
    fn regular(&self) -> Option<Regular> {
        let n = self.i0.len();
        for period in [1usize, 2] {
            for lo in 0..3.min(n) {
                for hi in (n.saturating_sub(2)..=n).rev() {
                    let hi = lo + (hi.saturating_sub(lo)) / period * period;
                    if hi < lo + 4 * period {
                        continue;
                    }
                    let fits = (lo..hi).all(|j| {
                        let k = j - lo;
                        self.i1[j] == self.i0[j] + 1
                            && self.i0[j] == self.i0[lo + k % period] + (k / period) as u32
                    });
                    if fits {
                        let phases = (0..period)
                            .map(|r| {
                                let js = (lo + r..hi).step_by(period);
                                Phase {
                                    first: self.i0[lo + r] as usize,
                                    w0: js.clone().map(|j| self.w0[j]).collect(),
                                    w1: js.map(|j| self.w1[j]).collect(),
                                }
                            })
                            .collect();
                        return Some(Regular { lo, hi, phases });
                    }
                }
            }
        }
        None
    }

    fn from_sources(n_in: usize, srcs: impl Iterator<Item = f32>) -> Self {
        let mut t = AxisTaps {
            i0: vec![],
            i1: vec![],
            w0: vec![],
            w1: vec![],
        };
        for src in srcs {
            let i0 = (src.floor() as usize).min(n_in - 1);
            let i1 = if i0 < n_in - 1 { i0 + 1 } else { i0 };
            let l1 = src - i0 as f32;
            t.i0.push(i0 as u32);
            t.i1.push(i1 as u32);
            t.w0.push(1.0 - l1);
            t.w1.push(l1);
        }
        t
    }

    /// `align_corners=True`: `src = dst·(n_in−1)/(n_out−1)`.
    fn align_corners(n_in: usize, n_out: usize) -> Self {
        let scale = if n_out > 1 {
            (n_in as f32 - 1.0) / (n_out as f32 - 1.0)
        } else {
            0.0
        };
        Self::from_sources(n_in, (0..n_out).map(|d| scale * d as f32))
    }

    /// `align_corners=False`: `src = max(0, (dst+0.5)·n_in/n_out − 0.5)`.
    fn half_pixel(n_in: usize, n_out: usize) -> Self {
        let scale = n_in as f32 / n_out as f32;
        Self::from_sources(
            n_in,
            (0..n_out).map(|d| (scale * (d as f32 + 0.5) - 0.5).max(0.0)),
        )
    }

    /// Resamples axis `dim` of the 4-D `x`.
    fn apply(&self, x: &Tensor, dim: usize, dev: &Device) -> Result<Tensor> {
        let n = self.i0.len();
        let mut wshape = [1usize; 4];
        wshape[dim] = n;
        let i0 = Tensor::from_slice(&self.i0, n, dev)?;
        let i1 = Tensor::from_slice(&self.i1, n, dev)?;
        let w0 = Tensor::from_slice(&self.w0, n, dev)?.reshape(&wshape[..])?;
        let w1 = Tensor::from_slice(&self.w1, n, dev)?.reshape(&wshape[..])?;
        let a = x.index_select(&i0, dim)?.broadcast_mul(&w0)?;
        let b = x.index_select(&i1, dim)?.broadcast_mul(&w1)?;
        a + b
    }
}

/// `F.interpolate(x, size=(h, w), mode='bilinear', align_corners)` for NCHW `x`.
/// Columns are interpolated first, then rows, as PyTorch's CPU kernel does. On the CPU it is
/// one op with its own backward ([`ResizeOp`]); elsewhere the op-by-op graph.
pub fn resize_bilinear(x: &Tensor, h: usize, w: usize, align_corners: bool) -> Result<Tensor> {
    let op_by_op = x.track_op() && !crate::nn::ops::switch::fused_ops_on();
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 && !op_by_op {
        let (_, _, h_in, w_in) = x.dims4()?;
        if (h, w) == (h_in, w_in) {
            return Ok(x.clone());
        }
        let op = ResizeOp {
            h,
            w,
            align_corners,
        };
        let x = x.contiguous()?;
        return if x.track_op() {
            x.apply_op1(op)
        } else {
            x.apply_op1_no_bwd(&op)
        };
    }
    resize_taps(x, h, w, align_corners)
}

/// The op-by-op form of [`resize_bilinear`] (index selections and weighted sums).
fn resize_taps(x: &Tensor, h: usize, w: usize, align_corners: bool) -> Result<Tensor> {
    let (_, _, h_in, w_in) = x.dims4()?;
    let taps = |n_in, n_out| {
        if align_corners {
            AxisTaps::align_corners(n_in, n_out)
        } else {
            AxisTaps::half_pixel(n_in, n_out)
        }
    };
    let dev = x.device();
    let x = if w != w_in {
        taps(w_in, w).apply(&x.contiguous()?, 3, dev)?
    } else {
        x.clone()
    };
    if h != h_in {
        taps(h_in, h).apply(&x, 2, dev)
    } else {
        Ok(x)
    }
}

/// Bilinear resize of every `[h_in, w_in]` plane to `[h, w]` (value and gradient).
#[derive(Debug, Clone, Copy)]
struct ResizeOp {
    h: usize,
    w: usize,
    align_corners: bool,
}

impl ResizeOp {
    /// Whether this is an exact halving with half-pixel centres: every output is the mean of
    /// a 2×2 block, with weights ½ on both axes ([`halve_plane`]).
    fn halves(&self, h_in: usize, w_in: usize) -> bool {
        !self.align_corners && h_in == 2 * self.h && w_in == 2 * self.w
    }

    fn taps(&self, n_in: usize, n_out: usize) -> Option<AxisTaps> {
        if n_in == n_out {
            None
        } else if self.align_corners {
            Some(AxisTaps::align_corners(n_in, n_out))
        } else {
            Some(AxisTaps::half_pixel(n_in, n_out))
        }
    }
}

/// Runs `plane(p, dst)` for every plane, the planes split across candle's threads.
fn for_planes(out: &mut [f32], plane_len: usize, plane: impl Fn(usize, &mut [f32]) + Sync) {
    let planes = out.len() / plane_len.max(1);
    // candle's thread count (`RAYON_NUM_THREADS`, `cliport --threads`), not every core.
    let threads = crate::threads::kernel_threads();
    let threads = if out.len() < 1 << 16 { 1 } else { threads };
    let per = planes.div_ceil(threads).max(1);
    if threads == 1 {
        for (k, dst) in out.chunks_mut(plane_len).enumerate() {
            plane(k, dst);
        }
        return;
    }
    std::thread::scope(|sc| {
        for (t, chunk) in out.chunks_mut(per * plane_len).enumerate() {
            let plane = &plane;
            sc.spawn(move || {
                for (k, dst) in chunk.chunks_mut(plane_len).enumerate() {
                    plane(t * per + k, dst);
                }
            });
        }
    });
}

/// The exact halving of one plane `src [2h, 2w]` into `dst [h, w]`: `((a + b) + (c + d)) / 4`
/// for the block `[[a, b], [c, d]]`. It is bit for bit the general path's
/// `½·(½a + ½b) + ½·(½c + ½d)` (columns first, then rows), since scaling by ½ is exact.
fn halve_plane(src: &[f32], w: usize, dst: &mut [f32]) {
    for (pair, drow) in src.chunks_exact(4 * w).zip(dst.chunks_exact_mut(w)) {
        let (r0, r1) = pair.split_at(2 * w);
        for ((d, a), c) in drow
            .iter_mut()
            .zip(r0.chunks_exact(2))
            .zip(r1.chunks_exact(2))
        {
            *d = ((a[0] + a[1]) + (c[0] + c[1])) * 0.25;
        }
    }
}

/// The adjoint of [`halve_plane`]: each input gets a quarter of its block's output gradient.
fn unhalve_plane(g: &[f32], w: usize, dst: &mut [f32]) {
    for (grow, pair) in g.chunks_exact(w).zip(dst.chunks_exact_mut(4 * w)) {
        let (r0, r1) = pair.split_at_mut(2 * w);
        for ((&v, a), c) in grow
            .iter()
            .zip(r0.chunks_exact_mut(2))
            .zip(r1.chunks_exact_mut(2))
        {
            let q = v * 0.25;
            a.fill(q);
            c.fill(q);
        }
    }
}

impl candle_core::CustomOp1 for ResizeOp {
    fn name(&self) -> &'static str {
        "cliport-resize-bilinear"
    }

    fn cpu_fwd(
        &self,
        s: &candle_core::CpuStorage,
        l: &candle_core::Layout,
    ) -> Result<(candle_core::CpuStorage, candle_core::Shape)> {
        let (n, c, h_in, w_in) = l.shape().dims4()?;
        let (h, w) = (self.h, self.w);
        let xd = crate::nn::kernels::cpu_data::f32s(s, l)?;
        // Every value is written below.
        // SAFETY: every value is written below before any is read.
        let mut out = unsafe { output_buffer(n * c * h * w) };
        if self.halves(h_in, w_in) {
            for_planes(&mut out, h * w, |p, dst| {
                halve_plane(&xd[p * h_in * w_in..][..h_in * w_in], w, dst)
            });
            return Ok((candle_core::CpuStorage::F32(out), (n, c, h, w).into()));
        }
        let (tw, th) = (self.taps(w_in, w), self.taps(h_in, h));
        let reg = tw.as_ref().and_then(AxisTaps::regular);
        // One input row resampled along the columns.
        let row = |src: &[f32], dst: &mut [f32]| match &tw {
            None => dst.copy_from_slice(src),
            Some(t) => resample_row(t, reg.as_ref(), src, dst),
        };
        for_planes(&mut out, h * w, |p, dst| {
            let src = &xd[p * h_in * w_in..(p + 1) * h_in * w_in];
            match &th {
                None => {
                    for (i, drow) in dst.chunks_mut(w).enumerate() {
                        row(&src[i * w_in..(i + 1) * w_in], drow);
                    }
                }
                Some(t) => {
                    // Every input row resampled along the columns once, then the rows mixed
                    // (the same products and sums per element as row by row).
                    with_scratch(h_in * w, |mid| {
                        for (srow, mrow) in src.chunks(w_in).zip(mid.chunks_mut(w)) {
                            row(srow, mrow);
                        }
                        for (i, drow) in dst.chunks_mut(w).enumerate() {
                            let (i0, i1) = (t.i0[i] as usize, t.i1[i] as usize);
                            let (r0, r1) = (&mid[i0 * w..][..w], &mid[i1 * w..][..w]);
                            let (w0, w1) = (t.w0[i], t.w1[i]);
                            for ((d, a), b) in drow.iter_mut().zip(r0).zip(r1) {
                                *d = a * w0 + b * w1;
                            }
                        }
                    });
                }
            }
        });
        Ok((candle_core::CpuStorage::F32(out), (n, c, h, w).into()))
    }

    /// The adjoint: each output gradient goes back to the (up to four) inputs it was made
    /// from, with the same weights (rows first, then columns).
    fn bwd(&self, x: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let (n, c, h_in, w_in) = x.dims4()?;
        let (h, w) = (self.h, self.w);
        let grad = grad.contiguous()?;
        let (gs, gl) = grad.storage_and_layout();
        let gd = crate::nn::kernels::cpu_data::storage_f32s(&gs, gl)?;
        // Every value is written below.
        // SAFETY: every value is written below before any is read.
        let mut gx = unsafe { output_buffer(n * c * h_in * w_in) };
        if self.halves(h_in, w_in) {
            for_planes(&mut gx, h_in * w_in, |p, dst| {
                unhalve_plane(&gd[p * h * w..][..h * w], w, dst)
            });
            drop(gs);
            return Ok(Some(Tensor::from_vec(gx, x.shape(), x.device())?));
        }
        let (tw, th) = (self.taps(w_in, w), self.taps(h_in, h));
        let reg = tw.as_ref().and_then(AxisTaps::regular);
        for_planes(&mut gx, h_in * w_in, |p, dst| {
            let g = &gd[p * h * w..(p + 1) * h * w];
            with_scratch(h_in * w, |mid| {
                // Rows: [h, w] → [h_in, w].
                match &th {
                    None => mid.copy_from_slice(g),
                    Some(t) => {
                        mid.fill(0.0);
                        for (i, grow) in g.chunks(w).enumerate() {
                            for (src, wt) in [(t.i0[i], t.w0[i]), (t.i1[i], t.w1[i])] {
                                let m = &mut mid[src as usize * w..][..w];
                                for (d, &v) in m.iter_mut().zip(grow) {
                                    *d += v * wt;
                                }
                            }
                        }
                    }
                }
                // Columns: [h_in, w] → [h_in, w_in].
                for (mrow, drow) in mid.chunks(w).zip(dst.chunks_mut(w_in)) {
                    match &tw {
                        None => drow.copy_from_slice(mrow),
                        Some(t) => unresample_row(t, reg.as_ref(), mrow, drow),
                    }
                }
            });
        });
        drop(gs);
        Ok(Some(Tensor::from_vec(gx, x.shape(), x.device())?))
    }
}

/// `nn.UpsamplingBilinear2d(scale_factor=2)` / `Up`'s upsample: bilinear ×2, `align_corners=True`.
pub fn upsample2x(x: &Tensor) -> Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    resize_bilinear(x, 2 * h, 2 * w, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(v: &[f32], h: usize, w: usize) -> Tensor {
        Tensor::from_slice(v, (1, 1, h, w), &Device::Cpu).unwrap()
    }

    /// [`resize_bilinear`] of `x` against the op-by-op graph: the values within 1e-6, the
    /// gradients of a weighted sum within 1e-5 of their largest.
    fn assert_matches_graph(x: &candle_core::Var, h: usize, w: usize, ac: bool) {
        let ours = resize_bilinear(x.as_tensor(), h, w, ac).unwrap();
        let theirs = resize_taps(x.as_tensor(), h, w, ac).unwrap();
        let d = crate::nn::compare::max_abs_diff(&ours, &theirs).unwrap();
        assert!(d <= 1e-6, "{h}x{w} ac={ac}: value {d}");
        let n: usize = ours.dims().iter().product();
        let wts: Vec<f32> = (0..n).map(|i| ((i * 13) % 7) as f32 - 2.5).collect();
        let wts = Tensor::from_vec(wts, ours.dims(), &Device::Cpu).unwrap();
        let grad = |y: &Tensor| {
            let g = (y * &wts).unwrap().sum_all().unwrap().backward().unwrap();
            g.get(x).unwrap().clone()
        };
        let (ga, gb) = (grad(&ours), grad(&theirs));
        let scale = crate::nn::compare::max_abs(&gb).unwrap();
        let d = crate::nn::compare::max_abs_diff(&ga, &gb).unwrap();
        assert!(d <= 1e-5 * scale, "{h}x{w} ac={ac}: gradient {d}");
    }

    /// The fused op against the op-by-op graph: the same values, the same gradients.
    #[test]
    fn fused_op_equals_the_op_by_op_graph_in_value_and_gradient() {
        let v: Vec<f32> = (0..2 * 3 * 5 * 7)
            .map(|i| ((i * 37) % 23) as f32 * 0.37 - 3.0)
            .collect();
        let x = candle_core::Var::from_vec(v, (2, 3, 5, 7), &Device::Cpu).unwrap();
        for &(h, w, ac) in &[
            (10, 14, true),
            (4, 6, false),
            (5, 9, false),
            (11, 7, true),
            (3, 7, false),
        ] {
            assert_matches_graph(&x, h, w, ac);
        }
    }

    /// Doublings and resizes by a pixel have regular taps (a period of 2 and 1), which take
    /// the vectorized loops; they agree with the op-by-op graph in value and gradient.
    #[test]
    fn regular_taps_take_the_vectorized_loops_and_agree_with_the_graph() {
        let period = |t: AxisTaps| t.regular().map(|r| (r.lo, r.hi, r.phases.len()));
        assert_eq!(period(AxisTaps::align_corners(40, 80)), Some((1, 79, 2)));
        assert_eq!(period(AxisTaps::half_pixel(193, 192)), Some((0, 192, 1)));
        assert_eq!(period(AxisTaps::half_pixel(40, 41)), Some((1, 40, 1)));
        assert_eq!(period(AxisTaps::align_corners(7, 20)), None);
        let v: Vec<f32> = (0..2 * 3 * 6 * 40)
            .map(|i| ((i * 37) % 23) as f32 * 0.37 - 3.0)
            .collect();
        let x = candle_core::Var::from_vec(v, (2, 3, 6, 40), &Device::Cpu).unwrap();
        for &(h, w, ac) in &[
            (12, 80, true),
            (5, 39, false),
            (6, 41, false),
            (3, 20, true),
        ] {
            assert_matches_graph(&x, h, w, ac);
        }
    }

    /// The exact halving's own loops give the general path's values and gradients, bit for bit.
    #[test]
    fn halving_equals_the_general_path_exactly() {
        let v: Vec<f32> = (0..2 * 3 * 10 * 14)
            .map(|i| ((i * 37) % 23) as f32 * 0.37 - 3.1)
            .collect();
        let x = candle_core::Var::from_vec(v, (2, 3, 10, 14), &Device::Cpu).unwrap();
        let ours = resize_bilinear(x.as_tensor(), 5, 7, false).unwrap();
        let theirs = resize_taps(x.as_tensor(), 5, 7, false).unwrap();
        let vals = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(vals(&ours), vals(&theirs));
        let wts: Vec<f32> = (0..2 * 3 * 5 * 7)
            .map(|i| ((i * 13) % 7) as f32 - 2.7)
            .collect();
        let wts = Tensor::from_vec(wts, (2, 3, 5, 7), &Device::Cpu).unwrap();
        let grad = |y: &Tensor| {
            let g = (y * &wts).unwrap().sum_all().unwrap().backward().unwrap();
            vals(g.get(&x).unwrap())
        };
        assert_eq!(grad(&ours), grad(&theirs));
    }

    #[test]
    fn direct_and_differentiable_paths_agree_exactly() {
        let v: Vec<f32> = (0..2 * 3 * 5 * 7)
            .map(|i| ((i * 37) % 23) as f32 * 0.37)
            .collect();
        let x = Tensor::from_vec(v, (2, 3, 5, 7), &Device::Cpu).unwrap();
        let var = candle_core::Var::from_tensor(&x).unwrap();
        for &(h, w, ac) in &[(10, 14, true), (4, 6, false), (5, 9, false), (11, 7, true)] {
            let a = resize_bilinear(&x, h, w, ac)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            let b = resize_bilinear(var.as_tensor(), h, w, ac)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            assert_eq!(a, b, "{h}x{w} ac={ac}");
        }
    }

    #[test]
    fn halving_is_the_2x2_mean() {
        let x = t(&(0..16).map(|v| v as f32).collect::<Vec<_>>(), 4, 4);
        let y = resize_bilinear(&x, 2, 2, false)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert_eq!(y, vec![2.5, 4.5, 10.5, 12.5]);
    }

    #[test]
    fn align_corners_keeps_the_corners() {
        // 1-D along columns: [0, 3] → 4 samples 0, 1, 2, 3.
        let x = t(&[0.0, 3.0], 1, 2);
        let y = resize_bilinear(&x, 1, 4, true)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert_eq!(y, vec![0.0, 1.0, 2.0, 3.0]);
        let y = upsample2x(&t(&[0.0, 3.0, 6.0, 9.0], 2, 2)).unwrap();
        assert_eq!(y.dims(), &[1, 1, 4, 4]);
        let v = y.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!((v[0], v[3], v[12], v[15]), (0.0, 3.0, 6.0, 9.0));
    }

    #[test]
    fn half_pixel_matches_pytorch_for_385_to_384() {
        // PyTorch: scale = 385/384; dst 0 → src max(0, 0.5·scale − 0.5) = 0.0013…
        let taps = AxisTaps::half_pixel(385, 384);
        let s = 385f32 / 384f32;
        assert_eq!(taps.i0[0], 0);
        assert!((taps.w1[0] - (0.5 * s - 0.5)).abs() < 1e-7);
        assert_eq!(taps.i0[383], 383);
        assert_eq!(taps.i1[383], 384);
    }
}
