//! Bilinear resampling with PyTorch's two conventions (spec `model.md` §2 "Resampling operators"),
//! separable, as index selections and weighted sums (so gradients flow through it).

use super::scratch::{output_buffer, with_scratch};
use candle_core::{Device, Result, Tensor};

/// For each output index along one axis: the two source indices and their weights.
struct AxisTaps {
    i0: Vec<u32>,
    i1: Vec<u32>,
    w0: Vec<f32>,
    w1: Vec<f32>,
}

impl AxisTaps {
    /// The adjoint as a gather: for each source index, the (output index, weight) pairs that
    /// read it, ordered as the outputs and their two taps are, so that summing them in order
    /// adds exactly what scattering output by output adds.
    fn adjoint(&self, n_in: usize) -> (Vec<usize>, Vec<(u32, f32)>) {
        let mut count = vec![0usize; n_in + 1];
        for (&a, &b) in self.i0.iter().zip(&self.i1) {
            count[a as usize + 1] += 1;
            count[b as usize + 1] += 1;
        }
        for i in 0..n_in {
            count[i + 1] += count[i];
        }
        let mut next = count.clone();
        let mut entries = vec![(0u32, 0f32); 2 * self.i0.len()];
        for j in 0..self.i0.len() {
            for (src, wt) in [(self.i0[j], self.w0[j]), (self.i1[j], self.w1[j])] {
                entries[next[src as usize]] = (j as u32, wt);
                next[src as usize] += 1;
            }
        }
        (count, entries)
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
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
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
        let xd = super::cpu_data::f32s(s, l)?;
        // Every value is written below.
        let mut out = output_buffer(n * c * h * w);
        if self.halves(h_in, w_in) {
            for_planes(&mut out, h * w, |p, dst| {
                halve_plane(&xd[p * h_in * w_in..][..h_in * w_in], w, dst)
            });
            return Ok((candle_core::CpuStorage::F32(out), (n, c, h, w).into()));
        }
        let (tw, th) = (self.taps(w_in, w), self.taps(h_in, h));
        // One input row resampled along the columns.
        let row = |src: &[f32], dst: &mut [f32]| match &tw {
            None => dst.copy_from_slice(src),
            Some(t) => {
                for (j, d) in dst.iter_mut().enumerate() {
                    *d = src[t.i0[j] as usize] * t.w0[j] + src[t.i1[j] as usize] * t.w1[j];
                }
            }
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
        let gd = super::cpu_data::storage_f32s(&gs, gl)?;
        // Every value is written below.
        let mut gx = output_buffer(n * c * h_in * w_in);
        if self.halves(h_in, w_in) {
            for_planes(&mut gx, h_in * w_in, |p, dst| {
                unhalve_plane(&gd[p * h * w..][..h * w], w, dst)
            });
            drop(gs);
            return Ok(Some(Tensor::from_vec(gx, x.shape(), x.device())?));
        }
        let (tw, th) = (self.taps(w_in, w), self.taps(h_in, h));
        let adjoint_w = tw.as_ref().map(|t| t.adjoint(w_in));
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
                    match &adjoint_w {
                        None => drow.copy_from_slice(mrow),
                        Some((start, entries)) => {
                            for (i, d) in drow.iter_mut().enumerate() {
                                let mut acc = 0f32;
                                for &(j, wt) in &entries[start[i]..start[i + 1]] {
                                    acc += mrow[j as usize] * wt;
                                }
                                *d = acc;
                            }
                        }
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
            let ours = resize_bilinear(x.as_tensor(), h, w, ac).unwrap();
            let theirs = resize_taps(x.as_tensor(), h, w, ac).unwrap();
            let d = crate::nn::compare::max_abs_diff(&ours, &theirs).unwrap();
            assert!(d <= 1e-6, "{h}x{w} ac={ac}: value {d}");
            let n: usize = ours.dims().iter().product();
            let wts: Vec<f32> = (0..n).map(|i| ((i * 13) % 7) as f32 - 2.5).collect();
            let wts = Tensor::from_vec(wts, ours.dims(), &Device::Cpu).unwrap();
            let ga = (&ours * &wts)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let gb = (&theirs * &wts)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let (ga, gb) = (ga.get(&x).unwrap(), gb.get(&x).unwrap());
            let scale = crate::nn::compare::max_abs(gb).unwrap();
            let d = crate::nn::compare::max_abs_diff(ga, gb).unwrap();
            assert!(d <= 1e-5 * scale, "{h}x{w} ac={ac}: gradient {d}");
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
