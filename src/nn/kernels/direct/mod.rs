//! Direct (im2col-free) convolution kernels for narrow layers of stride 1 or 2, forward and
//! backward.
//!
//! A narrow layer (a few channels over a large image, as in the 1/16-width training presets)
//! does only `C·k²` multiply-adds per output value, so im2col (a `C·k²`-times larger copy of
//! the input, written, then read and packed by the GEMM) costs more than the arithmetic. These
//! kernels read a zero-padded copy of the input instead, in cache, and keep 4 output channels ×
//! 16 pixels of sums in registers: two 8-lane AVX2 registers ([`avx2`]), or one 16-lane
//! AVX-512 register with two output rows at a time where the CPU has AVX-512F ([`avx512`]):
//!
//! * [`forward`]: `out[o] = Σ_{c,ky,kx} w[o,c,ky,kx] · x[c, y+ky−p, x+kx−p]`;
//! * [`input_grad`]: the same kernel on the output gradient with the transposed, flipped
//!   weights (`∂x` of a stride-1 convolution is a convolution with padding `k−1−p`);
//! * [`weight_grad`]: `∂w[o,c,ky,kx] += Σ_{y,x} g[o,y,x] · x[c, y+ky−p, x+kx−p]`, 4 output
//!   channels × k shifts at a time (for a 1×1 layer, of 2 or 4 input channels at once, which
//!   share the gradient's loads);
//! * [`pointwise_backward`] (AVX-512F): the whole backward of a 1×1 layer of at most 4 × 4
//!   channels in one pass (ReLU mask, `∂b`, `∂w`, `∂x`), which such a layer over a large image
//!   needs, being bound by memory traffic.
//!
//! At stride 2 the padded copy is split by column parity (`[C][2][Hp][Wq]`), so that the 16
//! inputs of a tap for 16 neighbouring outputs are again contiguous: output `x` reads padded
//! column `2x + kx`, which is column `x + kx/2` of parity `kx mod 2`. The forward and `∂w`
//! run at stride 2; `∂x` of a stride-2 layer is not a plain convolution, and stays with the
//! caller's GEMM (`wᵀ·g`, then col2im).
//!
//! They serve only where [`applies`] says so (an x86-64 CPU with AVX2 and FMA, stride 1 or 2,
//! and `p ≤ k − 1`); elsewhere the caller keeps its im2col + GEMM path.

use crate::nn::kernels::gemm::{count_direct, direct_clock};
use crate::nn::kernels::scratch::with_scratch;

/// Output channels per register block.
const OB: usize = 4;
/// Pixels per register block (two 8-lane vectors).
const XB: usize = 16;

/// Whether the direct kernels serve a convolution with these sizes on this CPU: stride 1 or
/// 2, `k ≤ 3`, `p ≤ k − 1`, input rows of at least 16 pixels (one register block) and, at
/// stride 2, output rows of at least 16, and narrow enough (`o ≤ 16`, `c·k² ≤ 144`) that
/// im2col + GEMM lose.
pub fn applies(c: usize, o: usize, k: usize, stride: usize, p: usize, w: usize) -> bool {
    (1..=2).contains(&stride)
        && (1..=3).contains(&k)
        && p < k
        && w >= XB
        && (stride == 1 || (w + 2 * p - k) / 2 + 1 >= XB)
        && o <= 16
        && c * k * k <= 144
        && has_avx2_fma()
}

#[cfg(target_arch = "x86_64")]
fn has_avx2_fma() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

#[cfg(not(target_arch = "x86_64"))]
fn has_avx2_fma() -> bool {
    false
}

/// Whether the AVX-512 register loops serve instead of the AVX2 ones: a CPU with AVX-512F
/// (unit tests can switch them off on their own thread, to check both).
#[cfg(target_arch = "x86_64")]
fn has_avx512() -> bool {
    #[cfg(test)]
    if tests::AVX2_ONLY.with(|c| c.get()) {
        return false;
    }
    std::is_x86_feature_detected!("avx512f")
}

#[cfg(not(target_arch = "x86_64"))]
fn has_avx512() -> bool {
    false
}

/// Sizes of one image's convolution.
#[derive(Debug, Clone, Copy)]
pub struct Shape {
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub o: usize,
    pub k: usize,
    pub p: usize,
    /// Stride, 1 or 2.
    pub s: usize,
}

impl Shape {
    pub fn ho(&self) -> usize {
        (self.h + 2 * self.p - self.k) / self.s + 1
    }

    pub fn wo(&self) -> usize {
        (self.w + 2 * self.p - self.k) / self.s + 1
    }

    /// Multiply-adds of the convolution (and of each of its two gradients).
    fn macs(&self) -> usize {
        self.o * self.c * self.k * self.k * self.ho() * self.wo()
    }

    /// Whether the input itself has the padded copy's layout (a 1×1 unpadded layer on rows of
    /// whole register blocks), so that no copy is needed.
    fn reads_in_place(&self) -> bool {
        self.s == 1 && self.k == 1 && self.p == 0 && self.w.is_multiple_of(XB)
    }

    /// Output width rounded up to whole register blocks.
    fn wo_blocks(&self) -> usize {
        self.wo().div_ceil(XB) * XB
    }

    /// Rows and row length of each column-parity plane of the zero-padded input copy (one
    /// plane at stride 1): every read of every block in bounds.
    fn padded(&self) -> (usize, usize) {
        (
            self.h + 2 * self.p,
            self.wo_blocks() + (self.k - 1) / self.s,
        )
    }

    /// Values of the padded copy: `C · stride` planes.
    fn padded_len(&self) -> usize {
        let (hp, wp) = self.padded();
        self.c * self.s * hp * wp
    }

    /// The same convolution's input gradient, as a convolution of the output gradient
    /// (stride 1 only).
    fn transposed(&self) -> Shape {
        assert_eq!(self.s, 1, "direct conv: ∂x by convolution needs stride 1");
        Shape {
            c: self.o,
            h: self.ho(),
            w: self.wo(),
            o: self.c,
            k: self.k,
            p: self.k - 1 - self.p,
            s: 1,
        }
    }
}

/// The input as the kernels read it: `x` itself where it already has the padded layout
/// ([`Shape::reads_in_place`]), else its padded copy in `buf` (at least
/// [`padded_input_len`] values).
fn padded_input<'a>(s: &Shape, x: &'a [f32], buf: &'a mut [f32]) -> &'a [f32] {
    if s.reads_in_place() {
        x
    } else {
        pad_into(s, x, buf);
        buf
    }
}

/// Values of the input as the kernels read it ([`padded_input`]): none when the input is read
/// in place.
pub fn padded_input_len(s: &Shape) -> usize {
    if s.reads_in_place() {
        0
    } else {
        s.padded_len()
    }
}

/// Copies `x [C, H, W]` into `dst [C, Hp, Wp]` at offset `(p, p)`, zeros elsewhere; at
/// stride 2 into `dst [C, 2, Hp, Wq]`, padded column `j` at `[c, j mod 2, ·, j / 2]`. Every
/// value of `dst[..padded_len]` is written.
fn pad_into(s: &Shape, x: &[f32], dst: &mut [f32]) {
    let (hp, wp) = s.padded();
    if s.s == 2 {
        for (plane, out) in dst[..s.padded_len()].chunks_mut(hp * wp).enumerate() {
            let (ci, parity) = (plane / 2, plane % 2);
            // Padded column j of this parity is input column 2j + parity − p: inside the
            // input for j in lo..hi.
            let lo = (s.p.saturating_sub(parity).div_ceil(2)).min(wp);
            let hi = ((s.w + s.p + 1 - parity) / 2).clamp(lo, wp);
            let first = 2 * lo + parity - s.p;
            for (r, row) in out.chunks_mut(wp).enumerate() {
                if r < s.p || r - s.p >= s.h {
                    row.fill(0.0);
                    continue;
                }
                let src = &x[(ci * s.h + r - s.p) * s.w..][..s.w];
                row[..lo].fill(0.0);
                // Every other input value from `first` (pairs, for a loop that vectorizes),
                // and the last one when it has no partner.
                let inside = &mut row[lo..hi];
                let pairs = src[first..].chunks_exact(2);
                let n = pairs.len();
                for (d, pair) in inside.iter_mut().zip(pairs) {
                    *d = pair[0];
                }
                if let Some(d) = inside.get_mut(n) {
                    *d = src[first + 2 * n];
                }
                row[hi..].fill(0.0);
            }
        }
        return;
    }
    for (ci, plane) in dst[..s.c * hp * wp].chunks_mut(hp * wp).enumerate() {
        let (top, rest) = plane.split_at_mut(s.p * wp);
        top.fill(0.0);
        let (mid, bottom) = rest.split_at_mut(s.h * wp);
        bottom.fill(0.0);
        for (y, row) in mid.chunks_mut(wp).enumerate() {
            row[..s.p].fill(0.0);
            row[s.p..s.p + s.w].copy_from_slice(&x[(ci * s.h + y) * s.w..][..s.w]);
            row[s.p + s.w..].fill(0.0);
        }
    }
}

/// `w [O, C, k, k]` regrouped as blocks of `OB` output channels: `[O/OB↑][C][k][k][OB]`
/// (zeros for the missing channels of the last block).
fn pack_weights(s: &Shape, w: &[f32]) -> Vec<f32> {
    let (kk, blocks) = (s.k * s.k, s.o.div_ceil(OB));
    let mut out = vec![0f32; blocks * s.c * kk * OB];
    for o in 0..s.o {
        for ci in 0..s.c {
            for t in 0..kk {
                out[((o / OB * s.c + ci) * kk + t) * OB + o % OB] = w[(o * s.c + ci) * kk + t];
            }
        }
    }
    out
}

/// A layer's weights regrouped for the register loop ([`pack`], [`pack_for_input_grad`]):
/// made once per layer call and used for every image of the batch.
pub struct Packed {
    values: Vec<f32>,
    /// `(o, c, k)` of the convolution these weights serve.
    dims: (usize, usize, usize),
}

/// `w [O, C, k, k]` packed for [`forward`] of a convolution of shape `s`.
pub fn pack(s: &Shape, w: &[f32]) -> Packed {
    assert!(
        w.len() >= s.o * s.c * s.k * s.k,
        "direct conv: weights too short"
    );
    Packed {
        values: pack_weights(s, w),
        dims: (s.o, s.c, s.k),
    }
}

/// `w [O, C, k, k]` as `wᵗ [C, O, k, k]`, each kernel flipped (`wᵗ[c, o, ky, kx] =
/// w[o, c, k−1−ky, k−1−kx]`) when `flip`.
fn transposed_weights(s: &Shape, w: &[f32], flip: bool) -> Vec<f32> {
    let kk = s.k * s.k;
    assert!(w.len() >= s.o * s.c * kk, "direct conv: weights too short");
    let mut wt = vec![0f32; s.o * s.c * kk];
    for o in 0..s.o {
        for ci in 0..s.c {
            for tap in 0..kk {
                let to = if flip { kk - 1 - tap } else { tap };
                wt[(ci * s.o + o) * kk + to] = w[(o * s.c + ci) * kk + tap];
            }
        }
    }
    wt
}

/// `w [O, C, k, k]` packed for [`input_grad`] of a convolution of shape `s`: transposed and
/// flipped, `wᵗ[c, o, ky, kx] = w[o, c, k−1−ky, k−1−kx]`, for the transposed convolution.
pub fn pack_for_input_grad(s: &Shape, w: &[f32]) -> Packed {
    pack(&s.transposed(), &transposed_weights(s, w, true))
}

/// What the forward adds to each sum before storing it: `relu?(sum + bias[o])` or
/// `relu?(sum + residual[o, y, x])`, in that order (the same arithmetic as a separate pass).
#[derive(Debug, Clone, Copy)]
pub enum Epilogue<'a> {
    /// The sums as they are.
    None,
    /// `bias [O]`.
    Bias(&'a [f32], bool),
    /// `residual [O, Ho, Wo]`.
    Residual(&'a [f32], bool),
}

/// `out [O, Ho, Wo] = epilogue(conv(x [C, H, W], w))`, stride `s.s`, padding `p` (every value
/// of `out` written), with `w` from [`pack`] for this shape. Only where [`applies`].
pub fn forward(s: &Shape, x: &[f32], w: &Packed, epilogue: Epilogue, out: &mut [f32]) {
    check_input(s, x);
    with_scratch(padded_input_len(s), |buf| {
        forward_padded(s, padded_input(s, x, buf), w, epilogue, out)
    });
}

/// As [`forward`], keeping the padded input in `kept` ([`padded_input_len`] values; nothing
/// is written when the input is read in place), for [`weight_grad_kept`].
pub fn forward_keeping(
    s: &Shape,
    x: &[f32],
    w: &Packed,
    epilogue: Epilogue,
    out: &mut [f32],
    kept: &mut [f32],
) {
    check_input(s, x);
    assert_eq!(
        kept.len(),
        padded_input_len(s),
        "direct conv: kept input size"
    );
    forward_padded(s, padded_input(s, x, kept), w, epilogue, out);
}

fn check_input(s: &Shape, x: &[f32]) {
    assert!(
        has_avx2_fma() && s.p < s.k && x.len() >= s.c * s.h * s.w,
        "direct conv: unsupported call"
    );
}

/// [`forward`] on the input as the kernels read it ([`padded_input`]).
fn forward_padded(s: &Shape, xp: &[f32], w: &Packed, epilogue: Epilogue, out: &mut [f32]) {
    let n_out = s.o * s.ho() * s.wo();
    assert!(w.dims == (s.o, s.c, s.k) && out.len() >= n_out);
    match epilogue {
        Epilogue::None => {}
        Epilogue::Bias(b, _) => assert!(b.len() >= s.o, "direct conv: bias too short"),
        Epilogue::Residual(r, _) => assert!(r.len() >= n_out, "direct conv: residual too short"),
    }
    let t0 = direct_clock();
    #[cfg(target_arch = "x86_64")]
    {
        let wide = has_avx512();
        for b in 0..s.o.div_ceil(OB) {
            let block = forward_loop(s.s, (s.o - b * OB).min(OB), wide, s.k);
            // SAFETY: AVX2 and FMA are present (asserted by the callers), AVX-512F where
            // `has_avx512` says so; every read and write is in bounds by the padded sizes and
            // the lengths asserted above (see `avx2::block`).
            unsafe { block(s, xp, &w.values, b, epilogue, out) }
        }
    }
    count_direct(t0, s.macs());
}

/// `gx [C, H, W] = ∂/∂x` of [`forward`] for the output gradient `g [O, Ho, Wo]` (every value
/// of `gx` written), with `w` from [`pack_for_input_grad`] for this shape.
pub fn input_grad(s: &Shape, g: &[f32], w: &Packed, gx: &mut [f32]) {
    forward(&s.transposed(), g, w, Epilogue::None, gx);
}

/// `gw [O, C, k, k] += ∂/∂w` of [`forward`] for the input `x [C, H, W]` and the output
/// gradient `g [O, Ho, Wo]`.
pub fn weight_grad(s: &Shape, x: &[f32], g: &[f32], gw: &mut [f32]) {
    check_input(s, x);
    let nx = padded_input_len(s);
    with_scratch(nx + gradient_copy_len(s), |buf| {
        let (xbuf, gbuf) = buf.split_at_mut(nx);
        weight_grad_padded(s, padded_input(s, x, xbuf), g, gw, gbuf)
    });
}

/// [`weight_grad`] with the padded input [`forward_keeping`] kept in `kept` for the same
/// input `x`.
pub fn weight_grad_kept(s: &Shape, x: &[f32], kept: &[f32], g: &[f32], gw: &mut [f32]) {
    check_input(s, x);
    assert_eq!(
        kept.len(),
        padded_input_len(s),
        "direct conv: kept input size"
    );
    let xp = if s.reads_in_place() { x } else { kept };
    with_scratch(gradient_copy_len(s), |gbuf| {
        weight_grad_padded(s, xp, g, gw, gbuf)
    });
}

/// Whether [`input_grad_stride2`] serves a convolution: 3×3, stride 2, padding 1, on a CPU
/// with AVX-512F (elsewhere `∂x` of a stride-2 layer stays with the caller's GEMM).
pub fn input_grad_stride2_applies(s: &Shape) -> bool {
    s.s == 2 && s.k == 3 && s.p == 1 && has_avx2_fma() && has_avx512()
}

/// `w [O, C, 3, 3]` regrouped for [`input_grad_stride2`] as blocks of `OB` input channels:
/// `[C/OB↑][O][3][3][OB]` (zeros for the missing channels of the last block), i.e. the
/// forward's packing of the transposed (unflipped) weights.
pub fn pack_for_input_grad_stride2(s: &Shape, w: &[f32]) -> Packed {
    let swapped = Shape {
        c: s.o,
        o: s.c,
        ..*s
    };
    Packed {
        values: pack_weights(&swapped, &transposed_weights(s, w, false)),
        dims: (s.o, s.c, s.k),
    }
}

/// `gx [C, H, W] = ∂/∂x` of [`forward`] at stride 2 (3×3, padding 1) for the output gradient
/// `g [O, Ho, Wo]` (every value of `gx` written), with `w` from
/// [`pack_for_input_grad_stride2`]: each input pixel gathers the 1, 2 or 4 taps of its row
/// and column parity, so no product of a zero is computed. Only where
/// [`input_grad_stride2_applies`].
pub fn input_grad_stride2(s: &Shape, g: &[f32], w: &Packed, gx: &mut [f32]) {
    let (ho, wo) = (s.ho(), s.wo());
    assert!(
        input_grad_stride2_applies(s)
            && w.dims == (s.o, s.c, 3)
            && g.len() >= s.o * ho * wo
            && gx.len() >= s.c * s.h * s.w,
        "direct conv: stride-2 ∂x sizes"
    );
    // The gradient's rows with a zero row below and zeros past Wo, for reads of 17 columns.
    let (rows, wr) = (ho + 1, s.w.div_ceil(2).div_ceil(XB) * XB + 1);
    let t0 = direct_clock();
    with_scratch(s.o * rows * wr, |gp| {
        for (r, row) in gp.chunks_exact_mut(wr).enumerate() {
            let (o, y) = (r / rows, r % rows);
            if y < ho {
                row[..wo].copy_from_slice(&g[(o * ho + y) * wo..][..wo]);
                row[wo..].fill(0.0);
            } else {
                row.fill(0.0);
            }
        }
        #[cfg(target_arch = "x86_64")]
        for b in 0..s.c.div_ceil(OB) {
            let run = match (s.c - b * OB).min(OB) {
                1 => avx512::input_grad_stride2::<1>,
                2 => avx512::input_grad_stride2::<2>,
                3 => avx512::input_grad_stride2::<3>,
                _ => avx512::input_grad_stride2::<OB>,
            };
            // SAFETY: AVX-512F is present (asserted above); the reads stay inside `gp`'s
            // rows (`Wr > ⌈W/2⌉↑16`) and the stores inside `gx`'s rows (masked at `W`).
            unsafe { run(s, gp, (rows, wr), &w.values, b, gx) };
        }
    });
    count_direct(t0, s.macs());
}

/// Whether [`pointwise_backward`] serves a convolution: 1×1, stride 1, unpadded, at most 4
/// input and 4 output channels, on a CPU with AVX-512F.
pub fn pointwise_applies(c: usize, o: usize, k: usize, stride: usize, p: usize) -> bool {
    k == 1
        && stride == 1
        && p == 0
        && (1..=MAX_POINTWISE).contains(&c)
        && (1..=MAX_POINTWISE).contains(&o)
        && has_avx2_fma()
        && has_avx512()
}

/// Most input and output channels of the one-pass 1×1 backward.
const MAX_POINTWISE: usize = 4;

/// One image of a 1×1 layer's backward ([`pointwise_backward`]): its input, weights and
/// upstream gradient, and where the gradients go.
pub struct PointwiseImage<'a> {
    /// Pixels of each plane.
    pub n: usize,
    /// The input `[C, n]`.
    pub x: &'a [f32],
    /// The weights `[O, C]`.
    pub w: &'a [f32],
    /// The gradient of the output `[O, n]`.
    pub g: &'a [f32],
    /// The output of the layer's ReLU `[O, n]`, where it has one: the gradient passes only
    /// where it is positive.
    pub relu_out: Option<&'a [f32]>,
    /// `∂x [C, n]` (every value written), where wanted.
    pub gx: Option<&'a mut [f32]>,
    /// The masked gradient `[O, n]` (every value written), where wanted (a residual's).
    pub masked: Option<&'a mut [f32]>,
    /// `∂w [O, C]`, added to.
    pub gw: &'a mut [f32],
    /// `∂b [O]`, added to; empty where no bias gradient is wanted.
    pub gb: &'a mut [f32],
}

/// The backward of a narrow 1×1 layer for one image in one pass over its pixels: the ReLU's
/// mask, `∂b`, `∂w` and `∂x` together (as separate passes, mask, `∂w` and `∂x` read and write
/// `5·O + 2·C` planes, which is what a layer of a few channels over a large image costs; here
/// `2·O + 2·C`). Only where [`pointwise_applies`].
pub fn pointwise_backward(c: usize, o: usize, mut p: PointwiseImage) {
    let n = p.n;
    assert!(
        pointwise_applies(c, o, 1, 1, 0)
            && p.x.len() == c * n
            && p.w.len() >= o * c
            && p.g.len() == o * n
            && p.relu_out.is_none_or(|y| y.len() == o * n)
            && p.gx.as_ref().is_none_or(|v| v.len() == c * n)
            && p.masked.as_ref().is_none_or(|v| v.len() == o * n)
            && p.gw.len() >= o * c
            && (p.gb.is_empty() || p.gb.len() >= o),
        "direct conv: pointwise backward sizes"
    );
    let t0 = direct_clock();
    #[cfg(target_arch = "x86_64")]
    {
        type Run = unsafe fn(&mut PointwiseImage);
        fn by_flags<const C: usize, const O: usize>(flags: (bool, bool, bool)) -> Run {
            match flags {
                (false, false, false) => avx512::pointwise_backward::<C, O, false, false, false>,
                (false, false, true) => avx512::pointwise_backward::<C, O, false, false, true>,
                (false, true, false) => avx512::pointwise_backward::<C, O, false, true, false>,
                (false, true, true) => avx512::pointwise_backward::<C, O, false, true, true>,
                (true, false, false) => avx512::pointwise_backward::<C, O, true, false, false>,
                (true, false, true) => avx512::pointwise_backward::<C, O, true, false, true>,
                (true, true, false) => avx512::pointwise_backward::<C, O, true, true, false>,
                (true, true, true) => avx512::pointwise_backward::<C, O, true, true, true>,
            }
        }
        fn by_o<const C: usize>(o: usize, flags: (bool, bool, bool)) -> Run {
            match o {
                1 => by_flags::<C, 1>(flags),
                2 => by_flags::<C, 2>(flags),
                3 => by_flags::<C, 3>(flags),
                _ => by_flags::<C, 4>(flags),
            }
        }
        let flags = (p.relu_out.is_some(), p.gx.is_some(), p.masked.is_some());
        let run = match c {
            1 => by_o::<1>(o, flags),
            2 => by_o::<2>(o, flags),
            3 => by_o::<3>(o, flags),
            _ => by_o::<4>(o, flags),
        };
        unsafe { run(&mut p) };
    }
    count_direct(t0, 2 * o * c * n);
}

/// Values of the output gradient's copy [`weight_grad_padded`] needs: rows padded with zeros
/// to whole register blocks (none when they are whole already). A block of fewer than 4
/// channels reads only its live ones.
fn gradient_copy_len(s: &Shape) -> usize {
    if s.wo().is_multiple_of(XB) {
        0
    } else {
        s.o * s.ho() * s.wo_blocks()
    }
}

/// [`weight_grad`] on the input as the kernels read it ([`padded_input`]), with `gbuf`
/// ([`gradient_copy_len`] values) for the gradient's copy.
fn weight_grad_padded(s: &Shape, xp: &[f32], g: &[f32], gw: &mut [f32], gbuf: &mut [f32]) {
    let (ho, wo, wb) = (s.ho(), s.wo(), s.wo_blocks());
    assert!(g.len() >= s.o * ho * wo && gw.len() >= s.o * s.c * s.k * s.k);
    let t0 = direct_clock();
    let blocks = s.o.div_ceil(OB);
    #[cfg(target_arch = "x86_64")]
    let wide = has_avx512();
    {
        let gp: &[f32] = if gbuf.is_empty() {
            g
        } else {
            // Row r is output channel r / Ho, row r % Ho: the gradient's values, then zeros.
            for (r, row) in gbuf.chunks_exact_mut(wb).enumerate() {
                row[..wo].copy_from_slice(&g[r * wo..][..wo]);
                row[wo..].fill(0.0);
            }
            gbuf
        };
        for b in 0..blocks {
            let live = (s.o - b * OB).min(OB);
            // Groups of input channels, then one at a time for the rest.
            #[cfg(target_arch = "x86_64")]
            let group = channel_group(s.k, wide);
            #[cfg(not(target_arch = "x86_64"))]
            let group = 1;
            #[cfg(target_arch = "x86_64")]
            let (grouped, single) = (
                weight_sums_loop(s, live, wide, group),
                weight_sums_loop(s, live, wide, 1),
            );
            let mut ci = 0;
            while ci < s.c {
                let n = if ci + group <= s.c { group } else { 1 };
                for ky in 0..s.k {
                    let mut sums: ChannelSums = [[[0f32; 3]; OB]; MAX_GROUP];
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: AVX2 and FMA are present (asserted by the callers), AVX-512F
                    // where `has_avx512` says so; reads stay inside the padded copies (see
                    // `avx2::weight_sums_k`), and `ci + n ≤ C`.
                    unsafe {
                        let sums_of = if n == group { grouped } else { single };
                        sums_of(s, xp, gp, b, ci, ky, &mut sums)
                    };
                    for (c, sums) in sums.iter().enumerate().take(n) {
                        for (j, row) in sums.iter().enumerate().take(live) {
                            let o = b * OB + j;
                            for (kx, v) in row.iter().enumerate().take(s.k) {
                                gw[((o * s.c + ci + c) * s.k + ky) * s.k + kx] += v;
                            }
                        }
                    }
                }
                ci += n;
            }
        }
    }
    count_direct(t0, s.macs());
}

/// One block's forward: [`avx2::block`] or [`avx512::block`] for one stride and number of
/// live channels.
#[cfg(target_arch = "x86_64")]
type ForwardBlock = unsafe fn(&Shape, &[f32], &[f32], usize, Epilogue, &mut [f32]);

/// The forward register loop at stride `stride` for a block of `live` output channels (only
/// those are computed), from the AVX-512 set when `wide` (there for kernels `k` wide, a
/// constant of the loop).
#[cfg(target_arch = "x86_64")]
fn forward_loop(stride: usize, live: usize, wide: bool, k: usize) -> ForwardBlock {
    fn by_k<const S: usize, const L: usize>(k: usize) -> ForwardBlock {
        match k {
            1 => avx512::block::<S, L, 1>,
            2 => avx512::block::<S, L, 2>,
            _ => avx512::block::<S, L, 3>,
        }
    }
    fn by_live<const S: usize>(live: usize, wide: bool, k: usize) -> ForwardBlock {
        match (live, wide) {
            (1, false) => avx2::block::<S, 1>,
            (2, false) => avx2::block::<S, 2>,
            (3, false) => avx2::block::<S, 3>,
            (_, false) => avx2::block::<S, OB>,
            (1, true) => by_k::<S, 1>(k),
            (2, true) => by_k::<S, 2>(k),
            (3, true) => by_k::<S, 3>(k),
            (_, true) => by_k::<S, OB>(k),
        }
    }
    if stride == 1 {
        by_live::<1>(live, wide, k)
    } else {
        by_live::<2>(live, wide, k)
    }
}

/// One block's `∂w` sums: [`avx2::weight_sums_k`] or [`avx512::weight_sums_k`] for one
/// kernel size, stride and number of live channels.
#[cfg(target_arch = "x86_64")]
type WeightSums = unsafe fn(&Shape, &[f32], &[f32], usize, usize, usize, &mut ChannelSums);

/// Most input channels one `∂w` loop serves at once (sharing its gradient loads).
const MAX_GROUP: usize = 4;

/// One `∂w` loop's sums: `[input channel of the group][output channel of the block][kx]`.
type ChannelSums = [[[f32; 3]; OB]; MAX_GROUP];

/// Input channels per `∂w` loop for kernels `k` wide: for a 1×1 layer as many as keep the
/// `G·L` sums and the `L` gradient vectors in registers (32 with AVX-512, 16 with AVX2). A
/// wider kernel has `K` sums per channel already, and grouping its channels measured slower.
fn channel_group(k: usize, wide: bool) -> usize {
    match (k, wide) {
        (1, true) => 4,
        (1, false) => 2,
        _ => 1,
    }
}

/// The `∂w` register loop for kernels `s.k` wide at stride `s.s` and a block of `live`
/// output channels (a layer of 1–3 channels, or the last block of one that is not a multiple
/// of 4, reads only those), from the AVX-512 set when `wide`.
#[cfg(target_arch = "x86_64")]
fn weight_sums_loop(s: &Shape, live: usize, wide: bool, group: usize) -> WeightSums {
    fn by_group<const K: usize, const S: usize, const L: usize>(
        wide: bool,
        group: usize,
    ) -> WeightSums {
        match (wide, group) {
            (false, 1) => avx2::weight_sums_k::<K, S, L, 1>,
            (false, _) => avx2::weight_sums_k::<K, S, L, 2>,
            (true, 1) => avx512::weight_sums_k::<K, S, L, 1>,
            (true, _) => avx512::weight_sums_k::<K, S, L, 4>,
        }
    }
    fn by_live<const K: usize, const S: usize>(
        live: usize,
        wide: bool,
        group: usize,
    ) -> WeightSums {
        match live {
            1 => by_group::<K, S, 1>(wide, group),
            2 => by_group::<K, S, 2>(wide, group),
            3 => by_group::<K, S, 3>(wide, group),
            _ => by_group::<K, S, OB>(wide, group),
        }
    }
    match (s.k, s.s) {
        (1, 1) => by_live::<1, 1>(live, wide, group),
        (2, 1) => by_live::<2, 1>(live, wide, group),
        (_, 1) => by_live::<3, 1>(live, wide, group),
        (1, _) => by_live::<1, 2>(live, wide, group),
        (2, _) => by_live::<2, 2>(live, wide, group),
        _ => by_live::<3, 2>(live, wide, group),
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;

#[cfg(test)]
mod tests {
    use super::*;

    thread_local! {
        /// On this thread, the AVX2 loops serve even on a CPU with AVX-512F.
        pub(super) static AVX2_ONLY: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    }

    /// Runs `f` once per register-loop set this CPU has: AVX2, then AVX-512 where present.
    fn with_each_kernel_set(f: impl Fn(&str)) {
        AVX2_ONLY.with(|c| c.set(true));
        f("avx2");
        AVX2_ONLY.with(|c| c.set(false));
        if has_avx512() {
            f("avx512");
        } else {
            eprintln!("no AVX-512F here: only the AVX2 loops were checked");
        }
    }

    fn values(n: usize, seed: u64) -> Vec<f32> {
        (0..n as u64)
            .map(|i| crate::checkpoint::formula_value("t", &[7, 7], seed * 1_000_003 + i))
            .collect()
    }

    /// The plain sum `Σ w · x` of the convolution (float64).
    fn reference(s: &Shape, x: &[f32], w: &[f32]) -> Vec<f64> {
        let (ho, wo) = (s.ho(), s.wo());
        let mut out = vec![0f64; s.o * ho * wo];
        for o in 0..s.o {
            for y in 0..ho {
                for xo in 0..wo {
                    let mut acc = 0f64;
                    for ci in 0..s.c {
                        for ky in 0..s.k {
                            for kx in 0..s.k {
                                let (iy, ix) = (y * s.s + ky, xo * s.s + kx);
                                if iy < s.p || ix < s.p || iy - s.p >= s.h || ix - s.p >= s.w {
                                    continue;
                                }
                                acc += w[((o * s.c + ci) * s.k + ky) * s.k + kx] as f64
                                    * x[(ci * s.h + iy - s.p) * s.w + ix - s.p] as f64;
                            }
                        }
                    }
                    out[(o * ho + y) * wo + xo] = acc;
                }
            }
        }
        out
    }

    fn max_rel(a: &[f32], b: &[f64]) -> f64 {
        let scale = b.iter().fold(0f64, |m, v| m.max(v.abs())).max(1e-30);
        a.iter()
            .zip(b)
            .fold(0f64, |m, (&x, &y)| m.max((x as f64 - y).abs()))
            / scale
    }

    const SHAPES: &[(usize, usize, usize, usize, usize, usize, usize)] = &[
        // (c, h, w, o, k, p, stride)
        (3, 9, 7, 4, 3, 1, 1),
        (5, 6, 21, 6, 3, 1, 1),
        (1, 1, 1, 1, 3, 1, 1),
        (4, 5, 17, 9, 1, 0, 1),
        (2, 7, 33, 3, 3, 2, 1),
        (3, 8, 5, 2, 3, 0, 1),
        (16, 4, 40, 16, 3, 1, 1),
        // Read in place: 1×1 on rows of 16 or 32, gradient rows whole blocks, o a multiple of 4.
        (3, 5, 16, 4, 1, 0, 1),
        (2, 3, 32, 8, 1, 0, 1),
        (5, 4, 14, 4, 3, 1, 1),
        // Whole-block gradient rows (no copy) with a block of 1 or 3 live channels.
        (2, 4, 32, 3, 3, 1, 1),
        (1, 6, 16, 1, 1, 0, 1),
        // 1×1 ∂w over groups of input channels and the rest one at a time.
        (7, 3, 20, 6, 1, 0, 1),
        (5, 6, 36, 3, 1, 0, 2),
        // Stride 2: odd and even sizes, output rows of one block and a part.
        (3, 9, 40, 4, 3, 1, 2),
        (8, 12, 37, 8, 3, 1, 2),
        (2, 7, 34, 5, 1, 0, 2),
        (16, 5, 33, 16, 3, 1, 2),
        (4, 6, 35, 3, 2, 1, 2),
        (3, 4, 64, 4, 3, 2, 2),
    ];

    #[test]
    fn forward_and_gradients_equal_the_plain_sums() {
        if !has_avx2_fma() {
            eprintln!("no AVX2/FMA here: the direct kernels are not used");
            return;
        }
        with_each_kernel_set(plain_sums_case);
    }

    fn plain_sums_case(set: &str) {
        for &(c, h, w, o, k, p, stride) in SHAPES {
            let s = Shape {
                c,
                h,
                w,
                o,
                k,
                p,
                s: stride,
            };
            let case = format!("{set} {s:?}");
            let (x, wt) = (values(c * h * w, 1), values(o * c * k * k, 2));
            let mut out = vec![f32::NAN; o * s.ho() * s.wo()];
            forward(&s, &x, &pack(&s, &wt), Epilogue::None, &mut out);
            let d = max_rel(&out, &reference(&s, &x, &wt));
            assert!(d < 1e-5, "{case}: forward {d}");
            // Loss Σ g · out: ∂x and ∂w by the plain sums.
            let g = values(out.len(), 3);
            let (mut gx_ref, mut gw_ref) = (vec![0f64; x.len()], vec![0f64; wt.len()]);
            let (ho, wo) = (s.ho(), s.wo());
            for oc in 0..o {
                for y in 0..ho {
                    for xo in 0..wo {
                        let gv = g[(oc * ho + y) * wo + xo] as f64;
                        for ci in 0..c {
                            for ky in 0..k {
                                for kx in 0..k {
                                    let (iy, ix) = (y * stride + ky, xo * stride + kx);
                                    if iy < p || ix < p || iy - p >= h || ix - p >= w {
                                        continue;
                                    }
                                    let xi = (ci * h + iy - p) * w + ix - p;
                                    let wi = ((oc * c + ci) * k + ky) * k + kx;
                                    gx_ref[xi] += gv * wt[wi] as f64;
                                    gw_ref[wi] += gv * x[xi] as f64;
                                }
                            }
                        }
                    }
                }
            }
            if stride == 1 {
                let mut gx = vec![f32::NAN; x.len()];
                input_grad(&s, &g, &pack_for_input_grad(&s, &wt), &mut gx);
                let d = max_rel(&gx, &gx_ref);
                assert!(d < 1e-5, "{case}: ∂x {d}");
            } else if input_grad_stride2_applies(&s) {
                let mut gx = vec![f32::NAN; x.len()];
                input_grad_stride2(&s, &g, &pack_for_input_grad_stride2(&s, &wt), &mut gx);
                let d = max_rel(&gx, &gx_ref);
                assert!(d < 1e-5, "{case}: stride-2 ∂x {d}");
            }
            // weight_grad accumulates: start from 1 everywhere.
            let mut gw = vec![1f32; wt.len()];
            weight_grad(&s, &x, &g, &mut gw);
            let gw_ref: Vec<f64> = gw_ref.iter().map(|v| v + 1.0).collect();
            let d = max_rel(&gw, &gw_ref);
            assert!(d < 1e-5, "{case}: ∂w {d}");
        }
    }

    /// The bias, residual and ReLU applied in the store equal the same arithmetic as a pass
    /// over the stored sums, bit for bit.
    #[test]
    fn epilogues_equal_a_separate_pass() {
        if !has_avx2_fma() {
            return;
        }
        with_each_kernel_set(epilogue_case);
    }

    fn epilogue_case(set: &str) {
        let mut negative = false;
        for &(c, h, w, o, k, p, stride) in SHAPES {
            let s = Shape {
                c,
                h,
                w,
                o,
                k,
                p,
                s: stride,
            };
            let (x, wt) = (values(c * h * w, 1), values(o * c * k * k, 2));
            let n = s.ho() * s.wo();
            let packed = pack(&s, &wt);
            let mut sums = vec![f32::NAN; o * n];
            forward(&s, &x, &packed, Epilogue::None, &mut sums);
            let (bias, residual) = (values(o, 4), values(o * n, 5));
            for relu in [false, true] {
                let act = |v: f32| if relu { v.max(0.0) } else { v };
                let mut got = vec![f32::NAN; o * n];
                forward(&s, &x, &packed, Epilogue::Bias(&bias, relu), &mut got);
                let want: Vec<f32> = (0..o * n).map(|i| act(sums[i] + bias[i / n])).collect();
                assert_eq!(got, want, "{set} {s:?} bias relu={relu}");
                forward(
                    &s,
                    &x,
                    &packed,
                    Epilogue::Residual(&residual, relu),
                    &mut got,
                );
                let want: Vec<f32> = (0..o * n).map(|i| act(sums[i] + residual[i])).collect();
                assert_eq!(got, want, "{set} {s:?} residual relu={relu}");
            }
            negative |= sums.iter().any(|v| *v < 0.0);
        }
        assert!(negative, "no negative sum: the ReLU was not tested");
    }

    /// The AVX-512 forward and ∂x add each output's terms in the AVX2 loop's order: the same
    /// bits. Their ∂w agrees within rounding.
    #[test]
    fn both_kernel_sets_give_the_same_forward_bits() {
        if !has_avx2_fma() || !has_avx512() {
            eprintln!("no AVX-512F here: one kernel set only");
            return;
        }
        for &(c, h, w, o, k, p, stride) in SHAPES {
            let s = Shape {
                c,
                h,
                w,
                o,
                k,
                p,
                s: stride,
            };
            let (x, wt) = (values(c * h * w, 1), values(o * c * k * k, 2));
            let g = values(o * s.ho() * s.wo(), 3);
            let run = |avx2_only: bool| {
                AVX2_ONLY.with(|c| c.set(avx2_only));
                let mut out = vec![f32::NAN; o * s.ho() * s.wo()];
                let res = values(out.len(), 5);
                forward(
                    &s,
                    &x,
                    &pack(&s, &wt),
                    Epilogue::Residual(&res, true),
                    &mut out,
                );
                let mut gx = vec![f32::NAN; x.len()];
                if stride == 1 {
                    input_grad(&s, &g, &pack_for_input_grad(&s, &wt), &mut gx);
                }
                let mut gw = vec![0f32; wt.len()];
                weight_grad(&s, &x, &g, &mut gw);
                AVX2_ONLY.with(|c| c.set(false));
                (out, gx, gw)
            };
            let (a, b) = (run(true), run(false));
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a.0), bits(&b.0), "{s:?} forward");
            assert_eq!(bits(&a.1), bits(&b.1), "{s:?} ∂x");
            let scale = a.2.iter().fold(1e-30f32, |m, v| m.max(v.abs()));
            for (u, v) in a.2.iter().zip(&b.2) {
                assert!((u - v).abs() <= 1e-6 * scale, "{s:?} ∂w {u} {v}");
            }
        }
    }

    #[test]
    fn only_narrow_layers_of_stride_one_or_two_apply() {
        let avx = has_avx2_fma();
        assert_eq!(applies(4, 4, 3, 1, 1, 40), avx);
        assert_eq!(
            applies(4, 4, 3, 2, 1, 40),
            avx,
            "stride 2, output rows of 20"
        );
        assert!(!applies(4, 4, 3, 2, 1, 24), "stride 2, output rows of 12");
        assert!(!applies(4, 4, 3, 3, 1, 90), "stride 3");
        assert!(!applies(4, 4, 1, 1, 1, 40), "padded 1×1 (p > k − 1)");
        assert!(!applies(64, 64, 3, 1, 1, 40), "wide");
        assert!(!applies(4, 4, 5, 1, 2, 40), "5×5");
        assert!(
            !applies(4, 4, 3, 1, 1, 8),
            "rows shorter than a register block"
        );
    }
}
