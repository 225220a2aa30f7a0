//! The transport's cross-correlation of the key map with the 36 rotated query kernels
//! (`F.conv2d(key, kernel, padding=p)`, spec §9 step 5), computed exactly through FFTs.
//!
//! The direct correlation costs 2·36·3·64²·385·225 ≈ 77 GFLOP; in the frequency domain it is
//! ~75 complex 2-D FFTs of 448×288 (under 1 GFLOP), in float64 so the result agrees with the
//! direct sum to ~1e-12 relative — far below the float32 rounding of the reference.

use candle_core::{DType, Result, Tensor};
use rustfft::num_complex::Complex64;
use rustfft::{Fft, FftPlanner};
use std::sync::Arc;

/// How the correlation is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum CorrelationMethod {
    /// Exact, through float64 FFTs (default).
    Fft,
    /// `conv2d` as the original does it (slow: ~77 GFLOP per act at full size).
    Direct,
}

/// The transport's place logits from the key map `[1, C, H+2p, W+2p]` and the kernels
/// `[R, C, 2p, 2p]` (spec §9 step 5): correlation with padding `p`, bilinear resize back to
/// the key's size (align_corners=False), and the crop `p..−p` → `[R, H, W]`.
pub fn place_logits(
    key: &Tensor,
    kernel: &Tensor,
    pad: usize,
    method: CorrelationMethod,
) -> Result<Tensor> {
    let (_, _, hk, wk) = key.dims4()?;
    let out = match method {
        CorrelationMethod::Fft => correlate_fft(key, kernel, pad)?,
        CorrelationMethod::Direct => key.conv2d(kernel, pad, 1, 1, 1)?,
    };
    let out = super::resample::resize_bilinear(&out, hk, wk, false)?;
    out.narrow(2, pad, hk - 2 * pad)?
        .narrow(3, pad, wk - 2 * pad)?
        .squeeze(0)
}

/// `out[o, y, x] = Σ_c Σ_{i,j} keypad[c, y+i, x+j] · kernel[o, c, i, j]`, where `keypad` is
/// `key` zero-padded by `pad` on every side: `key [1, C, H, W]`, `kernel [O, C, kh, kw]` →
/// `[1, O, H+2p−kh+1, W+2p−kw+1]`, same as `key.conv2d(kernel, pad, 1, 1, 1)`.
pub fn correlate_fft(key: &Tensor, kernel: &Tensor, pad: usize) -> Result<Tensor> {
    let (b, c, h, w) = key.dims4()?;
    let (o, ck, kh, kw) = kernel.dims4()?;
    if b != 1 || c != ck || kh > h + 2 * pad || kw > w + 2 * pad {
        candle_core::bail!(
            "correlate_fft: key {:?} and kernel {:?} do not fit",
            key.dims(),
            kernel.dims()
        );
    }
    let (n1, n2) = (h + 2 * pad, w + 2 * pad);
    let (ho, wo) = (n1 - kh + 1, n2 - kw + 1);
    let key_v: Vec<f64> = key.to_dtype(DType::F64)?.flatten_all()?.to_vec1()?;
    let ker_v: Vec<f64> = kernel.to_dtype(DType::F64)?.flatten_all()?.to_vec1()?;

    let plan = Plan::new(n1, n2);
    // Spectra of the padded key channels, packed two real channels per complex transform.
    let key_spec: Vec<Vec<Complex64>> = {
        let plane = |ci: usize| -> Vec<f64> {
            let mut p = vec![0.0; n1 * n2];
            for y in 0..h {
                let src = &key_v[(ci * h + y) * w..(ci * h + y + 1) * w];
                p[(y + pad) * n2 + pad..(y + pad) * n2 + pad + w].copy_from_slice(src);
            }
            p
        };
        let planes: Vec<Vec<f64>> = (0..c).map(plane).collect();
        plan.real_spectra(&planes, n1)
    };

    // Per output channel: Σ_c conj(K̂[o,c]) · L̂[c]; two outputs share one inverse transform.
    let out_pairs: Vec<usize> = (0..o).step_by(2).collect();
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .clamp(1, 8);
    let chunk = out_pairs.len().div_ceil(threads).max(1);
    let mut out = vec![0f32; o * ho * wo];
    let results: Vec<(usize, Vec<f32>)> = std::thread::scope(|s| {
        let handles: Vec<_> = out_pairs
            .chunks(chunk)
            .map(|pairs| {
                let (plan, key_spec, ker_v) = (&plan, &key_spec, &ker_v);
                s.spawn(move || {
                    let mut res = Vec::new();
                    for &o0 in pairs {
                        let outs: Vec<usize> = (o0..(o0 + 2).min(o)).collect();
                        let mut acc = vec![Complex64::new(0.0, 0.0); n1 * n2];
                        for (slot, &oi) in outs.iter().enumerate() {
                            let planes: Vec<Vec<f64>> = (0..c)
                                .map(|ci| {
                                    let mut p = vec![0.0; n1 * n2];
                                    for y in 0..kh {
                                        let base = ((oi * c + ci) * kh + y) * kw;
                                        p[y * n2..y * n2 + kw]
                                            .copy_from_slice(&ker_v[base..base + kw]);
                                    }
                                    p
                                })
                                .collect();
                            let spec = plan.real_spectra(&planes, kh);
                            // Output oi goes to the real part (slot 0) or the imaginary part (slot 1).
                            let unit = if slot == 0 {
                                Complex64::new(1.0, 0.0)
                            } else {
                                Complex64::new(0.0, 1.0)
                            };
                            for ci in 0..c {
                                for ((a, k), l) in acc.iter_mut().zip(&spec[ci]).zip(&key_spec[ci])
                                {
                                    *a += unit * (k.conj() * l);
                                }
                            }
                        }
                        plan.inverse(&mut acc);
                        let scale = 1.0 / (n1 * n2) as f64;
                        for (slot, &oi) in outs.iter().enumerate() {
                            let mut plane = vec![0f32; ho * wo];
                            for y in 0..ho {
                                for x in 0..wo {
                                    let v = acc[y * n2 + x];
                                    plane[y * wo + x] =
                                        ((if slot == 0 { v.re } else { v.im }) * scale) as f32;
                                }
                            }
                            res.push((oi, plane));
                        }
                    }
                    res
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_default())
            .collect()
    });
    if results.len() != o {
        candle_core::bail!("correlate_fft: a worker thread failed");
    }
    for (oi, plane) in results {
        out[oi * ho * wo..(oi + 1) * ho * wo].copy_from_slice(&plane);
    }
    Tensor::from_vec(out, (1, o, ho, wo), key.device())
}

/// Forward/inverse plans of one 2-D size.
struct Plan {
    n1: usize,
    n2: usize,
    row_f: Arc<dyn Fft<f64>>,
    col_f: Arc<dyn Fft<f64>>,
    row_i: Arc<dyn Fft<f64>>,
    col_i: Arc<dyn Fft<f64>>,
}

impl Plan {
    fn new(n1: usize, n2: usize) -> Self {
        let mut p = FftPlanner::new();
        Self {
            n1,
            n2,
            row_f: p.plan_fft_forward(n2),
            col_f: p.plan_fft_forward(n1),
            row_i: p.plan_fft_inverse(n2),
            col_i: p.plan_fft_inverse(n1),
        }
    }

    /// In-place 2-D transform of `a` (`n1 × n2` row-major) whose rows ≥ `rows` are zero.
    fn forward(&self, a: &mut [Complex64], rows: usize) {
        for r in a.chunks_mut(self.n2).take(rows) {
            self.row_f.process(r);
        }
        self.columns(a, &self.col_f);
    }

    fn inverse(&self, a: &mut [Complex64]) {
        self.columns(a, &self.col_i);
        for r in a.chunks_mut(self.n2) {
            self.row_i.process(r);
        }
    }

    fn columns(&self, a: &mut [Complex64], f: &Arc<dyn Fft<f64>>) {
        let mut col = vec![Complex64::new(0.0, 0.0); self.n1];
        for x in 0..self.n2 {
            for y in 0..self.n1 {
                col[y] = a[y * self.n2 + x];
            }
            f.process(&mut col);
            for y in 0..self.n1 {
                a[y * self.n2 + x] = col[y];
            }
        }
    }

    /// Spectra of real planes (non-zero only in their first `rows` rows), two per transform:
    /// with Z = FFT(p + i·q), P[k] = (Z[k] + conj Z[−k])/2 and Q[k] = (Z[k] − conj Z[−k])/(2i).
    fn real_spectra(&self, planes: &[Vec<f64>], rows: usize) -> Vec<Vec<Complex64>> {
        let (n1, n2) = (self.n1, self.n2);
        let mut out = Vec::with_capacity(planes.len());
        for pair in planes.chunks(2) {
            let mut z: Vec<Complex64> = match pair {
                [p, q] => p
                    .iter()
                    .zip(q)
                    .map(|(&a, &b)| Complex64::new(a, b))
                    .collect(),
                [p] => p.iter().map(|&a| Complex64::new(a, 0.0)).collect(),
                _ => unreachable!("chunks(2)"),
            };
            self.forward(&mut z, rows);
            if pair.len() == 1 {
                out.push(z);
                continue;
            }
            let mut p = vec![Complex64::new(0.0, 0.0); n1 * n2];
            let mut q = vec![Complex64::new(0.0, 0.0); n1 * n2];
            for y in 0..n1 {
                for x in 0..n2 {
                    let zk = z[y * n2 + x];
                    let zm = z[((n1 - y) % n1) * n2 + (n2 - x) % n2].conj();
                    p[y * n2 + x] = (zk + zm) * 0.5;
                    q[y * n2 + x] = (zk - zm) * Complex64::new(0.0, -0.5);
                }
            }
            out.push(p);
            out.push(q);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn fft_correlation_equals_direct_conv2d() {
        let dev = Device::Cpu;
        let f = |n: usize, s: u64| -> Vec<f32> {
            (0..n as u64)
                .map(|i| crate::checkpoint::formula_value("x", &[3, 3], s * 7919 + i))
                .collect()
        };
        let key = Tensor::from_vec(f(3 * 20 * 13, 1), (1, 3, 20, 13), &dev).unwrap();
        let ker = Tensor::from_vec(f(5 * 3 * 8 * 8, 2), (5, 3, 8, 8), &dev).unwrap();
        let ours = correlate_fft(&key, &ker, 4).unwrap();
        let direct = key.conv2d(&ker, 4, 1, 1, 1).unwrap();
        assert_eq!(ours.dims(), direct.dims());
        let m = direct
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        let d = (ours - direct)
            .unwrap()
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        // The direct float32 sum itself carries ~1e-7 relative rounding.
        assert!(d / m < 2e-6, "{d} of {m}");
    }
}
