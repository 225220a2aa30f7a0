//! Bilinear resampling with PyTorch's two conventions (spec `model.md` §2 "Resampling operators"),
//! separable, as index selections and weighted sums (so gradients flow through it).

use candle_core::{Device, Result, Tensor};

/// For each output index along one axis: the two source indices and their weights.
struct AxisTaps {
    i0: Vec<u32>,
    i1: Vec<u32>,
    w0: Vec<f32>,
    w1: Vec<f32>,
}

impl AxisTaps {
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
/// Columns are interpolated first, then rows, as PyTorch's CPU kernel does.
pub fn resize_bilinear(x: &Tensor, h: usize, w: usize, align_corners: bool) -> Result<Tensor> {
    let (_, _, h_in, w_in) = x.dims4()?;
    if !x.track_op() && x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        return resize_direct(x, h, w, align_corners);
    }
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

/// The same arithmetic in one pass over the output, planes split across threads (inference:
/// no gradient).
fn resize_direct(x: &Tensor, h: usize, w: usize, align_corners: bool) -> Result<Tensor> {
    let x = x.contiguous()?;
    let (n, c, h_in, w_in) = x.dims4()?;
    let taps = |n_in, n_out| {
        if n_in == n_out {
            None
        } else if align_corners {
            Some(AxisTaps::align_corners(n_in, n_out))
        } else {
            Some(AxisTaps::half_pixel(n_in, n_out))
        }
    };
    let (tw, th) = (taps(w_in, w), taps(h_in, h));
    let planes = n * c;
    let mut out = vec![0f32; planes * h * w];
    let (storage, layout) = x.storage_and_layout();
    let candle_core::Storage::Cpu(cpu) = &*storage else {
        candle_core::bail!("resize_direct runs on the CPU only");
    };
    let Some((a, b)) = layout.contiguous_offsets() else {
        candle_core::bail!("resize_direct needs a contiguous input");
    };
    let xd = &cpu.as_slice::<f32>()?[a..b];
    // One input row resampled along the columns.
    let row = |src: &[f32], dst: &mut [f32]| match &tw {
        None => dst.copy_from_slice(src),
        Some(t) => {
            for (j, d) in dst.iter_mut().enumerate() {
                *d = src[t.i0[j] as usize] * t.w0[j] + src[t.i1[j] as usize] * t.w1[j];
            }
        }
    };
    let plane = |p: usize, dst: &mut [f32]| {
        let src = &xd[p * h_in * w_in..(p + 1) * h_in * w_in];
        let (mut r0, mut r1) = (vec![0f32; w], vec![0f32; w]);
        for (i, drow) in dst.chunks_mut(w).enumerate() {
            match &th {
                None => row(&src[i * w_in..(i + 1) * w_in], drow),
                Some(t) => {
                    let (i0, i1) = (t.i0[i] as usize, t.i1[i] as usize);
                    row(&src[i0 * w_in..(i0 + 1) * w_in], &mut r0);
                    row(&src[i1 * w_in..(i1 + 1) * w_in], &mut r1);
                    for j in 0..w {
                        drow[j] = r0[j] * t.w0[i] + r1[j] * t.w1[i];
                    }
                }
            }
        }
    };
    // candle's thread count (`RAYON_NUM_THREADS`, `cliport --threads`), not every core.
    let threads = candle_core::utils::get_num_threads().clamp(1, 8);
    let threads = if planes * h * w < 1 << 16 { 1 } else { threads };
    let per = planes.div_ceil(threads).max(1);
    std::thread::scope(|sc| {
        for (t, chunk) in out.chunks_mut(per * h * w).enumerate() {
            let plane = &plane;
            sc.spawn(move || {
                for (k, dst) in chunk.chunks_mut(h * w).enumerate() {
                    plane(t * per + k, dst);
                }
            });
        }
    });
    drop(storage);
    Tensor::from_vec(out, (n, c, h, w), x.device())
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
