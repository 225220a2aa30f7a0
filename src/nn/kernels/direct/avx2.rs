//! The AVX2 + FMA register loops of the direct kernels: 4 output channels × 16 pixels of sums
//! in two 8-lane registers.

use super::{ChannelSums, Epilogue, Shape, OB, XB};
use std::arch::x86_64::*;

/// The register loop of [`super::forward`] for the `L` live output channels of block `b`
/// over the padded input `xp [C, S, Hp, Wp]` and the packed weights. For output row `y` and
/// block `x0`, the reads are `xp[c, kx mod S, S·y+ky, x0 + kx/S .. +16]`, inside the row since
/// `Wp = Wo↑16 + (k − 1)/S`.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn block<const S: usize, const L: usize>(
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
        debug_assert!(s.s == S && xp.len() >= s.padded_len());
        let (hp, wp) = s.padded();
        let (ho, wo, kk) = (s.ho(), s.wo(), s.k * s.k);
        let xptr = xp.as_ptr();
        let wblock = packed.as_ptr().add(b * s.c * kk * OB);
        for y in 0..ho {
            for x0 in (0..wo).step_by(XB) {
                let mut acc = [[_mm256_setzero_ps(); 2]; L];
                for ci in 0..s.c {
                    for ky in 0..s.k {
                        // Row S·y + ky of each parity plane of channel ci.
                        let row = xptr.add((ci * S * hp + S * y + ky) * wp + x0);
                        for kx in 0..s.k {
                            let at = row.add((kx % S) * hp * wp + kx / S);
                            let a0 = _mm256_loadu_ps(at);
                            let a1 = _mm256_loadu_ps(at.add(8));
                            let wv = wblock.add(((ci * s.k + ky) * s.k + kx) * OB);
                            for (j, acc) in acc.iter_mut().enumerate() {
                                let wj = _mm256_broadcast_ss(&*wv.add(j));
                                acc[0] = _mm256_fmadd_ps(a0, wj, acc[0]);
                                acc[1] = _mm256_fmadd_ps(a1, wj, acc[1]);
                            }
                        }
                    }
                }
                let n = (wo - x0).min(XB);
                for (j, acc) in acc.iter_mut().enumerate() {
                    let o = b * OB + j;
                    let at = (o * ho + y) * wo + x0;
                    let relu = match epilogue {
                        Epilogue::None => false,
                        Epilogue::Bias(bias, relu) => {
                            let bv = _mm256_set1_ps(bias[o]);
                            acc[0] = _mm256_add_ps(acc[0], bv);
                            acc[1] = _mm256_add_ps(acc[1], bv);
                            relu
                        }
                        Epilogue::Residual(r, relu) => {
                            let r = &r[at..][..n];
                            let mut rv = [0f32; XB];
                            rv[..n].copy_from_slice(r);
                            acc[0] = _mm256_add_ps(acc[0], _mm256_loadu_ps(rv.as_ptr()));
                            acc[1] = _mm256_add_ps(acc[1], _mm256_loadu_ps(rv.as_ptr().add(8)));
                            relu
                        }
                    };
                    if relu {
                        let zero = _mm256_setzero_ps();
                        acc[0] = _mm256_max_ps(acc[0], zero);
                        acc[1] = _mm256_max_ps(acc[1], zero);
                    }
                    let dst = &mut out[at..][..n];
                    if n == XB {
                        _mm256_storeu_ps(dst.as_mut_ptr(), acc[0]);
                        _mm256_storeu_ps(dst.as_mut_ptr().add(8), acc[1]);
                    } else {
                        let mut tmp = [0f32; XB];
                        _mm256_storeu_ps(tmp.as_mut_ptr(), acc[0]);
                        _mm256_storeu_ps(tmp.as_mut_ptr().add(8), acc[1]);
                        for (d, t) in dst.iter_mut().zip(tmp) {
                            *d = t;
                        }
                    }
                }
            }
        }
    }
}

/// Horizontal sum of 8 lanes.
#[target_feature(enable = "avx2,fma")]
unsafe fn hsum(v: __m256) -> f32 {
    let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
    let s = _mm_add_ss(s, _mm_shuffle_ps(s, s, 1));
    _mm_cvtss_f32(s)
}

/// `sums[c][j][kx] = Σ_{y,x} gp[b·OB+j, y, x] · xp[ci + c, y+ky, x+kx]` for the `L` live
/// channels `j` of block `b` and the `G` input channels `ci .. ci + G`, over the padded output
/// gradient `gp [O, Ho, Wo↑16]` (zeros past `Wo`) and the padded input, for kernels `K` wide
/// at stride `S`: per 8 pixels, `L` gradient loads (shared by the `G` channels), `G·K` input
/// loads and `G·L·K` multiply-adds. Each sum adds its products in the same order whatever
/// `G`. Reads `xp[ci + c, kx mod S, S·y+ky, x0 + kx/S .. +8]` with `x0 + 8 ≤ Wo↑16` and
/// `kx < K`, inside rows of `Wp = Wo↑16 + (K − 1)/S`.
#[target_feature(enable = "avx2,fma")]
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
        let mut acc = [[[_mm256_setzero_ps(); K]; L]; G];
        for y in 0..ho {
            let grow = gp.as_ptr().add((b * OB * ho + y) * wb);
            for x0 in (0..wb).step_by(8) {
                let mut gv = [_mm256_setzero_ps(); L];
                for (j, v) in gv.iter_mut().enumerate() {
                    *v = _mm256_loadu_ps(grow.add(j * ho * wb + x0));
                }
                for (c, acc) in acc.iter_mut().enumerate() {
                    let xrow = xp.as_ptr().add(((ci + c) * S * hp + S * y + ky) * wp);
                    for kx in 0..K {
                        let xv = _mm256_loadu_ps(xrow.add((kx % S) * hp * wp + x0 + kx / S));
                        for (acc, g) in acc.iter_mut().zip(&gv) {
                            acc[kx] = _mm256_fmadd_ps(*g, xv, acc[kx]);
                        }
                    }
                }
            }
        }
        for (acc, sums) in acc.iter().zip(sums.iter_mut()) {
            for (row, sums) in acc.iter().zip(sums.iter_mut()) {
                for kx in 0..K {
                    sums[kx] = hsum(row[kx]);
                }
            }
        }
    }
}
