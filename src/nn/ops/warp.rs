//! The rotation warp of the original (kornia 0.4.1 `get_rotation_matrix2d` + `warp_affine`),
//! spec `model.md` §8, as a precomputed table of four bilinear taps per output pixel.
//!
//! The table can cover a whole image or only a window of it (the transport needs just the
//! 64×64 crop around the pick pixel of each rotated copy), and is applied with index
//! selections, so it is differentiable in the image.

use candle_core::{Device, Result, Tensor};

/// Where each output pixel reads from: four (flat source index, weight) taps, weight 0 for a
/// tap outside the source (zero fill).
#[derive(Debug, Clone)]
pub struct WarpTable {
    idx: [Vec<u32>; 4],
    w: [Vec<f32>; 4],
    out_h: usize,
    out_w: usize,
}

/// One rotation about a pivot of a `h × w` image.
#[derive(Debug, Clone, Copy)]
pub struct Rotation {
    /// Degrees; positive turns the content counter-clockwise as displayed.
    pub angle_deg: f64,
    /// Pivot (row, col) in source pixels.
    pub pivot: (f64, f64),
    pub h: usize,
    pub w: usize,
}

impl Rotation {
    /// The source position (row, col) sampled for output pixel (i, j), in the closed form of
    /// the spec (float64; the reference's float32 grid differs by ≲ 7e-5 relative).
    fn source(&self, i: usize, j: usize, cos_sin: (f64, f64)) -> (f32, f32) {
        let (a, b) = cos_sin;
        let (hf, wf) = (self.h as f64, self.w as f64);
        let (py, px) = self.pivot;
        let xp = (j as f64 + 0.5) * (wf - 1.0) / wf;
        let yp = (i as f64 + 0.5) * (hf - 1.0) / hf;
        let xs = a * (xp - px) - b * (yp - py) + px;
        let ys = b * (xp - px) + a * (yp - py) + py;
        (
            (ys * hf / (hf - 1.0) - 0.5) as f32,
            (xs * wf / (wf - 1.0) - 0.5) as f32,
        )
    }

    /// The sine and cosine the reference uses: the angle is turned into radians in float32.
    fn cos_sin(&self) -> (f64, f64) {
        let rad = (self.angle_deg as f32) * std::f32::consts::PI / 180.0;
        (rad.cos() as f64, rad.sin() as f64)
    }
}

impl WarpTable {
    /// The taps for output rows `r0..r0+n_rows`, columns `c0..c0+n_cols` of each rotation, the
    /// rotations stacked along the output rows (rotation k occupies rows `k·n_rows..`).
    pub fn new(rots: &[Rotation], r0: usize, n_rows: usize, c0: usize, n_cols: usize) -> Self {
        let n = rots.len() * n_rows * n_cols;
        let mut idx: [Vec<u32>; 4] = std::array::from_fn(|_| Vec::with_capacity(n));
        let mut w: [Vec<f32>; 4] = std::array::from_fn(|_| Vec::with_capacity(n));
        for rot in rots {
            let cs = rot.cos_sin();
            for i in r0..r0 + n_rows {
                for j in c0..c0 + n_cols {
                    let (ys, xs) = rot.source(i, j, cs);
                    let (x0, y0) = (xs.floor(), ys.floor());
                    let (fx, fy) = (xs - x0, ys - y0);
                    let (ex, sy) = (1.0 - fx, 1.0 - fy);
                    let taps = [
                        (y0, x0, sy * ex),
                        (y0, x0 + 1.0, sy * fx),
                        (y0 + 1.0, x0, fy * ex),
                        (y0 + 1.0, x0 + 1.0, fy * fx),
                    ];
                    for (t, &(y, x, wt)) in taps.iter().enumerate() {
                        let inside = y >= 0.0 && x >= 0.0 && y < rot.h as f32 && x < rot.w as f32;
                        if inside {
                            idx[t].push(y as u32 * rot.w as u32 + x as u32);
                            w[t].push(wt);
                        } else {
                            idx[t].push(0);
                            w[t].push(0.0);
                        }
                    }
                }
            }
        }
        Self {
            idx,
            w,
            out_h: rots.len() * n_rows,
            out_w: n_cols,
        }
    }

    /// A whole-image table for one rotation.
    pub fn full(rot: Rotation) -> Self {
        Self::new(&[rot], 0, rot.h, 0, rot.w)
    }

    /// True when every output pixel reads exactly its own source pixel with weight 1 (the
    /// table is then the identity and can be skipped).
    pub fn is_identity(&self) -> bool {
        let n = self.idx[0].len();
        (0..n).all(|i| {
            self.idx[0][i] as usize == i
                && self.w[0][i] == 1.0
                && (1..4).all(|t| self.w[t][i] == 0.0)
        })
    }

    /// Warps `x [N, C, H, W]` (H, W the table's source size) → `[N, C, out_h, out_w]`.
    pub fn apply(&self, x: &Tensor) -> Result<Tensor> {
        let (n, c, h, w) = x.dims4()?;
        let dev: &Device = x.device();
        let m = self.idx[0].len();
        if dev.is_cpu() && x.dtype() == candle_core::DType::F32 && !x.track_op() {
            // One gather pass on the CPU; the same products and sums, in the same order, as
            // the selections below.
            let x = x.contiguous()?;
            let out = crate::nn::kernels::cpu_data::with_f32s(&x, |v| {
                let hw = h * w;
                if self.idx.iter().flatten().any(|&i| i as usize >= hw) {
                    candle_core::bail!("warp table reads outside a {h}×{w} image");
                }
                let mut out = vec![0f32; n * c * m];
                for (src, dst) in v.chunks(hw).zip(out.chunks_mut(m)) {
                    let [i0, i1, i2, i3] = &self.idx;
                    let [w0, w1, w2, w3] = &self.w;
                    for j in 0..m {
                        let t0 = src[i0[j] as usize] * w0[j];
                        let t1 = src[i1[j] as usize] * w1[j];
                        let t2 = src[i2[j] as usize] * w2[j];
                        let t3 = src[i3[j] as usize] * w3[j];
                        dst[j] = ((t0 + t1) + t2) + t3;
                    }
                }
                Ok(out)
            })?;
            return Tensor::from_vec(out, (n, c, self.out_h, self.out_w), dev);
        }
        let flat = x.contiguous()?.reshape((n, c, h * w))?;
        let mut acc: Option<Tensor> = None;
        for t in 0..4 {
            let idx = Tensor::from_slice(&self.idx[t], m, dev)?;
            let wt = Tensor::from_slice(&self.w[t], (1, 1, m), dev)?;
            let term = flat.index_select(&idx, 2)?.broadcast_mul(&wt)?;
            acc = Some(match acc {
                None => term,
                Some(a) => (a + term)?,
            });
        }
        match acc {
            Some(a) => a.reshape((n, c, self.out_h, self.out_w)),
            None => candle_core::bail!("empty warp table"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(h: usize, w: usize, bright: (usize, usize)) -> Tensor {
        let mut v = vec![0f32; h * w];
        v[bright.0 * w + bright.1] = 1.0;
        Tensor::from_vec(v, (1, 1, h, w), &Device::Cpu).unwrap()
    }

    fn argmax(t: &Tensor) -> (usize, f32) {
        let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let (i, m) = v
            .iter()
            .enumerate()
            .fold((0, f32::MIN), |b, (i, &x)| if x > b.1 { (i, x) } else { b });
        (i, m)
    }

    #[test]
    fn plus_90_turns_content_counter_clockwise_as_displayed() {
        // Content 10 columns right of the pivot ends 10 rows above it (spec §8).
        let (h, w) = (40, 40);
        let x = image(h, w, (20, 30));
        let rot = Rotation {
            angle_deg: 90.0,
            pivot: (20.0, 20.0),
            h,
            w,
        };
        let y = WarpTable::full(rot).apply(&x).unwrap();
        let (i, peak) = argmax(&y);
        assert_eq!((i / w, i % w), (10, 20));
        assert!(
            peak > 0.9 && peak < 1.0,
            "the (W-1)/W factors blur a 90° turn: {peak}"
        );
    }

    #[test]
    fn angle_zero_is_almost_the_identity() {
        let (h, w) = (20, 12);
        let v: Vec<f32> = (0..h * w).map(|i| (i % 7) as f32).collect();
        let x = Tensor::from_vec(v.clone(), (1, 1, h, w), &Device::Cpu).unwrap();
        let rot = Rotation {
            angle_deg: 0.0,
            pivot: (10.0, 6.0),
            h,
            w,
        };
        let y = WarpTable::full(rot)
            .apply(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let worst = y
            .iter()
            .zip(&v)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(worst < 1e-4, "{worst}");
    }

    #[test]
    fn the_gather_pass_equals_the_selections_exactly() {
        let (h, w) = (17, 12);
        let v: Vec<f32> = (0..2 * 3 * h * w)
            .map(|i| ((i * 29) % 13) as f32 * 0.37)
            .collect();
        let x = Tensor::from_vec(v, (2, 3, h, w), &Device::Cpu).unwrap();
        let rots: Vec<Rotation> = [0.0, 45.0, 170.0]
            .iter()
            .map(|&a| Rotation {
                angle_deg: a,
                pivot: (8.0, 5.5),
                h,
                w,
            })
            .collect();
        let table = WarpTable::new(&rots, 2, 10, 1, 9);
        let gathered = table.apply(&x).unwrap();
        // A tracked input takes candle's selections (which carry gradients).
        let tracked = candle_core::Var::from_tensor(&x).unwrap();
        let selected = table.apply(tracked.as_tensor()).unwrap();
        assert_eq!(gathered.dims(), &[2, 3, 30, 9]);
        let (a, b) = (
            gathered.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            selected.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        );
        assert_eq!(a, b);
        assert!(a.iter().any(|&v| v != 0.0));
    }

    #[test]
    fn window_equals_slice_of_full_warp() {
        let (h, w) = (30, 22);
        let v: Vec<f32> = (0..h * w).map(|i| ((i * 37) % 11) as f32).collect();
        let x = Tensor::from_vec(v, (1, 1, h, w), &Device::Cpu).unwrap();
        let rots: Vec<Rotation> = [0.0, 30.0, 200.0]
            .iter()
            .map(|&a| Rotation {
                angle_deg: a,
                pivot: (14.0, 9.0),
                h,
                w,
            })
            .collect();
        let win = WarpTable::new(&rots, 6, 16, 1, 16).apply(&x).unwrap();
        for (k, r) in rots.iter().enumerate() {
            let full = WarpTable::full(*r)
                .apply(&x)
                .unwrap()
                .narrow(2, 6, 16)
                .unwrap()
                .narrow(3, 1, 16)
                .unwrap();
            let part = win.narrow(2, 16 * k, 16).unwrap();
            let d = (full - part)
                .unwrap()
                .abs()
                .unwrap()
                .flatten_all()
                .unwrap()
                .max(0)
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert_eq!(d, 0.0);
        }
    }
}
