//! Inference-only convolution: a hand-written im2col (row copies, zero padding, any stride)
//! into bands of at most a few million elements, each followed by one GEMM in which the batch
//! is folded into the columns. Used when no gradient is tracked; training uses the fused op
//! of [`super::conv_op`].

use super::cpu_data::with_f32s;
use candle_core::{DType, Device, Result, Tensor};

/// Elements of one band of the column matrix.
const BAND_ELEMS: usize = 6 << 20;

/// `x [B, C, H, W]` ⋆ `w_mat [O, C·k·k]` (stride `s`, zero padding `p`) → `[B, O, Ho, Wo]`.
pub fn conv2d_im2col(x: &Tensor, w_mat: &Tensor, k: usize, s: usize, p: usize) -> Result<Tensor> {
    let x = x.to_dtype(DType::F32)?.contiguous()?;
    let w_mat = w_mat.to_dtype(DType::F32)?.contiguous()?;
    let (b, c, h, w) = x.dims4()?;
    let (o, kk) = w_mat.dims2()?;
    if kk != c * k * k {
        candle_core::bail!("conv: weight has {kk} columns, input needs {}", c * k * k);
    }
    let ho = (h + 2 * p - k) / s + 1;
    let wo = (w + 2 * p - k) / s + 1;
    let vrows = b * ho; // virtual rows: (image, output row)
    let rows_per_band = (BAND_ELEMS / (kk * wo).max(1)).clamp(1, vrows);
    let mut out = vec![0f32; b * o * ho * wo];
    // candle's thread count (`RAYON_NUM_THREADS`, `cliport --threads`), not every core.
    let threads = candle_core::utils::get_num_threads().clamp(1, 8);
    with_f32s(&x, |xd| {
        let mut vr0 = 0;
        while vr0 < vrows {
            let nr = rows_per_band.min(vrows - vr0);
            let ncol = nr * wo;
            let mut cols = vec![0f32; kk * ncol];
            // Rows of the column matrix are independent: fill them on a few threads.
            let fill = |r0: usize, rows: &mut [f32]| {
                for (dr, dst_row) in rows.chunks_mut(ncol).enumerate() {
                    let r = r0 + dr;
                    let (ci, ky, kx) = (r / (k * k), (r / k) % k, r % k);
                    for j in 0..nr {
                        let vr = vr0 + j;
                        let (bi, oy) = (vr / ho, vr % ho);
                        let iy = (oy * s + ky) as isize - p as isize;
                        if iy < 0 || iy >= h as isize {
                            continue;
                        }
                        let src = &xd[((bi * c + ci) * h + iy as usize) * w..][..w];
                        let dst = &mut dst_row[j * wo..(j + 1) * wo];
                        if s == 1 {
                            // ix = ox + kx − p; the valid ox range is one copy.
                            let lo = p.saturating_sub(kx);
                            let hi = (w + p - kx).min(wo);
                            if lo < hi {
                                let ix0 = lo + kx - p;
                                dst[lo..hi].copy_from_slice(&src[ix0..ix0 + (hi - lo)]);
                            }
                        } else {
                            for (ox, d) in dst.iter_mut().enumerate() {
                                let ix = (ox * s + kx) as isize - p as isize;
                                if ix >= 0 && (ix as usize) < w {
                                    *d = src[ix as usize];
                                }
                            }
                        }
                    }
                }
            };
            let threads = if kk * ncol < 1 << 16 { 1 } else { threads };
            let rows_per_thread = kk.div_ceil(threads).max(1);
            std::thread::scope(|sc| {
                for (t, part) in cols.chunks_mut(rows_per_thread * ncol).enumerate() {
                    let fill = &fill;
                    sc.spawn(move || fill(t * rows_per_thread, part));
                }
            });
            let mut rd = vec![0f32; o * ncol];
            with_f32s(&w_mat, |wd| {
                super::gemm::sgemm(
                    &mut rd,
                    super::gemm::Mat::rows(wd, o, kk),
                    super::gemm::Mat::rows(&cols, kk, ncol),
                    false,
                    threads,
                );
                Ok(())
            })?;
            for oc in 0..o {
                for j in 0..nr {
                    let vr = vr0 + j;
                    let (bi, oy) = (vr / ho, vr % ho);
                    let dst = &mut out[((bi * o + oc) * ho + oy) * wo..][..wo];
                    dst.copy_from_slice(&rd[oc * ncol + j * wo..][..wo]);
                }
            }
            vr0 += nr;
        }
        Ok(())
    })?;
    Tensor::from_vec(out, (b, o, ho, wo), &Device::Cpu)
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
        let y = conv2d_im2col(&x, &wm, 3, 1, 1).unwrap();
        assert_eq!(
            y.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            (0..12).map(|v| v as f32).collect::<Vec<_>>()
        );
    }
}
