//! Winograd's minimal filtering for stride-1 3×3 convolutions: F(m×m, 3×3) computes an m×m
//! block of outputs from an (m+2)×(m+2) input tile with (m+2)² multiplications per input and
//! output channel pair, instead of 9m² (F(2,3): 2.25× fewer, F(4,3): 4×, F(6,3): 5.06×).
//!
//! Each tile size's matrices come from the Toom-Cook construction at the interpolation points
//! 0, ±1, ±2, ±½ and ∞, in f64 (no hand-typed tables). A convolution runs in bands of tile rows
//! through three steps:
//! 1. the input transform `Bᵀ d B` of every tile and channel, into `U [C][t²][tiles]`;
//! 2. one matrix product per tile position `p < t²`: `M_p [O, tiles] = V_p [O, C] × U_p`, with
//!    the weights `V = G g Gᵀ` transformed at each call (see `V_BUDGET` for why not once);
//! 3. the output transform `Aᵀ M A`, plus the bias, into the output rows.
//!
//! The error grows with the tile: the larger tiles' coefficients (up to 32 in `Aᵀ` of F(6,3))
//! cost a few bits of f32; the tests state each tile size's measured error (all within 1e-5 of
//! the largest output).

use crate::nn::kernels::gemm::{sgemm, Mat};
use crate::nn::kernels::scratch::{output_buffer, with_scratch};
use rayon::prelude::*;
use std::sync::OnceLock;

/// The output block sizes this module computes: F(2,3), F(4,3), F(6,3).
pub const TILE_SIZES: [usize; 3] = [2, 4, 6];

/// Transformed input values per band (`C·t²·tiles`, 8 MB): enough tiles for the per-position
/// products to run near the GEMM's peak, few enough for a band to stay in the last-level cache.
const BAND_VALUES: usize = 2 << 20;

/// The transform matrices of F(m×m, 3×3), row-major, as f32 (and `G` in f64 for the weights).
#[derive(Debug)]
pub struct Transforms {
    /// Outputs per tile side.
    pub m: usize,
    /// Inputs per tile side, `m + 2`.
    pub n: usize,
    /// `Aᵀ`, `m × n`.
    at: Vec<f32>,
    /// `G`, `n × 3`.
    g: Vec<f64>,
    /// `Bᵀ`, `n × n`.
    bt: Vec<f32>,
}

/// The interpolation points of the Toom-Cook construction (∞ is the last, implicit one).
const POINTS: [f64; 7] = [0.0, 1.0, -1.0, 2.0, -2.0, 0.5, -0.5];

impl Transforms {
    /// F(m×m, 3×3) for `m` in [`TILE_SIZES`]: `None` for any other size.
    pub fn get(m: usize) -> Option<&'static Transforms> {
        static CELLS: [OnceLock<Transforms>; 3] =
            [OnceLock::new(), OnceLock::new(), OnceLock::new()];
        let i = TILE_SIZES.iter().position(|&s| s == m)?;
        Some(CELLS[i].get_or_init(|| Transforms::build(m)))
    }

    /// The Toom-Cook matrices for `m` outputs of a 3-tap correlation at the first `m + 1` of
    /// [`POINTS`] and ∞: `Aᵀ[i][j] = p_jⁱ`, `G[j][k] = p_jᵏ / Π_{l≠j}(p_j − p_l)`, and row `j`
    /// of `Bᵀ` the coefficients of `Π_{l≠j}(x − p_l)` (the last row: of `Π_l(x − p_l)`).
    fn build(m: usize) -> Transforms {
        let n = m + 2;
        let pts = &POINTS[..n - 1];
        let mut at = vec![0f64; m * n];
        for i in 0..m {
            for (j, &p) in pts.iter().enumerate() {
                at[i * n + j] = p.powi(i as i32);
            }
        }
        at[(m - 1) * n + n - 1] = 1.0;
        let mut g = vec![0f64; n * 3];
        for (j, &pj) in pts.iter().enumerate() {
            let f: f64 = pts
                .iter()
                .enumerate()
                .filter(|&(l, _)| l != j)
                .map(|(_, &pl)| pj - pl)
                .product();
            for k in 0..3 {
                g[j * 3 + k] = pj.powi(k as i32) / f;
            }
        }
        g[(n - 1) * 3 + 2] = 1.0;
        // Coefficients (ascending powers) of Π (x − p_l) over the points `keep` admits.
        let poly = |keep: &dyn Fn(usize) -> bool| {
            let mut c = vec![1f64];
            for (l, &pl) in pts.iter().enumerate() {
                if keep(l) {
                    let mut next = vec![0f64; c.len() + 1];
                    for (i, &v) in c.iter().enumerate() {
                        next[i] -= pl * v;
                        next[i + 1] += v;
                    }
                    c = next;
                }
            }
            c
        };
        let mut bt = vec![0f64; n * n];
        for j in 0..n {
            let c = if j < n - 1 {
                poly(&|l| l != j)
            } else {
                poly(&|_| true)
            };
            bt[j * n..j * n + c.len()].copy_from_slice(&c);
        }
        Transforms {
            m,
            n,
            at: at.iter().map(|&v| v as f32).collect(),
            g,
            bt: bt.iter().map(|&v| v as f32).collect(),
        }
    }
}

/// Most values of transformed weights a convolution holds at once (32 MB): a layer whose
/// `V [t²][O][C]` is larger transforms its positions a group at a time, each group just
/// before its products. The weights are transformed at every call, not kept: kept, they would
/// be `t²/9` times the layer's own (4× for F(4,3)), and the full network's 3×3 layers already
/// hold 0.8 GB of weights per act().
const V_BUDGET: usize = 8 << 20;

/// `V [g][O·C]` for the positions `p0 .. p0 + g` of every kernel of `w [O, C, 3, 3]`: one
/// product `K [g, 9] × wᵀ [9, O·C]`, `K[j][ky·3 + kx] = G[i][ky] G[jj][kx]` for position
/// `p0 + j = i·n + jj`, so that each position's `[O, C]` matrix is contiguous.
fn transform_weight_group(
    tr: &Transforms,
    w: &[f32],
    oc: usize,
    p0: usize,
    g: usize,
    v: &mut [f32],
    threads: usize,
) {
    let n = tr.n;
    let mut k = vec![0f32; g * 9];
    for j in 0..g {
        let (i, jj) = ((p0 + j) / n, (p0 + j) % n);
        for ky in 0..3 {
            for kx in 0..3 {
                k[j * 9 + ky * 3 + kx] = (tr.g[i * 3 + ky] * tr.g[jj * 3 + kx]) as f32;
            }
        }
    }
    sgemm(
        &mut v[..g * oc],
        Mat::rows(&k, g, 9),
        Mat::rows(w, oc, 9).t(),
        false,
        threads,
    );
}

/// The shape of one Winograd convolution: `[B, C, H, W]` in, `O` out, zero padding `p ≤ 2`.
#[derive(Debug, Clone, Copy)]
pub struct Shape {
    pub b: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub p: usize,
}

impl Shape {
    pub fn ho(&self) -> usize {
        self.h + 2 * self.p - 2
    }
    pub fn wo(&self) -> usize {
        self.w + 2 * self.p - 2
    }
}

/// `x [B, C, H, W]` ⋆ `w [O, C, 3, 3]` (+ `bias [O]`) by F(m×m, 3×3), stride 1, zero padding
/// `s.p ≤ 2`, on up to `threads` threads → `[B, O, Ho, Wo]` (row-major). `None` when `m` is not
/// in [`TILE_SIZES`] or the sizes disagree.
pub fn conv3x3(
    x: &[f32],
    s: Shape,
    m: usize,
    w: &[f32],
    bias: Option<&[f32]>,
    threads: usize,
) -> Option<Vec<f32>> {
    conv3x3_within(x, s, m, w, bias, threads, (V_BUDGET, BAND_VALUES))
}

/// Where the tiles of a convolution are: tile `t` (over all images, row-major within each)
/// is image `t / per_image`, tile row `(t mod per_image) / tiles_x`, column `… mod tiles_x`.
#[derive(Debug, Clone, Copy)]
struct Tiling {
    m: usize,
    tiles_x: usize,
    per_image: usize,
}

impl Tiling {
    /// (image, first output row, first output column) of tile `t`.
    fn place(&self, t: usize) -> (usize, usize, usize) {
        let (bi, r) = (t / self.per_image, t % self.per_image);
        (bi, (r / self.tiles_x) * self.m, (r % self.tiles_x) * self.m)
    }
}

/// [`conv3x3`] holding at most `v_budget` transformed weights and (above 64 tiles) about
/// `band_values` transformed input values at once.
fn conv3x3_within(
    x: &[f32],
    s: Shape,
    m: usize,
    w: &[f32],
    bias: Option<&[f32]>,
    threads: usize,
    (v_budget, band_values): (usize, usize),
) -> Option<Vec<f32>> {
    let tr = Transforms::get(m)?;
    let n = tr.n;
    let nn = n * n;
    let c = s.c;
    let o = w.len() / (9 * c.max(1));
    let fits = c > 0
        && o > 0
        && w.len() == o * c * 9
        && x.len() == s.b * c * s.h * s.w
        && s.p <= 2
        && s.h + 2 * s.p >= 3
        && s.w + 2 * s.p >= 3
        && bias.is_none_or(|b| b.len() == o);
    if !fits {
        return None;
    }
    let (ho, wo) = (s.ho(), s.wo());
    let tiling = Tiling {
        m,
        tiles_x: wo.div_ceil(m),
        per_image: ho.div_ceil(m) * wo.div_ceil(m),
    };
    let total = s.b * tiling.per_image;
    // All positions' weights at once when they fit the budget (transformed once, whatever
    // the number of bands); else a group of positions at a time, in every band.
    let v_whole = nn * o * c <= v_budget;
    let group = if v_whole {
        nn
    } else {
        (v_budget / (o * c)).clamp(1, nn)
    };
    // A grouped layer transforms its weights again in every band: it takes bands 8× larger
    // (the widest layers of the act, at 1/32 of the image, fit one band).
    let band_values = if v_whole {
        band_values
    } else {
        8 * band_values
    };
    let band = (band_values / (c * nn)).max(64).min(total);
    // SAFETY: every value is written below before any is read.
    let mut out = unsafe { output_buffer(s.b * o * ho * wo) };
    let par = threads > 1;
    let isa = Isa::detect();
    let u_len = c * nn * band;
    let m_len = nn * o * band;
    let y_len = o * m * m * band;
    let v_len = group * o * c;
    let mut taps = vec![0isize; nn * band];
    with_scratch(u_len + m_len + y_len + v_len, |buf| {
        let (u, rest) = buf.split_at_mut(u_len);
        let (mm, rest) = rest.split_at_mut(m_len);
        let (yb, v) = rest.split_at_mut(y_len);
        if v_whole {
            transform_weight_group(tr, w, o * c, 0, nn, v, threads);
        }
        let mut t0 = 0;
        while t0 < total {
            let nt = band.min(total - t0);
            // Each tile's input offsets (in channel 0; −1 in the padding).
            let taps = &mut taps[..nn * nt];
            for j in 0..nt {
                let (bi, y0, x0) = tiling.place(t0 + j);
                for k in 0..n {
                    for kk in 0..n {
                        let iy = (y0 + k) as isize - s.p as isize;
                        let ix = (x0 + kk) as isize - s.p as isize;
                        let inside =
                            (0..s.h as isize).contains(&iy) && (0..s.w as isize).contains(&ix);
                        taps[(k * n + kk) * nt + j] = if inside {
                            ((bi * c * s.h + iy as usize) * s.w + ix as usize) as isize
                        } else {
                            -1
                        };
                    }
                }
            }
            let taps: &[isize] = taps;
            // 1. Input transform, a channel at a time: U [C][t²][nt].
            let u = &mut u[..c * nn * nt];
            let plane = s.h * s.w;
            let input =
                |(ci, uc): (usize, &mut [f32])| isa.input_tiles(tr, &x[ci * plane..], taps, nt, uc);
            if par {
                u.par_chunks_mut(nn * nt).enumerate().for_each(input);
            } else {
                u.chunks_mut(nn * nt).enumerate().for_each(input);
            }
            // 2. One product per tile position: M_p [O, nt] = V_p [O, C] × U_p [C, nt].
            let mm = &mut mm[..nn * o * nt];
            let u: &[f32] = u;
            for (gi, mg) in mm.chunks_mut(group * o * nt).enumerate() {
                let p0 = gi * group;
                let g = mg.len() / (o * nt);
                if !v_whole {
                    transform_weight_group(tr, w, o * c, p0, g, v, threads);
                }
                let v: &[f32] = v;
                let product = |(j, mp): (usize, &mut [f32])| {
                    let p = p0 + j;
                    let up = Mat {
                        data: &u[p * nt..],
                        rows: c,
                        cols: nt,
                        row_stride: nn * nt,
                        col_stride: 1,
                    };
                    let vp = if v_whole { p } else { j };
                    sgemm(mp, Mat::rows(&v[vp * o * c..][..o * c], o, c), up, false, 1);
                };
                if par {
                    mg.par_chunks_mut(o * nt).enumerate().for_each(product);
                } else {
                    mg.chunks_mut(o * nt).enumerate().for_each(product);
                }
            }
            // 3. Output transform, an output channel at a time: Y [O][m²][nt].
            let mm: &[f32] = mm;
            let yb = &mut yb[..o * m * m * nt];
            let output = |(oc, yo): (usize, &mut [f32])| {
                let b = bias.map_or(0.0, |b| b[oc]);
                isa.output_tiles(tr, mm, o, oc, b, nt, yo)
            };
            if par {
                yb.par_chunks_mut(m * m * nt).enumerate().for_each(output);
            } else {
                yb.chunks_mut(m * m * nt).enumerate().for_each(output);
            }
            // 4. Into the output planes, each (image, channel) plane from its own tiles.
            let yb: &[f32] = yb;
            let scatter = |(pi, plane): (usize, &mut [f32])| {
                let (bi, oc) = (pi / o, pi % o);
                let lo = (bi * tiling.per_image).max(t0);
                let hi = ((bi + 1) * tiling.per_image).min(t0 + nt);
                let yo = &yb[oc * m * m * nt..][..m * m * nt];
                for t in lo..hi {
                    let (_, y0, x0) = tiling.place(t);
                    let j = t - t0;
                    for a in 0..m.min(ho - y0) {
                        let row = &mut plane[(y0 + a) * wo..][..wo];
                        for b in 0..m.min(wo - x0) {
                            row[x0 + b] = yo[(a * m + b) * nt + j];
                        }
                    }
                }
            };
            let first_plane = (t0 / tiling.per_image) * o;
            let last_plane = (t0 + nt).div_ceil(tiling.per_image) * o;
            let planes = &mut out[first_plane * ho * wo..last_plane * ho * wo];
            if par {
                planes
                    .par_chunks_mut(ho * wo)
                    .enumerate()
                    .for_each(|(i, p)| scatter((first_plane + i, p)));
            } else {
                planes
                    .chunks_mut(ho * wo)
                    .enumerate()
                    .for_each(|(i, p)| scatter((first_plane + i, p)));
            }
            t0 += nt;
        }
    });
    Some(out)
}

/// The instruction set the transforms are compiled for, found once per call (they are plain
/// loops over the tiles of a band, which the compiler vectorises to the width it may use).
#[derive(Debug, Clone, Copy)]
enum Isa {
    Baseline,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if std::is_x86_feature_detected!("avx2") {
                return Isa::Avx2;
            }
        }
        Isa::Baseline
    }

    /// [`input_tiles`] compiled for this instruction set.
    fn input_tiles(self, tr: &Transforms, x: &[f32], taps: &[isize], nt: usize, uc: &mut [f32]) {
        match self {
            Isa::Baseline => input_tiles(tr, x, taps, nt, uc),
            // SAFETY: `detect` found the instruction set on this CPU.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { input_tiles_avx2(tr, x, taps, nt, uc) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { input_tiles_avx512(tr, x, taps, nt, uc) },
        }
    }

    /// [`output_tiles`] compiled for this instruction set.
    #[allow(clippy::too_many_arguments)]
    fn output_tiles(
        self,
        tr: &Transforms,
        mm: &[f32],
        o: usize,
        oc: usize,
        bias: f32,
        nt: usize,
        yo: &mut [f32],
    ) {
        match self {
            Isa::Baseline => output_tiles(tr, mm, o, oc, bias, nt, yo),
            // SAFETY: `detect` found the instruction set on this CPU.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { output_tiles_avx2(tr, mm, o, oc, bias, nt, yo) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { output_tiles_avx512(tr, mm, o, oc, bias, nt, yo) },
        }
    }
}

/// [`input_tiles`] with AVX2.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn input_tiles_avx2(tr: &Transforms, x: &[f32], taps: &[isize], nt: usize, uc: &mut [f32]) {
    input_tiles(tr, x, taps, nt, uc)
}

/// [`input_tiles`] with AVX-512.
///
/// # Safety
/// The CPU must have AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn input_tiles_avx512(
    tr: &Transforms,
    x: &[f32],
    taps: &[isize],
    nt: usize,
    uc: &mut [f32],
) {
    input_tiles(tr, x, taps, nt, uc)
}

/// [`output_tiles`] with AVX2.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn output_tiles_avx2(
    tr: &Transforms,
    mm: &[f32],
    o: usize,
    oc: usize,
    bias: f32,
    nt: usize,
    yo: &mut [f32],
) {
    output_tiles(tr, mm, o, oc, bias, nt, yo)
}

/// [`output_tiles`] with AVX-512.
///
/// # Safety
/// The CPU must have AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn output_tiles_avx512(
    tr: &Transforms,
    mm: &[f32],
    o: usize,
    oc: usize,
    bias: f32,
    nt: usize,
    yo: &mut [f32],
) {
    output_tiles(tr, mm, o, oc, bias, nt, yo)
}

/// `dst (+)= cf · src`, element by element.
#[inline(always)]
fn axpy(dst: &mut [f32], cf: f32, src: &[f32], first: bool) {
    if first {
        for (d, &v) in dst.iter_mut().zip(src) {
            *d = cf * v;
        }
    } else {
        for (d, &v) in dst.iter_mut().zip(src) {
            *d += cf * v;
        }
    }
}

/// `dst = Σ_k coefs[k] · srcs(k)` over the non-zero coefficients (zero when all are).
#[inline(always)]
fn combine<'a>(dst: &mut [f32], coefs: &[f32], srcs: impl Fn(usize) -> &'a [f32]) {
    let mut first = true;
    for (k, &cf) in coefs.iter().enumerate() {
        if cf != 0.0 {
            if cf == 1.0 && !first {
                for (d, &v) in dst.iter_mut().zip(srcs(k)) {
                    *d += v;
                }
            } else {
                axpy(dst, cf, srcs(k), first);
            }
            first = false;
        }
    }
    if first {
        dst.fill(0.0);
    }
}

/// `Bᵀ d B` of one channel's `nt` tiles into `uc [t²][nt]`, all tiles side by side in every
/// step: the `t²` input values of each tile gathered through `taps` (offsets in the channel's
/// plane `x`, −1 in the padding) into `d [t²][nt]`, `B` along the tiles' rows, `Bᵀ` down
/// their columns.
#[inline(always)]
fn input_tiles(tr: &Transforms, x: &[f32], taps: &[isize], nt: usize, uc: &mut [f32]) {
    let n = tr.n;
    let nn = n * n;
    with_scratch(2 * nn * nt, |buf| {
        let (d, h) = buf.split_at_mut(nn * nt);
        for (dst, tap) in d.iter_mut().zip(taps) {
            *dst = if *tap >= 0 { x[*tap as usize] } else { 0.0 };
        }
        let d: &[f32] = d;
        // Along the rows: h[k][q] = Σ_kk Bᵀ[q][kk] d[k·n + kk].
        for k in 0..n {
            for q in 0..n {
                combine(
                    &mut h[(k * n + q) * nt..][..nt],
                    &tr.bt[q * n..(q + 1) * n],
                    |kk| &d[(k * n + kk) * nt..][..nt],
                );
            }
        }
        let h: &[f32] = h;
        // Down the columns: U[i·n + q] = Σ_k Bᵀ[i][k] h[k][q].
        for i in 0..n {
            for q in 0..n {
                combine(
                    &mut uc[(i * n + q) * nt..][..nt],
                    &tr.bt[i * n..(i + 1) * n],
                    |k| &h[(k * n + q) * nt..][..nt],
                );
            }
        }
    });
}

/// `Aᵀ M A + bias` of output channel `oc`'s `nt` tiles (`M [t²][O][nt]`) into `yo [m²][nt]`,
/// all tiles side by side: `Aᵀ` down the columns, then `A` along the rows.
#[inline(always)]
fn output_tiles(
    tr: &Transforms,
    mm: &[f32],
    o: usize,
    oc: usize,
    bias: f32,
    nt: usize,
    yo: &mut [f32],
) {
    let (m, n) = (tr.m, tr.n);
    with_scratch(m * n * nt, |sbuf| {
        // Down the columns: S[a][q] = Σ_i Aᵀ[a][i] M[i·n + q].
        for a in 0..m {
            for q in 0..n {
                combine(
                    &mut sbuf[(a * n + q) * nt..][..nt],
                    &tr.at[a * n..(a + 1) * n],
                    |i| &mm[((i * n + q) * o + oc) * nt..][..nt],
                );
            }
        }
        let sbuf: &[f32] = sbuf;
        // Along the rows: Y[a][b] = Σ_q Aᵀ[b][q] S[a][q] + bias.
        for a in 0..m {
            for b in 0..m {
                let dst = &mut yo[(a * m + b) * nt..][..nt];
                combine(dst, &tr.at[b * n..(b + 1) * n], |q| {
                    &sbuf[(a * n + q) * nt..][..nt]
                });
                if bias != 0.0 {
                    dst.iter_mut().for_each(|v| *v += bias);
                }
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The direct sum, in f64.
    fn direct(x: &[f32], s: Shape, w: &[f32], o: usize, bias: Option<&[f32]>) -> Vec<f64> {
        let (ho, wo) = (s.ho(), s.wo());
        let mut y = vec![0f64; s.b * o * ho * wo];
        for bi in 0..s.b {
            for oc in 0..o {
                for oy in 0..ho {
                    for ox in 0..wo {
                        let mut acc = bias.map_or(0.0, |b| b[oc] as f64);
                        for ci in 0..s.c {
                            for ky in 0..3 {
                                for kx in 0..3 {
                                    let iy = (oy + ky) as isize - s.p as isize;
                                    let ix = (ox + kx) as isize - s.p as isize;
                                    if iy < 0 || ix < 0 || iy >= s.h as isize || ix >= s.w as isize
                                    {
                                        continue;
                                    }
                                    let xv = x
                                        [((bi * s.c + ci) * s.h + iy as usize) * s.w + ix as usize];
                                    acc +=
                                        xv as f64 * w[((oc * s.c + ci) * 3 + ky) * 3 + kx] as f64;
                                }
                            }
                        }
                        y[((bi * o + oc) * ho + oy) * wo + ox] = acc;
                    }
                }
            }
        }
        y
    }

    fn values(n: usize, seed: u64) -> Vec<f32> {
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
            })
            .collect()
    }

    /// Each tile size against the direct sum (f64), on random data in [−1, 1): the largest
    /// error relative to the largest output, at most 1e-5 for every tile. Measured over these
    /// shapes: F(2,3) 2.7e-7, F(4,3) 5.0e-6, F(6,3) 7.0e-6 (the larger tiles' coefficients, up
    /// to 32 in F(6,3)'s `Aᵀ`, cost a few bits).
    #[test]
    fn every_tile_size_matches_the_direct_sum() {
        let shapes = [
            (1, 3, 8, 8, 2, 1),
            (2, 5, 9, 13, 4, 1),
            (1, 16, 17, 23, 8, 1),
            (3, 7, 6, 5, 3, 0),
            (1, 64, 20, 40, 32, 1),
            (2, 8, 33, 37, 5, 1),
            (2, 4, 3, 3, 2, 2),
        ];
        for &m in &TILE_SIZES {
            let mut worst = 0f64;
            for (si, &(b, c, h, w, o, p)) in shapes.iter().enumerate() {
                let s = Shape { b, c, h, w, p };
                let x = values(b * c * h * w, 1 + si as u64);
                let wt = values(o * c * 9, 100 + si as u64);
                let bias = values(o, 200 + si as u64);
                let reference = direct(&x, s, &wt, o, Some(&bias));
                // Both threadings; all positions' weights at once, and a few at a time; one
                // band, and bands of 64 tiles.
                let small_bands = 64 * c * (m + 2) * (m + 2) / 8;
                for (threads, limits) in [
                    (1, (V_BUDGET, BAND_VALUES)),
                    (2, (V_BUDGET, BAND_VALUES)),
                    (2, (5 * o * c, BAND_VALUES)),
                    (1, (1, BAND_VALUES)),
                    (2, (V_BUDGET, small_bands)),
                    (1, (1, small_bands)),
                ] {
                    let ours = conv3x3_within(&x, s, m, &wt, Some(&bias), threads, limits).unwrap();
                    assert_eq!(ours.len(), reference.len());
                    let scale = reference.iter().fold(0f64, |a, v| a.max(v.abs()));
                    let err = ours
                        .iter()
                        .zip(&reference)
                        .fold(0f64, |a, (&u, &r)| a.max((u as f64 - r).abs()));
                    worst = worst.max(err / scale);
                }
            }
            eprintln!("F({m},3): largest error {worst:e} of the largest output");
            assert!(
                worst <= 1e-5,
                "F({m},3): relative error {worst:e} over 1e-5"
            );
        }
    }

    /// The construction reproduces the published F(2×2, 3×3) matrices (Lavin & Gray), up to
    /// the sign its rows carry between `G` and `Bᵀ`.
    #[test]
    fn f2_matches_the_published_matrices() {
        let t = Transforms::get(2).unwrap();
        assert_eq!(t.at, vec![1.0, 1.0, 1.0, 0.0, 0.0, 1.0, -1.0, 1.0]);
        assert_eq!(
            t.bt,
            vec![-1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0, -1.0, 0.0, 1.0]
        );
        assert_eq!(
            t.g,
            vec![-1.0, 0.0, 0.0, 0.5, 0.5, 0.5, 0.5, -0.5, 0.5, 0.0, 0.0, 1.0]
        );
        assert!(Transforms::get(3).is_none());
        let s = Shape {
            b: 1,
            c: 1,
            h: 4,
            w: 4,
            p: 1,
        };
        assert!(conv3x3(&[0.0; 16], s, 3, &[0.0; 9], None, 1).is_none());
        assert!(conv3x3(&[0.0; 16], s, 4, &[0.0; 8], None, 1).is_none());
        assert!(conv3x3(&[0.0; 15], s, 4, &[0.0; 9], None, 1).is_none());
    }
}
