//! The one choice of convolution algorithm: for a convolution's shape, the threads it may use
//! and whether it is trained (the fused op of [`crate::nn::ops::conv`]) or only evaluated
//! ([`crate::nn::layers::conv::Conv2d`]'s inference path), which kernel computes it.
//!
//! The thresholds are measured (`cargo bench --bench conv`, this module's tests name the
//! boundary cases); every caller goes through [`conv_algorithm`], so a new kernel or a moved
//! threshold changes one function.

use crate::nn::kernels::direct;
use std::cell::Cell;
use std::sync::OnceLock;

/// Which Winograd tiles inference may use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WinogradChoice {
    /// The measured rule ([`conv_algorithm`]).
    Auto,
    /// Never: im2col, the 1×1 products or the direct kernels, as before Winograd.
    Off,
    /// F(m×m, 3×3) for every stride-1 3×3 layer the direct kernels do not take.
    Tile(usize),
}

thread_local! {
    static WINOGRAD: Cell<Option<WinogradChoice>> = const { Cell::new(None) };
}

/// Runs `f` with `choice` for the inference convolutions planned on this thread (the model's
/// key stream runs on a thread of its own: for a whole act() use `CLIPORT_WINOGRAD`).
pub fn with_winograd<R>(choice: WinogradChoice, f: impl FnOnce() -> R) -> R {
    let before = WINOGRAD.with(|c| c.replace(Some(choice)));
    let r = f();
    WINOGRAD.with(|c| c.set(before));
    r
}

/// This thread's choice: [`with_winograd`]'s, else the process's from the environment
/// variable `CLIPORT_WINOGRAD` (`off` or `0`, `2`, `4`, `6`; unset or anything else: auto), read
/// once. It is how a side-by-side timing runs the same binary both ways.
pub fn winograd_choice() -> WinogradChoice {
    static FROM_ENV: OnceLock<WinogradChoice> = OnceLock::new();
    WINOGRAD.with(|c| c.get()).unwrap_or_else(|| {
        *FROM_ENV.get_or_init(|| match std::env::var("CLIPORT_WINOGRAD").as_deref() {
            Ok("off" | "0") => WinogradChoice::Off,
            Ok("2") => WinogradChoice::Tile(2),
            Ok("4") => WinogradChoice::Tile(4),
            Ok("6") => WinogradChoice::Tile(6),
            _ => WinogradChoice::Auto,
        })
    })
}

/// What the convolution is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Values only: no gradient is tracked.
    Inference,
    /// The fused training op, whose backward reuses what the forward rearranged.
    Training,
}

/// The kernels a convolution can run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Algorithm {
    /// The register-blocked direct kernels of narrow layers ([`crate::nn::kernels::direct`]).
    Direct,
    /// A 1×1, stride-1, unpadded layer as plain matrix products.
    Pointwise,
    /// Column matrices and one GEMM per band (inference) or per image group (training).
    Im2col,
    /// The stacked shifted products of stride-1 3×3 layers (training only:
    /// [`crate::nn::kernels::shifted`]).
    Shifted,
    /// Winograd's F(m×m, 3×3) (inference only: [`crate::nn::kernels::winograd`]).
    Winograd(usize),
}

/// A convolution's sizes: input `[b, c, h, w]`, `o` output channels, a `k × k` kernel at stride
/// `s` with zero padding `p`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvShape {
    pub b: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub o: usize,
    pub k: usize,
    pub s: usize,
    pub p: usize,
}

impl ConvShape {
    pub fn ho(&self) -> usize {
        (self.h + 2 * self.p).saturating_sub(self.k) / self.s.max(1) + 1
    }

    pub fn wo(&self) -> usize {
        (self.w + 2 * self.p).saturating_sub(self.k) / self.s.max(1) + 1
    }

    /// Multiply-adds the shape implies, `B·O·Ho·Wo·C·k²`, whatever computes it.
    pub fn macs(&self) -> u64 {
        (self.b * self.o * self.ho() * self.wo()) as u64 * (self.c * self.k * self.k) as u64
    }

    /// Multiply-adds `algorithm` actually computes in its products: the shape's for the
    /// direct and GEMM paths; for Winograd F(m×m, 3×3), `(m+2)²` per tile, input and output
    /// channel (the transforms' additions not counted).
    pub fn macs_computed(&self, algorithm: Algorithm) -> u64 {
        match algorithm {
            Algorithm::Winograd(m) => {
                let tiles = self.ho().div_ceil(m) * self.wo().div_ceil(m);
                (self.b * tiles * (m + 2) * (m + 2)) as u64 * (self.c * self.o) as u64
            }
            _ => self.macs(),
        }
    }
}

/// Fewest input and output channels for Winograd: below, the per-position products are too
/// thin for the GEMM to run near its peak and the transforms (per channel) eat the saving.
/// Measured (`CLIPORT_BENCH_WINOGRAD=1 cargo bench --bench model`, 2 threads, AVX-512): at 64
/// channels F(4,3) is 0.95× im2col's speed on one 320² image and 1.2× on the 36 query crops.
const WINOGRAD_MIN_CHANNELS: usize = 64;

/// Most `O·C` for F(4×4, 3×3); wider layers take F(2×2, 3×3), whose weights (transformed at
/// every call) are 16 values per kernel instead of 36: 2048→1024 and 1024→1024 layers ran
/// 1.1–1.5× faster by F(2,3) than by F(4,3), 1024→512 ones 1.4× slower.
const WINOGRAD_F4_MAX_WEIGHTS: usize = 600_000;

/// Fewest output pixels per side for F(4×4, 3×3): a smaller image spends most of its 4×4
/// tiles on padding.
const WINOGRAD_F4_MIN_SIDE: usize = 4;

/// The algorithm for `shape` on up to `threads` threads in `mode`.
pub fn conv_algorithm(shape: ConvShape, threads: usize, mode: Mode) -> Algorithm {
    let ConvShape {
        b,
        c,
        w,
        o,
        k,
        s,
        p,
        ..
    } = shape;
    let direct = direct::applies(c, o, k, s, p, w);
    match mode {
        Mode::Training => {
            if direct {
                Algorithm::Direct
            } else if crate::nn::kernels::shifted::applies(k, s, p, shape.h, w) {
                Algorithm::Shifted
            } else if k == 1 && s == 1 && p == 0 {
                Algorithm::Pointwise
            } else {
                Algorithm::Im2col
            }
        }
        Mode::Inference => {
            // The direct kernels run one image per thread.
            if direct && (threads <= 1 || b >= threads) {
                return Algorithm::Direct;
            }
            if let Some(m) = winograd_tile(shape) {
                return Algorithm::Winograd(m);
            }
            if k == 1 && s == 1 && p == 0 {
                Algorithm::Pointwise
            } else {
                Algorithm::Im2col
            }
        }
    }
}

/// The Winograd tile size for a stride-1 3×3 inference convolution, where it beats im2col.
fn winograd_tile(shape: ConvShape) -> Option<usize> {
    if shape.k != 3 || shape.s != 1 || shape.p > 2 {
        return None;
    }
    match winograd_choice() {
        WinogradChoice::Off => return None,
        WinogradChoice::Tile(m) => return Some(m),
        WinogradChoice::Auto => {}
    }
    if shape.c < WINOGRAD_MIN_CHANNELS || shape.o < WINOGRAD_MIN_CHANNELS {
        return None;
    }
    let side = shape.ho().min(shape.wo());
    let f4 = side >= WINOGRAD_F4_MIN_SIDE && shape.c * shape.o <= WINOGRAD_F4_MAX_WEIGHTS;
    Some(if f4 { 4 } else { 2 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[allow(clippy::too_many_arguments)]
    fn shape(
        b: usize,
        c: usize,
        h: usize,
        w: usize,
        o: usize,
        k: usize,
        s: usize,
        p: usize,
    ) -> ConvShape {
        ConvShape {
            b,
            c,
            h,
            w,
            o,
            k,
            s,
            p,
        }
    }

    #[test]
    fn each_mode_gets_its_own_kernels() {
        let wide = shape(1, 64, 160, 320, 64, 3, 1, 1);
        assert_eq!(
            conv_algorithm(wide, 2, Mode::Inference),
            Algorithm::Winograd(4)
        );
        assert_ne!(
            conv_algorithm(wide, 2, Mode::Training),
            Algorithm::Winograd(4)
        );
        // Strided and 1×1 layers never go to Winograd.
        let strided = shape(1, 64, 160, 320, 64, 3, 2, 1);
        assert_eq!(
            conv_algorithm(strided, 2, Mode::Inference),
            Algorithm::Im2col
        );
        let pointwise = shape(1, 64, 40, 80, 256, 1, 1, 0);
        assert_eq!(
            conv_algorithm(pointwise, 2, Mode::Inference),
            Algorithm::Pointwise
        );
        // Narrow layers stay on the direct kernels (where the CPU has them: AVX2 and FMA).
        let narrow = shape(1, 8, 160, 320, 8, 3, 1, 1);
        if direct::applies(8, 8, 3, 1, 1, 320) {
            assert_eq!(
                conv_algorithm(narrow, 1, Mode::Inference),
                Algorithm::Direct
            );
            assert_eq!(conv_algorithm(narrow, 1, Mode::Training), Algorithm::Direct);
        } else {
            assert_eq!(
                conv_algorithm(narrow, 1, Mode::Inference),
                Algorithm::Im2col
            );
        }
        // Tiny images and the widest layers take the smaller tile.
        let deep = shape(36, 512, 2, 2, 512, 3, 1, 1);
        assert_eq!(
            conv_algorithm(deep, 2, Mode::Inference),
            Algorithm::Winograd(2)
        );
        let widest = shape(1, 2048, 20, 20, 1024, 3, 1, 1);
        assert_eq!(
            conv_algorithm(widest, 2, Mode::Inference),
            Algorithm::Winograd(2)
        );
        let mid = shape(1, 1024, 40, 40, 512, 3, 1, 1);
        assert_eq!(
            conv_algorithm(mid, 2, Mode::Inference),
            Algorithm::Winograd(4)
        );
        // Below 64 channels: im2col.
        let thin = shape(1, 32, 160, 320, 64, 3, 1, 1);
        assert_eq!(conv_algorithm(thin, 2, Mode::Inference), Algorithm::Im2col);
    }

    #[test]
    fn computed_work_counts_tiles() {
        let s = shape(1, 32, 8, 8, 32, 3, 1, 1);
        assert_eq!(s.macs(), 8 * 8 * 32 * 32 * 9);
        // F(4,3): 4 tiles of 36 products per channel pair (4× fewer than 9 per output).
        assert_eq!(s.macs_computed(Algorithm::Winograd(4)), 4 * 36 * 32 * 32);
        assert_eq!(s.macs_computed(Algorithm::Im2col), s.macs());
    }
}
