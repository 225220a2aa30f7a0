//! A stride-1 3×3 convolution with padding 1 as nine matrix products over shifted views of
//! one padded copy of the batch, without im2col's nine-fold copy (or col2im's scatter).
//!
//! The batch is copied once into a stack: per channel, the images one below the other, each
//! with its one-pixel zero border, rows `Wp = W + 2` long (`[C][B·Hp·Wp + 2]`, `Hp = H + 2`).
//! Output `(b, y, x)` is stack position `q = (b·Hp + y)·Wp + x`, and its tap `(ky, kx)` reads
//! position `q + ky·Wp + kx` of the input channels: for each tap the input is the stack
//! shifted by a constant, a `[C, N]` matrix with row stride `B·Hp·Wp + 2`. So
//!
//! * forward: `Y[O, N] = Σ_tap W_tap[O, C] · X_tap[C, N]`, with `W_tap` a strided view of the
//!   weights; the positions between the images' rows and between the images (2 of every `Wp`
//!   columns, 2 of every `Hp` rows) are computed and thrown away;
//! * `∂W_tap[O, C] = G[O, N] · X_tapᵀ`, with `G` the output gradient stacked the same way and
//!   zero at the thrown-away positions;
//! * `∂x`: the convolution of the gradient (stacked with its border, which is what the zeros
//!   of `G` are) with the transposed, flipped weights, the same nine products.
//!
//! It pays where the images are large enough that the border's share of the computed
//! positions is small ([`applies`]); tiny images keep im2col.

use crate::nn::kernels::gemm::{sgemm, Mat};
use crate::threads::kernel_threads;

/// Computed positions per output value at most (border included) for the stacked products
/// to serve: 20×20 images compute 1.21, 8×8 ones 1.56, 4×4 ones 2.25. Up to this bound they
/// trained the `fast` preset as fast as im2col or faster (`cliport bench --stages train`,
/// alternating runs against 1.3).
const MAX_OVERHEAD: f64 = 1.6;

/// Whether the stacked products serve a `k × k`, stride-`s`, padding-`p` convolution of
/// `h × w` images.
pub fn applies(k: usize, s: usize, p: usize, h: usize, w: usize) -> bool {
    k == 3 && s == 1 && p == 1 && h > 0 && w > 0 && {
        let computed = ((h + 2) * (w + 2)) as f64;
        computed <= MAX_OVERHEAD * (h * w) as f64
    }
}

/// Sizes of a stack of `b` images of `h × w`.
#[derive(Debug, Clone, Copy)]
pub struct Stack {
    pub b: usize,
    pub h: usize,
    pub w: usize,
}

impl Stack {
    fn hp(&self) -> usize {
        self.h + 2
    }

    fn wp(&self) -> usize {
        self.w + 2
    }

    /// Values per channel: the images with their borders, and 2 more that the last tap of
    /// the last position reads.
    pub fn plane(&self) -> usize {
        self.b * self.hp() * self.wp() + 2
    }

    /// Computed positions: through the last image's last output row.
    pub fn n(&self) -> usize {
        (self.b * self.hp() - 2) * self.wp()
    }

    /// `x [B, C, H, W]` (its channels `c0..`) stacked: `[C − c0][plane]`, every value written.
    pub fn stack(&self, x: &[f32], c: usize, c0: usize) -> Vec<f32> {
        let (h, w, wp) = (self.h, self.w, self.wp());
        let mut out = vec![0f32; (c - c0) * self.plane()];
        for (ci, plane) in out.chunks_mut(self.plane()).enumerate() {
            for b in 0..self.b {
                let img = &x[(b * c + c0 + ci) * h * w..][..h * w];
                for (y, row) in img.chunks(w).enumerate() {
                    let at = (b * self.hp() + y + 1) * wp + 1;
                    plane[at..at + w].copy_from_slice(row);
                }
            }
        }
        out
    }

    /// `out [B, R, H, W]` (its channels `r0..`; the ones before left as they are) from the
    /// computed positions `big [R − r0, N]`.
    pub fn unstack(&self, big: &[f32], r: usize, r0: usize, out: &mut [f32]) {
        let (h, w, n, wp) = (self.h, self.w, self.n(), self.wp());
        for (ri, rows) in big.chunks(n).enumerate() {
            for b in 0..self.b {
                let img = &mut out[(b * r + r0 + ri) * h * w..][..h * w];
                for (y, row) in img.chunks_mut(w).enumerate() {
                    row.copy_from_slice(&rows[(b * self.hp() + y) * wp..][..w]);
                }
            }
        }
    }

    /// `dst [R, N] = Σ_tap weights(tap) · stacked_tap`: `weights(tap)` an `[R, C]` view,
    /// `stacked` `C` planes ([`Self::stack`]).
    pub fn products<'a>(
        &self,
        dst: &mut [f32],
        weights: impl Fn(usize) -> Mat<'a>,
        stacked: &[f32],
    ) {
        let c = stacked.len() / self.plane();
        for tap in 0..9 {
            let off = (tap / 3) * self.wp() + tap % 3;
            let x = Mat {
                data: &stacked[off..],
                rows: c,
                cols: self.n(),
                row_stride: self.plane(),
                col_stride: 1,
            };
            sgemm(dst, weights(tap), x, tap > 0, kernel_threads());
        }
    }

    /// `gw [O, C, 3, 3] += ∂w` for the stacked gradient `g` (`O` planes, the output gradient
    /// at the positions of a padded image, zero elsewhere: [`Self::stack`] of it) and the
    /// stacked input `x` (`C` planes).
    pub fn weight_grad(&self, g: &[f32], x: &[f32], gw: &mut [f32]) {
        let (o, c, n) = (g.len() / self.plane(), x.len() / self.plane(), self.n());
        // The gradient at output position q is the stack's value at q + Wp + 1.
        let gm = Mat {
            data: &g[self.wp() + 1..],
            rows: o,
            cols: n,
            row_stride: self.plane(),
            col_stride: 1,
        };
        let mut part = vec![0f32; o * c];
        for tap in 0..9 {
            let off = (tap / 3) * self.wp() + tap % 3;
            let xt = Mat {
                data: &x[off..],
                rows: c,
                cols: n,
                row_stride: self.plane(),
                col_stride: 1,
            };
            sgemm(&mut part, xt, gm.t(), false, kernel_threads());
            for (ci, row) in part.chunks(o).enumerate() {
                for (oi, v) in row.iter().enumerate() {
                    gw[(oi * c + ci) * 9 + tap] += v;
                }
            }
        }
    }
}

/// `w [O, C, 3, 3]` as the `[O, C]` matrix of one tap.
pub fn tap_weights(w: &[f32], o: usize, c: usize, tap: usize) -> Mat<'_> {
    Mat {
        data: &w[tap..],
        rows: o,
        cols: c,
        row_stride: c * 9,
        col_stride: 9,
    }
}

/// The `[C − c0, O]` matrix of one tap of the transposed, flipped weights
/// (`w[o, c, 2 − ky, 2 − kx]`), which convolve the output gradient into `∂x` (channels `c0..`).
pub fn input_grad_weights(w: &[f32], o: usize, c: usize, c0: usize, tap: usize) -> Mat<'_> {
    Mat {
        data: &w[c0 * 9 + 8 - tap..],
        rows: c - c0,
        cols: o,
        row_stride: 9,
        col_stride: c * 9,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::compare::formula_values;

    /// The plain sums of a 3×3, padding-1 convolution.
    fn conv(
        x: &[f32],
        w: &[f32],
        (b, c, h, wd, o): (usize, usize, usize, usize, usize),
    ) -> Vec<f32> {
        let mut y = vec![0f32; b * o * h * wd];
        for bi in 0..b {
            for oi in 0..o {
                for yy in 0..h {
                    for xx in 0..wd {
                        let mut s = 0f32;
                        for ci in 0..c {
                            for ky in 0..3 {
                                for kx in 0..3 {
                                    let (iy, ix) = (yy + ky, xx + kx);
                                    if iy < 1 || ix < 1 || iy > h || ix > wd {
                                        continue;
                                    }
                                    s += w[((oi * c + ci) * 3 + ky) * 3 + kx]
                                        * x[((bi * c + ci) * h + iy - 1) * wd + ix - 1];
                                }
                            }
                        }
                        y[((bi * o + oi) * h + yy) * wd + xx] = s;
                    }
                }
            }
        }
        y
    }

    #[test]
    fn the_stacked_products_are_the_convolution_and_its_gradients() {
        for &(b, c, h, w, o) in &[(2, 3, 5, 7, 4), (3, 2, 6, 6, 5), (1, 4, 9, 4, 2)] {
            let s = Stack { b, h, w };
            let (x, wt, g) = (
                formula_values(&[b, c, h, w], 1),
                formula_values(&[o, c, 3, 3], 2),
                formula_values(&[b, o, h, w], 3),
            );
            let sx = s.stack(&x, c, 0);
            let mut big = vec![f32::NAN; o * s.n()];
            s.products(&mut big, |t| tap_weights(&wt, o, c, t), &sx);
            let mut y = vec![f32::NAN; b * o * h * w];
            s.unstack(&big, o, 0, &mut y);
            let want = conv(&x, &wt, (b, c, h, w, o));
            let close = |a: &[f32], e: &[f32]| {
                a.iter()
                    .zip(e)
                    .all(|(a, e)| (a - e).abs() <= 1e-5 * (1.0 + e.abs()))
            };
            assert!(close(&y, &want), "forward {b}×{c}×{h}×{w}→{o}");
            // Gradients of L = Σ g·y: ∂w[o,c,t] = Σ g·x shifted; ∂x = Σ g·w shifted. Check
            // them against the forward by linearity: L(x, w) is bilinear.
            let sg = s.stack(&g, o, 0);
            let mut gw = vec![0f32; o * c * 9];
            s.weight_grad(&sg, &sx, &mut gw);
            for (i, &v) in gw.iter().enumerate() {
                let mut e = vec![0f32; o * c * 9];
                e[i] = 1.0;
                let yi = conv(&x, &e, (b, c, h, w, o));
                let want: f32 = yi.iter().zip(&g).map(|(a, b)| a * b).sum();
                assert!((v - want).abs() <= 1e-4 * (1.0 + want.abs()), "∂w[{i}]");
            }
            for c0 in [0, 1] {
                let mut gbig = vec![f32::NAN; (c - c0) * s.n()];
                s.products(&mut gbig, |t| input_grad_weights(&wt, o, c, c0, t), &sg);
                let mut gx = vec![7f32; b * c * h * w];
                s.unstack(&gbig, c, c0, &mut gx);
                for (i, &v) in gx.iter().enumerate() {
                    let ci = (i / (h * w)) % c;
                    if ci < c0 {
                        assert_eq!(v, 7.0, "a frozen channel was written");
                        continue;
                    }
                    let mut e = vec![0f32; b * c * h * w];
                    e[i] = 1.0;
                    let yi = conv(&e, &wt, (b, c, h, w, o));
                    let want: f32 = yi.iter().zip(&g).map(|(a, b)| a * b).sum();
                    assert!((v - want).abs() <= 1e-4 * (1.0 + want.abs()), "∂x[{i}]");
                }
            }
        }
    }

    #[test]
    fn only_same_padded_stride_one_3x3_layers_on_large_enough_images_apply() {
        assert!(applies(3, 1, 1, 20, 20));
        assert!(applies(3, 1, 1, 8, 8));
        assert!(!applies(3, 1, 1, 4, 4));
        assert!(!applies(3, 1, 1, 6, 3));
        assert!(!applies(3, 2, 1, 40, 40));
        assert!(!applies(1, 1, 0, 40, 40));
        assert!(!applies(3, 1, 0, 40, 40));
    }
}
