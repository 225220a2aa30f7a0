//! The AVX-512 register loops of the direct kernels, on the same padded layouts as [`super::avx2`]:
//! a block of 16 pixels is one 16-lane register, and the forward computes two output rows at
//! once, so that each broadcast weight serves twice the multiply-adds.
//!
//! Each output value's sum runs over `(c, ky, kx)` in the same order as the AVX2 loop, one
//! multiply-add at a time, so the forward and `∂x` give the same bits on both; `∂w`'s sums are
//! split over 16 lanes instead of 8 before they are added up, and may differ in the last bits.

use super::{ChannelSums, Epilogue, PointwiseImage, Shape, OB, XB};
use std::arch::x86_64::*;

/// The register loop of [`super::forward`] for the `L` live output channels of block `b`
/// over the padded input `xp [C, S, Hp, Wp]` and the packed weights, for kernels `K` wide (a
/// constant, so that the taps' loops unroll and their addresses fold). For output row `y` and
/// block `x0`, the reads are `xp[c, kx mod S, S·y+ky, x0 + kx/S .. +16]`, inside the row since
/// `Wp = Wo↑16 + (K − 1)/S`: rows two at a time, the last one alone when there is an odd
/// number.
#[target_feature(enable = "avx512f")]
pub unsafe fn block<const S: usize, const L: usize, const K: usize>(
    s: &Shape,
    xp: &[f32],
    packed: &[f32],
    b: usize,
    epilogue: Epilogue,
    out: &mut [f32],
) {
    // SAFETY: this function's own contract (its `# Safety` section, or the target
    // features it is compiled for) is what its caller upholds.
    unsafe {
        debug_assert!(s.s == S && s.k == K && xp.len() >= s.padded_len());
        let ho = s.ho();
        let mut y = 0;
        while y < ho {
            if y + 1 < ho {
                rows::<S, L, 2, K>(s, xp, packed, b, y, epilogue, out);
                y += 2;
            } else {
                rows::<S, L, 1, K>(s, xp, packed, b, y, epilogue, out);
                y += 1;
            }
        }
    }
}

/// Output rows `y .. y + R` of block `b`'s `L` channels.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn rows<const S: usize, const L: usize, const R: usize, const K: usize>(
    s: &Shape,
    xp: &[f32],
    packed: &[f32],
    b: usize,
    y: usize,
    epilogue: Epilogue,
    out: &mut [f32],
) {
    // SAFETY: this function's own contract (its `# Safety` section, or the target
    // features it is compiled for) is what its caller upholds.
    unsafe {
        let (hp, wp) = s.padded();
        let (ho, wo, kk) = (s.ho(), s.wo(), K * K);
        let xptr = xp.as_ptr();
        let wblock = packed.as_ptr().add(b * s.c * kk * OB);
        for x0 in (0..wo).step_by(XB) {
            let mut acc = [[_mm512_setzero_ps(); L]; R];
            for ci in 0..s.c {
                for ky in 0..K {
                    for kx in 0..K {
                        let mut a = [_mm512_setzero_ps(); R];
                        for (r, a) in a.iter_mut().enumerate() {
                            // Row S·(y + r) + ky of parity plane kx mod S of channel ci.
                            let row = xptr.add((ci * S * hp + S * (y + r) + ky) * wp + x0);
                            *a = _mm512_loadu_ps(row.add((kx % S) * hp * wp + kx / S));
                        }
                        let wv = wblock.add(((ci * K + ky) * K + kx) * OB);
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
}

/// `sums[c][j][kx] = Σ_{y,x} gp[b·OB+j, y, x] · xp[ci + c, y+ky, x+kx]` for the `L` live
/// channels `j` of block `b` and the `G` input channels `ci .. ci + G`, over the padded output
/// gradient `gp [O, Ho, Wo↑16]` (zeros past `Wo`) and the padded input, for kernels `K` wide
/// at stride `S`: per 16 pixels, `L` gradient loads (shared by the `G` channels), `G·K` input
/// loads and `G·L·K` multiply-adds. Each sum adds its products in the same order whatever
/// `G`. Reads `xp[ci + c, kx mod S, S·y+ky, x0 + kx/S .. +16]` with `x0 + 16 ≤ Wo↑16` and
/// `kx < K`, inside rows of `Wp = Wo↑16 + (K − 1)/S`.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn weight_sums_k<const K: usize, const S: usize, const L: usize, const G: usize>(
    s: &Shape,
    xp: &[f32],
    gp: &[f32],
    b: usize,
    ci: usize,
    ky: usize,
    sums: &mut ChannelSums,
) {
    // SAFETY: this function's own contract (its `# Safety` section, or the target
    // features it is compiled for) is what its caller upholds.
    unsafe {
        let (hp, wp) = s.padded();
        let (ho, wb) = (s.ho(), s.wo_blocks());
        debug_assert!(
            s.k == K
                && s.s == S
                && ci + G <= s.c
                && G <= sums.len()
                && xp.len() >= s.padded_len()
                && gp.len() >= (b * OB + L) * ho * wb
        );
        let mut acc = [[[_mm512_setzero_ps(); K]; L]; G];
        for y in 0..ho {
            let grow = gp.as_ptr().add((b * OB * ho + y) * wb);
            for x0 in (0..wb).step_by(XB) {
                let mut gv = [_mm512_setzero_ps(); L];
                for (j, v) in gv.iter_mut().enumerate() {
                    *v = _mm512_loadu_ps(grow.add(j * ho * wb + x0));
                }
                for (c, acc) in acc.iter_mut().enumerate() {
                    let xrow = xp.as_ptr().add(((ci + c) * S * hp + S * y + ky) * wp);
                    for kx in 0..K {
                        let xv = _mm512_loadu_ps(xrow.add((kx % S) * hp * wp + x0 + kx / S));
                        for (acc, g) in acc.iter_mut().zip(&gv) {
                            acc[kx] = _mm512_fmadd_ps(*g, xv, acc[kx]);
                        }
                    }
                }
            }
        }
        for (acc, sums) in acc.iter().zip(sums.iter_mut()) {
            for (row, sums) in acc.iter().zip(sums.iter_mut()) {
                for kx in 0..K {
                    sums[kx] = _mm512_reduce_add_ps(row[kx]);
                }
            }
        }
    }
}

/// [`super::pointwise_backward`] for `C` input and `O` output channels, with or without the
/// ReLU's mask (`RELU`), `∂x` (`GX`) and the masked gradient's copy (`MASKED`), each a
/// constant so that the loop has no branch and its sums stay in registers: per 16 pixels,
/// the `O` gradient vectors are loaded (and masked) once, then serve the `O·C` sums of `∂w`,
/// the `O` sums of `∂b` and the `C` values of `∂x`. Each `∂x` value adds its `O` products in
/// the order of the transposed convolution's loop.
#[target_feature(enable = "avx512f")]
pub unsafe fn pointwise_backward<
    const C: usize,
    const O: usize,
    const RELU: bool,
    const GX: bool,
    const MASKED: bool,
>(
    p: &mut PointwiseImage,
) {
    // SAFETY: this function's own contract (its `# Safety` section, or the target
    // features it is compiled for) is what its caller upholds.
    unsafe {
        let n = p.n;
        debug_assert!(
            p.x.len() >= C * n
                && p.g.len() >= O * n
                && p.w.len() >= O * C
                && (!RELU || p.relu_out.is_some())
                && (!GX || p.gx.is_some())
                && (!MASKED || p.masked.is_some())
        );
        let mut w = [[0f32; C]; O];
        for (o, row) in w.iter_mut().enumerate() {
            row.copy_from_slice(&p.w[o * C..][..C]);
        }
        let (x, g) = (p.x.as_ptr(), p.g.as_ptr());
        let y = p.relu_out.map_or(g, |y| y.as_ptr());
        let gx =
            p.gx.as_deref_mut()
                .map_or(std::ptr::null_mut(), |v| v.as_mut_ptr());
        let masked = p
            .masked
            .as_deref_mut()
            .map_or(std::ptr::null_mut(), |v| v.as_mut_ptr());
        let mut acc = [[_mm512_setzero_ps(); C]; O];
        let mut bias = [_mm512_setzero_ps(); O];
        let mut x0 = 0;
        while x0 < n {
            let left = n - x0;
            let m: __mmask16 = if left >= XB { !0 } else { (1u16 << left) - 1 };
            let mut gv = [_mm512_setzero_ps(); O];
            for o in 0..O {
                let mut v = _mm512_maskz_loadu_ps(m, g.add(o * n + x0));
                if RELU {
                    let yv = _mm512_maskz_loadu_ps(m, y.add(o * n + x0));
                    let positive = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(yv, _mm512_setzero_ps());
                    v = _mm512_maskz_mov_ps(positive, v);
                }
                if MASKED {
                    _mm512_mask_storeu_ps(masked.add(o * n + x0), m, v);
                }
                bias[o] = _mm512_add_ps(bias[o], v);
                gv[o] = v;
            }
            for c in 0..C {
                let xv = _mm512_maskz_loadu_ps(m, x.add(c * n + x0));
                for o in 0..O {
                    acc[o][c] = _mm512_fmadd_ps(gv[o], xv, acc[o][c]);
                }
                if GX {
                    let mut s = _mm512_mul_ps(gv[0], _mm512_set1_ps(w[0][c]));
                    for o in 1..O {
                        s = _mm512_fmadd_ps(gv[o], _mm512_set1_ps(w[o][c]), s);
                    }
                    _mm512_mask_storeu_ps(gx.add(c * n + x0), m, s);
                }
            }
            x0 += XB;
        }
        for (o, acc) in acc.iter().enumerate() {
            for (c, v) in acc.iter().enumerate() {
                p.gw[o * C + c] += _mm512_reduce_add_ps(*v);
            }
        }
        if !p.gb.is_empty() {
            for (sum, v) in p.gb.iter_mut().zip(&bias) {
                *sum += _mm512_reduce_add_ps(*v);
            }
        }
    }
}

/// [`super::input_grad_stride2`] for the `L` live input channels of block `b`: output row
/// `iy` and 16 even columns `2u` with their 16 odd neighbours `2u + 1` at a time. An even row
/// takes tap row 1 of gradient row `iy/2`, an odd one tap row 0 of row `(iy+1)/2` and tap row
/// 2 of row `(iy−1)/2`; an even column takes tap column 1 at gradient column `u`, an odd one
/// tap column 0 at `u + 1` and tap column 2 at `u`. `gp [O, Ho+1, Wr]` is the gradient with a
/// zero row below and zeros past `Wo` (`Wr ≥ U↑16 + 1`, `U = ⌈W/2⌉`); the two sums are
/// interleaved into the row of `gx [C, H, W]` as they are stored.
#[target_feature(enable = "avx512f")]
pub unsafe fn input_grad_stride2<const L: usize>(
    s: &Shape,
    gp: &[f32],
    (rows, wr): (usize, usize),
    packed: &[f32],
    b: usize,
    gx: &mut [f32],
) {
    // SAFETY: this function's own contract (its `# Safety` section, or the target
    // features it is compiled for) is what its caller upholds.
    unsafe {
        let (h, w) = (s.h, s.w);
        let u_count = w.div_ceil(2);
        debug_assert!(
            s.s == 2
                && s.k == 3
                && s.p == 1
                && gp.len() >= s.o * rows * wr
                && wr > u_count.div_ceil(XB) * XB
                && gx.len() >= (b * OB + L) * h * w
        );
        let wblock = packed.as_ptr().add(b * s.o * 9 * OB);
        // Lanes 2k ← even sum k, 2k + 1 ← odd sum k: the first 8 pairs, then the last 8.
        let first = _mm512_set_epi32(23, 7, 22, 6, 21, 5, 20, 4, 19, 3, 18, 2, 17, 1, 16, 0);
        let last = _mm512_set_epi32(31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8);
        for iy in 0..h {
            let v = iy / 2;
            let taps: &[(usize, usize)] = if iy % 2 == 0 {
                &[(v, 1)]
            } else {
                &[(v + 1, 0), (v, 2)]
            };
            for u0 in (0..u_count).step_by(XB) {
                let mut even = [_mm512_setzero_ps(); L];
                let mut odd = [_mm512_setzero_ps(); L];
                for o in 0..s.o {
                    for &(y, ky) in taps {
                        let row = gp.as_ptr().add((o * rows + y) * wr + u0);
                        let (at, next) = (_mm512_loadu_ps(row), _mm512_loadu_ps(row.add(1)));
                        let wv = wblock.add((o * 9 + ky * 3) * OB);
                        for j in 0..L {
                            even[j] = _mm512_fmadd_ps(at, _mm512_set1_ps(*wv.add(OB + j)), even[j]);
                            odd[j] = _mm512_fmadd_ps(next, _mm512_set1_ps(*wv.add(j)), odd[j]);
                            odd[j] =
                                _mm512_fmadd_ps(at, _mm512_set1_ps(*wv.add(2 * OB + j)), odd[j]);
                        }
                    }
                }
                let x0 = 2 * u0;
                for j in 0..L {
                    let row = gx.as_mut_ptr().add(((b * OB + j) * h + iy) * w);
                    for (half, idx) in [first, last].into_iter().enumerate() {
                        let at = x0 + half * XB;
                        if at >= w {
                            break;
                        }
                        let n = (w - at).min(XB);
                        let mask: __mmask16 = if n == XB { !0 } else { (1u16 << n) - 1 };
                        let v = _mm512_permutex2var_ps(even[j], idx, odd[j]);
                        _mm512_mask_storeu_ps(row.add(at), mask, v);
                    }
                }
            }
        }
    }
}
