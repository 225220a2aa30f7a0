//! The AVX-512 register loops of the direct kernels, on the same padded layouts as [`super::avx2`]:
//! a block of 16 pixels is one 16-lane register, and the forward computes two output rows at
//! once, so that each broadcast weight serves twice the multiply-adds.
//!
//! Each output value's sum runs over `(c, ky, kx)` in the same order as the AVX2 loop, one
//! multiply-add at a time, so the forward and `∂x` give the same bits on both; `∂w`'s sums are
//! split over 16 lanes instead of 8 before they are added up, and may differ in the last bits.

use super::{Epilogue, Shape, OB, XB};
use std::arch::x86_64::*;

/// The register loop of [`super::forward`] for the `L` live output channels of block `b`
/// over the padded input `xp [C, S, Hp, Wp]` and the packed weights. For output row `y` and
/// block `x0`, the reads are `xp[c, kx mod S, S·y+ky, x0 + kx/S .. +16]`, inside the row since
/// `Wp = Wo↑16 + (k − 1)/S`: rows two at a time, the last
/// one alone when there is an odd number.
#[target_feature(enable = "avx512f")]
pub unsafe fn block<const S: usize, const L: usize>(
    s: &Shape,
    xp: &[f32],
    packed: &[f32],
    b: usize,
    epilogue: Epilogue,
    out: &mut [f32],
) {
    debug_assert!(s.s == S && xp.len() >= s.padded_len());
    let ho = s.ho();
    let mut y = 0;
    while y < ho {
        if y + 1 < ho {
            rows::<S, L, 2>(s, xp, packed, b, y, epilogue, out);
            y += 2;
        } else {
            rows::<S, L, 1>(s, xp, packed, b, y, epilogue, out);
            y += 1;
        }
    }
}

/// Output rows `y .. y + R` of block `b`'s `L` channels.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn rows<const S: usize, const L: usize, const R: usize>(
    s: &Shape,
    xp: &[f32],
    packed: &[f32],
    b: usize,
    y: usize,
    epilogue: Epilogue,
    out: &mut [f32],
) {
    let (hp, wp) = s.padded();
    let (ho, wo, kk) = (s.ho(), s.wo(), s.k * s.k);
    let xptr = xp.as_ptr();
    let wblock = packed.as_ptr().add(b * s.c * kk * OB);
    for x0 in (0..wo).step_by(XB) {
        let mut acc = [[_mm512_setzero_ps(); L]; R];
        for ci in 0..s.c {
            for ky in 0..s.k {
                for kx in 0..s.k {
                    let mut a = [_mm512_setzero_ps(); R];
                    for (r, a) in a.iter_mut().enumerate() {
                        // Row S·(y + r) + ky of parity plane kx mod S of channel ci.
                        let row = xptr.add((ci * S * hp + S * (y + r) + ky) * wp + x0);
                        *a = _mm512_loadu_ps(row.add((kx % S) * hp * wp + kx / S));
                    }
                    let wv = wblock.add(((ci * s.k + ky) * s.k + kx) * OB);
                    let mut wj = [_mm512_setzero_ps(); L];
                    for (j, w) in wj.iter_mut().enumerate() {
                        *w = _mm512_set1_ps(*wv.add(j));
                    }
                    for (acc, a) in acc.iter_mut().zip(&a) {
                        for (acc, w) in acc.iter_mut().zip(&wj) {
                            *acc = _mm512_fmadd_ps(*a, *w, *acc);
                        }
                    }
                }
            }
        }
        let n = (wo - x0).min(XB);
        let mask: __mmask16 = if n == XB { !0 } else { (1u16 << n) - 1 };
        for (r, acc) in acc.iter_mut().enumerate() {
            for (j, acc) in acc.iter_mut().enumerate() {
                let o = b * OB + j;
                let at = (o * ho + y + r) * wo + x0;
                let relu = match epilogue {
                    Epilogue::None => false,
                    Epilogue::Bias(bias, relu) => {
                        *acc = _mm512_add_ps(*acc, _mm512_set1_ps(bias[o]));
                        relu
                    }
                    Epilogue::Residual(res, relu) => {
                        let res = &res[at..][..n];
                        *acc = _mm512_add_ps(*acc, _mm512_maskz_loadu_ps(mask, res.as_ptr()));
                        relu
                    }
                };
                if relu {
                    *acc = _mm512_max_ps(*acc, _mm512_setzero_ps());
                }
                let dst = &mut out[at..][..n];
                _mm512_mask_storeu_ps(dst.as_mut_ptr(), mask, *acc);
            }
        }
    }
}

/// `sums[j][kx] = Σ_{y,x} gp[b·OB+j, y, x] · xp[ci, y+ky, x+kx]` for the `L` live channels `j`
/// of block `b`, over the padded output gradient `gp [O, Ho, Wo↑16]` (zeros past `Wo`) and
/// the padded input, for kernels `K` wide at stride `S`: per 16 pixels, `K` input loads, `L`
/// gradient loads and `L·K` multiply-adds. Reads `xp[ci, kx mod S, S·y+ky, x0 + kx/S .. +16]`
/// with `x0 + 16 ≤ Wo↑16` and `kx < K`, inside rows of `Wp = Wo↑16 + (K − 1)/S`.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn weight_sums_k<const K: usize, const S: usize, const L: usize>(
    s: &Shape,
    xp: &[f32],
    gp: &[f32],
    b: usize,
    ci: usize,
    ky: usize,
    sums: &mut [[f32; 3]; OB],
) {
    let (hp, wp) = s.padded();
    let (ho, wb) = (s.ho(), s.wo_blocks());
    debug_assert!(
        s.k == K && s.s == S && xp.len() >= s.padded_len() && gp.len() >= (b * OB + L) * ho * wb
    );
    let mut acc = [[_mm512_setzero_ps(); K]; L];
    for y in 0..ho {
        let xrow = xp.as_ptr().add((ci * S * hp + S * y + ky) * wp);
        let grow = gp.as_ptr().add((b * OB * ho + y) * wb);
        for x0 in (0..wb).step_by(XB) {
            let mut xs = [_mm512_setzero_ps(); K];
            for (kx, v) in xs.iter_mut().enumerate() {
                *v = _mm512_loadu_ps(xrow.add((kx % S) * hp * wp + x0 + kx / S));
            }
            for (j, acc) in acc.iter_mut().enumerate() {
                let gv = _mm512_loadu_ps(grow.add(j * ho * wb + x0));
                for kx in 0..K {
                    acc[kx] = _mm512_fmadd_ps(gv, xs[kx], acc[kx]);
                }
            }
        }
    }
    for (j, row) in acc.iter().enumerate() {
        for kx in 0..K {
            sums[j][kx] = _mm512_reduce_add_ps(row[kx]);
        }
    }
}
