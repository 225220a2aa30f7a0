//! The transport's cross-correlation of the key map with the rotated query kernels
//! (`F.conv2d(key, kernel, padding=p)`, spec §9 step 5), computed exactly through FFTs, with a
//! backward pass so that training goes through the same op as acting.
//!
//! The direct correlation costs 2·36·3·64²·385·225 ≈ 77 GFLOP forward (twice that backward),
//! whatever the stream width; in the frequency domain it is ~75 complex 2-D FFTs of 448×288
//! (under 1 GFLOP), in float64 so the result agrees with the direct sum to ~1e-12 relative —
//! far below the float32 rounding of the reference:
//!
//! * forward `out[o] = IFFT(Σ_c conj K̂[o,c] · L̂[c])`, `L` the zero-padded key;
//! * `∂key[c] = IFFT(Σ_o Ĝ[o] · K̂[o,c])` read in the un-padded window (a true convolution);
//! * `∂kernel[o,c] = IFFT(L̂[c] · conj Ĝ[o])` read in the kernel window.
//!
//! The transform size is the padded key, `(H+2p) × (W+2p)`; no product wraps around at that size
//! because every output and kernel fits inside it. Two real planes share one complex transform:
//! the key's channels are separated from theirs, while a pair of output channels carries its
//! kernels, gradients and results as `a + i·b` throughout ([`pair_kernels`]). Spectra are
//! stored transposed, so that both passes of a 2-D transform run over contiguous rows.

use candle_core::{CpuStorage, CustomOp2, DType, Layout, Result, Shape, Tensor};
use rustfft::num_complex::Complex;
use rustfft::num_traits::{Float, NumAssign};
use rustfft::{Fft, FftNum, FftPlanner};
use std::sync::Arc;

/// The float type of a correlation's transforms: f64 (exact to ~1e-12, what acting uses) or
/// f32 (about twice as fast, ~1e-6 relative: what training uses).
trait Real: FftNum + Float + NumAssign {
    /// The forward's spectra in the op's type-erased store.
    fn store(kept: Kept<Self>) -> KeptSpectra;
    /// The spectra back, if the store holds this type's.
    fn load(kept: KeptSpectra) -> Option<Kept<Self>>;
}

impl Real for f32 {
    fn store(kept: Kept<f32>) -> KeptSpectra {
        KeptSpectra::F32(kept)
    }
    fn load(kept: KeptSpectra) -> Option<Kept<f32>> {
        match kept {
            KeptSpectra::F32(k) => Some(k),
            KeptSpectra::F64(_) => None,
        }
    }
}

impl Real for f64 {
    fn store(kept: Kept<f64>) -> KeptSpectra {
        KeptSpectra::F64(kept)
    }
    fn load(kept: KeptSpectra) -> Option<Kept<f64>> {
        match kept {
            KeptSpectra::F64(k) => Some(k),
            KeptSpectra::F32(_) => None,
        }
    }
}

type Spec<T> = Vec<Complex<T>>;

/// How the correlation is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum CorrelationMethod {
    /// Exact, through float64 FFTs, differentiable (default).
    Fft,
    /// Through float32 FFTs: about twice as fast, ~1e-6 relative to the largest value. The
    /// trainer's choice, where the gradient's own float32 noise is larger.
    Fft32,
    /// `conv2d` as the original does it (slow: ~77 GFLOP per act at full size).
    Direct,
}

/// The transport's place logits from the key map `[1, C, H+2p, W+2p]` and the kernels
/// `[R, C, 2p, 2p]` (spec §9 step 5): correlation with padding `p`, bilinear resize back to
/// the key's size (align_corners=False), and the crop `p..−p` → `[R, H, W]`. Differentiable
/// with either method.
pub fn place_logits(
    key: &Tensor,
    kernel: &Tensor,
    pad: usize,
    method: CorrelationMethod,
) -> Result<Tensor> {
    let (_, _, hk, wk) = key.dims4()?;
    let out = match method {
        CorrelationMethod::Fft => correlate_fft(key, kernel, pad)?,
        CorrelationMethod::Fft32 => correlate_fft32(key, kernel, pad)?,
        CorrelationMethod::Direct => key.conv2d(kernel, pad, 1, 1, 1)?,
    };
    let out = crate::nn::ops::resample::resize_bilinear(&out, hk, wk, false)?;
    out.narrow(2, pad, hk - 2 * pad)?
        .narrow(3, pad, wk - 2 * pad)?
        .squeeze(0)
}

/// `out[o, y, x] = Σ_c Σ_{i,j} keypad[c, y+i, x+j] · kernel[o, c, i, j]`, where `keypad` is
/// `key` zero-padded by `pad` on every side: `key [1, C, H, W]`, `kernel [O, C, kh, kw]` →
/// `[1, O, H+2p−kh+1, W+2p−kw+1]`, same as `key.conv2d(kernel, pad, 1, 1, 1)`, differentiable
/// in both arguments.
pub fn correlate_fft(key: &Tensor, kernel: &Tensor, pad: usize) -> Result<Tensor> {
    FftCorrelation::new(key, kernel, pad, false).apply(key, kernel)
}

/// [`correlate_fft`] through float32 transforms (see [`CorrelationMethod::Fft32`]).
pub fn correlate_fft32(key: &Tensor, kernel: &Tensor, pad: usize) -> Result<Tensor> {
    FftCorrelation::new(key, kernel, pad, true).apply(key, kernel)
}

/// The input spectra a backward pass needs again, kept from the forward when they are small
/// enough ([`KEEP_SPECTRA_UP_TO`]): they are half of the backward's transforms.
const KEEP_SPECTRA_UP_TO: usize = 64 << 20;

struct FftCorrelation {
    pad: usize,
    /// Float32 transforms instead of float64.
    f32: bool,
    /// Whether a backward pass will follow (gradients are tracked).
    keep: bool,
    kept: std::sync::Mutex<Option<KeptSpectra>>,
}

/// The forward's key and kernel spectra, in the transform's float type.
enum KeptSpectra {
    F32(Kept<f32>),
    F64(Kept<f64>),
}

struct Kept<T> {
    /// `C` key spectra.
    key: Vec<Spec<T>>,
    /// For each pair of output channels `(2j, 2j+1)`, per input channel `c` the spectrum of
    /// `kernel[2j, c] + i·kernel[2j+1, c]` ([`pair_kernels`]).
    kernels: Vec<Vec<Spec<T>>>,
}

impl FftCorrelation {
    fn new(key: &Tensor, kernel: &Tensor, pad: usize, f32: bool) -> Self {
        let keep = (key.track_op() || kernel.track_op())
            && match (key.dims4(), kernel.dims4()) {
                (Ok((_, c, h, w)), Ok((o, ..))) => {
                    let bytes = if f32 { 8 } else { 16 };
                    (c + o * c) * (h + 2 * pad) * (w + 2 * pad) * bytes <= KEEP_SPECTRA_UP_TO
                }
                _ => false,
            };
        Self {
            pad,
            f32,
            keep,
            kept: std::sync::Mutex::new(None),
        }
    }

    fn apply(self, key: &Tensor, kernel: &Tensor) -> Result<Tensor> {
        key.contiguous()?.apply_op2(&kernel.contiguous()?, self)
    }

    fn keep(&self, spectra: KeptSpectra) {
        if let Ok(mut k) = self.kept.lock() {
            *k = Some(spectra);
        }
    }

    fn take_kept(&self) -> Option<KeptSpectra> {
        self.kept.lock().ok().and_then(|mut k| k.take())
    }

    /// The forward in float type `T`, keeping its spectra when a backward will follow.
    fn forward_as<T: Real>(
        &self,
        d: &Dims,
        (s1, l1): (&CpuStorage, &Layout),
        (s2, l2): (&CpuStorage, &Layout),
    ) -> Result<Vec<f32>> {
        let (key, ker) = (contiguous_as::<T>(s1, l1)?, contiguous_as::<T>(s2, l2)?);
        let (out, kept) = forward(d, &key, &ker, self.keep);
        if let Some(k) = kept {
            self.keep(T::store(k));
        }
        Ok(out)
    }

    /// The backward in float type `T`, with the forward's spectra when it kept them.
    fn backward_as<T: Real>(
        &self,
        d: &Dims,
        key: &Tensor,
        kernel: &Tensor,
        grad: &Tensor,
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let kept = self.take_kept().and_then(T::load);
        // The inputs themselves are needed only to redo spectra the forward did not keep.
        let (k, g) = match kept {
            Some(_) => (Vec::new(), Vec::new()),
            None => (values_as::<T>(key)?, values_as::<T>(kernel)?),
        };
        Ok(backward(d, &k, &g, &values_as::<T>(grad)?, kept))
    }
}

/// Sizes of one correlation.
#[derive(Clone, Copy)]
struct Dims {
    c: usize,
    h: usize,
    w: usize,
    o: usize,
    kh: usize,
    kw: usize,
    pad: usize,
}

impl Dims {
    fn n1(&self) -> usize {
        self.h + 2 * self.pad
    }
    fn n2(&self) -> usize {
        self.w + 2 * self.pad
    }
    fn ho(&self) -> usize {
        self.n1() + 1 - self.kh
    }
    fn wo(&self) -> usize {
        self.n2() + 1 - self.kw
    }
}

fn dims_of(key: &[usize], kernel: &[usize], pad: usize) -> Result<Dims> {
    let (&[b, c, h, w], &[o, ck, kh, kw]) = (key, kernel) else {
        candle_core::bail!("fft correlation: key {key:?} and kernel {kernel:?} must be 4-D");
    };
    if b != 1 || c != ck || kh > h + 2 * pad || kw > w + 2 * pad || kh == 0 || kw == 0 {
        candle_core::bail!("fft correlation: key {key:?} and kernel {kernel:?} do not fit (batch 1, same channels)");
    }
    Ok(Dims {
        c,
        h,
        w,
        o,
        kh,
        kw,
        pad,
    })
}

/// A tensor's values in the transform's float type.
fn values_as<T: Real>(t: &Tensor) -> Result<Vec<T>> {
    let v: Vec<f32> = t.to_dtype(DType::F32)?.flatten_all()?.to_vec1()?;
    Ok(v.into_iter().map(real).collect())
}

fn contiguous_as<T: Real>(s: &CpuStorage, l: &Layout) -> Result<Vec<T>> {
    let data = match s {
        CpuStorage::F32(v) => v,
        _ => candle_core::bail!("fft correlation: only f32 inputs are supported"),
    };
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(data[a..b].iter().map(|&v| real(v)).collect()),
        None => candle_core::bail!("fft correlation: inputs must be contiguous"),
    }
}

/// An f32 in the transform's float type (exact for f32 and f64).
fn real<T: Real>(v: f32) -> T {
    T::from_f32(v).unwrap_or_else(T::zero)
}

/// A transform value back to f32.
fn to_f32<T: Real>(v: T) -> f32 {
    v.to_f32().unwrap_or(f32::NAN)
}

impl CustomOp2 for FftCorrelation {
    fn name(&self) -> &'static str {
        "fft-correlation"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let d = dims_of(l1.dims(), l2.dims(), self.pad)?;
        let out = if self.f32 {
            self.forward_as::<f32>(&d, (s1, l1), (s2, l2))?
        } else {
            self.forward_as::<f64>(&d, (s1, l1), (s2, l2))?
        };
        Ok((CpuStorage::F32(out), Shape::from((1, d.o, d.ho(), d.wo()))))
    }

    fn bwd(
        &self,
        key: &Tensor,
        kernel: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let d = dims_of(key.dims(), kernel.dims(), self.pad)?;
        let (gk, gker) = if self.f32 {
            self.backward_as::<f32>(&d, key, kernel, grad)?
        } else {
            self.backward_as::<f64>(&d, key, kernel, grad)?
        };
        let gk = Tensor::from_vec(gk, key.shape(), key.device())?;
        let gker = Tensor::from_vec(gker, kernel.shape(), kernel.device())?;
        Ok((Some(gk), Some(gker)))
    }
}

/// 2-D transforms of one size with pruned passes.
///
/// A spectrum is stored transposed, `[n2][n1]`: the columns' transforms run as contiguous
/// rows, all in one call. Spectra only meet each other (products, sums) and the inverse, so
/// the layout is never seen outside.
struct Plan<T: Real> {
    n1: usize,
    n2: usize,
    row_f: Arc<dyn Fft<T>>,
    col_f: Arc<dyn Fft<T>>,
    row_i: Arc<dyn Fft<T>>,
    col_i: Arc<dyn Fft<T>>,
}

/// Side of the square tiles the transposes copy through (complex f32: 2 KiB a tile).
const TILE: usize = 16;

impl<T: Real> Plan<T> {
    fn new(n1: usize, n2: usize) -> Self {
        let mut p = FftPlanner::<T>::new();
        Self {
            n1,
            n2,
            row_f: p.plan_fft_forward(n2),
            col_f: p.plan_fft_forward(n1),
            row_i: p.plan_fft_inverse(n2),
            col_i: p.plan_fft_inverse(n1),
        }
    }

    fn zeros(n: usize) -> Spec<T> {
        vec![Complex::new(T::zero(), T::zero()); n]
    }

    /// A scratch buffer large enough for any of the four transforms.
    fn scratch(&self) -> Spec<T> {
        let n = [&self.row_f, &self.col_f, &self.row_i, &self.col_i]
            .iter()
            .map(|f| f.get_inplace_scratch_len())
            .max()
            .unwrap_or(0);
        Self::zeros(n)
    }

    /// The (transposed) spectrum of the grid `a` (`n1 × n2`, row-major) whose rows ≥ `rows`
    /// are zero; `a` is overwritten.
    fn forward(&self, a: &mut [Complex<T>], rows: usize) -> Spec<T> {
        let (n1, n2) = (self.n1, self.n2);
        let mut scratch = self.scratch();
        if rows > 0 {
            self.row_f
                .process_with_scratch(&mut a[..rows * n2], &mut scratch);
        }
        // Columns of the first `rows` rows; the rest of each column stays zero.
        let mut t = Self::zeros(n1 * n2);
        for y0 in (0..rows).step_by(TILE) {
            for x0 in (0..n2).step_by(TILE) {
                for y in y0..(y0 + TILE).min(rows) {
                    let srow = &a[y * n2..][..n2];
                    for x in x0..(x0 + TILE).min(n2) {
                        t[x * n1 + y] = srow[x];
                    }
                }
            }
        }
        self.col_f.process_with_scratch(&mut t, &mut scratch);
        t
    }

    /// The unscaled inverse of the (transposed) spectrum `s`, rows `r0 .. r0+nr` only, as an
    /// `nr × n2` row-major grid; `s` is overwritten.
    fn inverse_rows(&self, s: &mut [Complex<T>], r0: usize, nr: usize) -> Spec<T> {
        let (n1, n2) = (self.n1, self.n2);
        let mut scratch = self.scratch();
        self.col_i.process_with_scratch(s, &mut scratch);
        let mut out = Self::zeros(nr * n2);
        for x0 in (0..n2).step_by(TILE) {
            for y0 in (r0..r0 + nr).step_by(TILE) {
                for x in x0..(x0 + TILE).min(n2) {
                    let col = &s[x * n1..][..n1];
                    for y in y0..(y0 + TILE).min(r0 + nr) {
                        out[(y - r0) * n2 + x] = col[y];
                    }
                }
            }
        }
        if nr > 0 {
            self.row_i.process_with_scratch(&mut out, &mut scratch);
        }
        out
    }

    /// Spectra of two real planes (`None` = zero) given as `(values, rows, cols, row offset,
    /// col offset)` in an `n1 × n2` grid, through one complex transform.
    fn pair(&self, a: Option<Embed<T>>, b: Option<Embed<T>>) -> (Spec<T>, Spec<T>) {
        let (n1, n2) = (self.n1, self.n2);
        let mut z = self.transform(a, b);
        let half = real::<T>(0.5);
        // P[k] = ½(Z[k] + conj Z[−k]) (indices mod n1, n2; spectra are transposed, so `x`
        // (mod n2) picks the row and `y` (mod n1) the column), and Q[k] = i·(P[k] − Z[k]),
        // which is ½(Z[k] − conj Z[−k]) / i.
        let mut p = Self::zeros(n1 * n2);
        for x in 0..n2 {
            let (prow, mrow) = (&mut p[x * n1..][..n1], &z[negated(x, n2) * n1..][..n1]);
            with_negated(prow, &z[x * n1..][..n1], mrow, |pk, zk, zm| {
                *pk = (zk + zm.conj()) * half
            });
        }
        for (zk, &pk) in z.iter_mut().zip(&p) {
            let d = pk - *zk;
            *zk = Complex::new(-d.im, d.re);
        }
        (p, z)
    }

    /// The spectrum of `a + i·b` for two real planes (`None` = zero) given as `(values,
    /// rows, cols, row offset, col offset)` in an `n1 × n2` grid.
    fn transform(&self, a: Option<Embed<T>>, b: Option<Embed<T>>) -> Spec<T> {
        let n2 = self.n2;
        let planes = [a, b];
        // Only the rows the planes reach: the rest of the grid is zero.
        let rows = planes
            .iter()
            .flatten()
            .map(|e| e.r0 + e.h)
            .max()
            .unwrap_or(0);
        let mut z = Self::zeros(rows * n2);
        for (slot, e) in planes.into_iter().enumerate() {
            let Some(e) = e else { continue };
            for (src, dst) in e.v.chunks(e.w).zip(z[e.r0 * n2..].chunks_mut(n2)) {
                let cells = dst[e.c0..][..e.w].iter_mut().zip(src);
                if slot == 0 {
                    cells.for_each(|(cell, &v)| cell.re = v);
                } else {
                    cells.for_each(|(cell, &v)| cell.im = v);
                }
            }
        }
        self.forward(&mut z, rows)
    }

    /// Spectra of many real planes, two per transform.
    fn spectra(&self, planes: Vec<Embed<T>>) -> Vec<Spec<T>> {
        let mut out = Vec::with_capacity(planes.len());
        let mut it = planes.into_iter();
        while let Some(a) = it.next() {
            let b = it.next();
            let has_b = b.is_some();
            let (p, q) = self.pair(Some(a), b);
            out.push(p);
            if has_b {
                out.push(q);
            }
        }
        out
    }
}

/// A real plane placed at an offset of the transform grid.
struct Embed<'a, T> {
    v: &'a [T],
    h: usize,
    w: usize,
    r0: usize,
    c0: usize,
}

/// `−k mod n`.
fn negated(k: usize, n: usize) -> usize {
    if k == 0 {
        0
    } else {
        n - k
    }
}

/// `f(acc[y], xs[y], neg[−y mod n])` for every `y` of a transposed spectrum's row: `neg`
/// read at the negated indices (index 0 apart, a plain reversed slice, which vectorises).
fn with_negated<A, T: Copy>(acc: &mut [A], xs: &[T], neg: &[T], f: impl Fn(&mut A, T, T)) {
    let (Some((a0, acc)), Some((&x0, xs)), Some((&n0, neg))) =
        (acc.split_first_mut(), xs.split_first(), neg.split_first())
    else {
        return;
    };
    f(a0, x0, n0);
    for ((a, &x), &n) in acc.iter_mut().zip(xs).zip(neg.iter().rev()) {
        f(a, x, n);
    }
}

/// For the output pair `(o0, o0+1)` (or `o0` alone, the last of an odd count), per input
/// channel `c` the spectrum `Z_c` of `kernel[o0, c] + i·kernel[o0+1, c]`.
///
/// For real planes, `Z_c[−k] = conj K̂[o0,c][k] + i·conj K̂[o0+1,c][k]`, so
/// `Σ_c Z_c[−k]·L̂_c[k]` is the forward's spectrum of `out[o0] + i·out[o0+1]`: the pair needs
/// no separation of its two kernels' spectra, forward or backward.
fn pair_kernels<T: Real>(plan: &Plan<T>, d: &Dims, ker: &[T], o0: usize) -> Vec<Spec<T>> {
    let n = d.kh * d.kw;
    let plane = |o: usize, c: usize| Embed {
        v: &ker[(o * d.c + c) * n..][..n],
        h: d.kh,
        w: d.kw,
        r0: 0,
        c0: 0,
    };
    (0..d.c)
        .map(|c| plan.transform(Some(plane(o0, c)), (o0 + 1 < d.o).then(|| plane(o0 + 1, c))))
        .collect()
}

fn key_planes<'a, T>(d: &Dims, key: &'a [T]) -> Vec<Embed<'a, T>> {
    (0..d.c)
        .map(|c| Embed {
            v: &key[c * d.h * d.w..(c + 1) * d.h * d.w],
            h: d.h,
            w: d.w,
            r0: d.pad,
            c0: d.pad,
        })
        .collect()
}

/// Every core, at most 8: the correlation runs alone, after the streams (which run side by
/// side, each with candle's thread count). Inside a training shard (one per core already),
/// the shard's own limit.
fn threads() -> usize {
    crate::threads::narrowed()
        .unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        })
        .clamp(1, 8)
}

/// Runs `f` on chunks of the output-channel pairs `(o0, o1?)` in parallel.
fn over_pairs<T: Send>(o: usize, f: impl Fn(&[usize]) -> T + Sync) -> Vec<T> {
    let pairs: Vec<usize> = (0..o).step_by(2).collect();
    let chunk = pairs.len().div_ceil(threads()).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> = pairs.chunks(chunk).map(|ch| s.spawn(|| f(ch))).collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("fft correlation worker panicked"))
            .collect()
    })
}

/// The correlation, and (with `keep`) the key and kernel spectra for the backward.
fn forward<T: Real>(d: &Dims, key: &[T], ker: &[T], keep: bool) -> (Vec<f32>, Option<Kept<T>>) {
    let plan = Plan::new(d.n1(), d.n2());
    let (n1, n2, ho, wo) = (d.n1(), d.n2(), d.ho(), d.wo());
    let l = plan.spectra(key_planes(d, key));
    let scale = T::one() / real::<T>((n1 * n2) as f32);
    // Per output pair: its first channel, its planes, and (with `keep`) its kernel spectra.
    let parts = over_pairs(d.o, |pairs| {
        let mut res = Vec::new();
        for &o0 in pairs {
            let z = pair_kernels(&plan, d, ker, o0);
            // Σ_c Z_c[−k]·L̂_c[k]: the spectrum of out[o0] + i·out[o0+1].
            let mut acc = Plan::<T>::zeros(n1 * n2);
            for (zc, lc) in z.iter().zip(&l) {
                for x in 0..n2 {
                    let arow = &mut acc[x * n1..][..n1];
                    let (lrow, zneg) = (&lc[x * n1..][..n1], &zc[negated(x, n2) * n1..][..n1]);
                    with_negated(arow, lrow, zneg, |a, ll, zm| *a += zm * ll);
                }
            }
            let acc = plan.inverse_rows(&mut acc, 0, ho);
            let planes: Vec<Vec<f32>> = (0..(d.o - o0).min(2))
                .map(|slot| {
                    let mut plane = vec![0f32; ho * wo];
                    for (prow, arow) in plane.chunks_mut(wo).zip(acc.chunks(n2)) {
                        for (p, v) in prow.iter_mut().zip(arow) {
                            *p = to_f32((if slot == 0 { v.re } else { v.im }) * scale);
                        }
                    }
                    plane
                })
                .collect();
            res.push((o0, planes, keep.then_some(z)));
        }
        res
    });
    let mut out = vec![0f32; d.o * ho * wo];
    let mut kernels: Vec<Option<Vec<Spec<T>>>> = (0..d.o.div_ceil(2)).map(|_| None).collect();
    for (o0, planes, z) in parts.into_iter().flatten() {
        for (j, plane) in planes.iter().enumerate() {
            out[(o0 + j) * ho * wo..][..ho * wo].copy_from_slice(plane);
        }
        kernels[o0 / 2] = z;
    }
    let kept = if keep {
        kernels
            .into_iter()
            .collect::<Option<Vec<_>>>()
            .map(|kernels| Kept { key: l, kernels })
    } else {
        None
    };
    (out, kept)
}

/// (∂key, ∂kernel) as float32 values in the inputs' layouts. `key` and `ker` are read only
/// where `kept` lacks their spectra (so they may be empty when it has them).
///
/// Per output pair `(a, b)`, with `W` the spectrum of `grad[a] + i·grad[b]` and `Z_c` the
/// pair's kernel spectra ([`pair_kernels`]):
/// * `Ĝ_a·K̂_{a,c} + Ĝ_b·K̂_{b,c} = ½ (Z_c[k]·conj W[−k] + conj Z_c[−k]·W[k])`, the pair's
///   share of `∂key[c]`'s spectrum;
/// * `L̂_c[k]·W[−k]` is the spectrum of `∂kernel[a, c] + i·∂kernel[b, c]`.
fn backward<T: Real>(
    d: &Dims,
    key: &[T],
    ker: &[T],
    grad: &[T],
    kept: Option<Kept<T>>,
) -> (Vec<f32>, Vec<f32>) {
    let plan = Plan::new(d.n1(), d.n2());
    let (n1, n2, ho, wo) = (d.n1(), d.n2(), d.ho(), d.wo());
    let scale = T::one() / real::<T>((n1 * n2) as f32);
    let (l, kept_kernels) = match kept {
        Some(k) => (k.key, Some(k.kernels)),
        None => (plan.spectra(key_planes(d, key)), None),
    };
    let kn = d.kh * d.kw;
    let grad_plane = |o: usize| Embed {
        v: &grad[o * ho * wo..][..ho * wo],
        h: ho,
        w: wo,
        r0: 0,
        c0: 0,
    };
    // Each worker: its share of 2·Σ_o Ĝ[o]·K̂[o,c] and its ∂kernel planes.
    let parts = over_pairs(d.o, |pairs| {
        let mut dkey_acc = vec![Plan::<T>::zeros(n1 * n2); d.c];
        let mut dker = Vec::new();
        for &o0 in pairs {
            let pair = (d.o - o0).min(2);
            let w = plan.transform(
                Some(grad_plane(o0)),
                (pair == 2).then(|| grad_plane(o0 + 1)),
            );
            let redone;
            let z = match &kept_kernels {
                Some(all) => &all[o0 / 2],
                None => {
                    redone = pair_kernels(&plan, d, ker, o0);
                    &redone
                }
            };
            for (acc, zc) in dkey_acc.iter_mut().zip(z) {
                for x in 0..n2 {
                    let xm = negated(x, n2);
                    let arow = &mut acc[x * n1..][..n1];
                    let (zrow, zneg) = (&zc[x * n1..][..n1], &zc[xm * n1..][..n1]);
                    let (wrow, wneg) = (&w[x * n1..][..n1], &w[xm * n1..][..n1]);
                    // Z[k]·conj W[−k], then conj Z[−k]·W[k].
                    with_negated(arow, zrow, wneg, |a, zk, wm| *a += zk * wm.conj());
                    with_negated(arow, wrow, zneg, |a, wk, zm| *a += zm.conj() * wk);
                }
            }
            // ∂kernel[o0, c] + i·∂kernel[o0+1, c] for every c.
            for (c, lc) in l.iter().enumerate() {
                let mut acc = Plan::<T>::zeros(n1 * n2);
                for x in 0..n2 {
                    let arow = &mut acc[x * n1..][..n1];
                    let (lrow, wneg) = (&lc[x * n1..][..n1], &w[negated(x, n2) * n1..][..n1]);
                    with_negated(arow, lrow, wneg, |a, ll, wm| *a = ll * wm);
                }
                let acc = plan.inverse_rows(&mut acc, 0, d.kh);
                for slot in 0..pair {
                    let mut plane = vec![0f32; kn];
                    for (prow, arow) in plane.chunks_mut(d.kw).zip(acc.chunks(n2)) {
                        for (p, v) in prow.iter_mut().zip(arow) {
                            *p = to_f32((if slot == 0 { v.re } else { v.im }) * scale);
                        }
                    }
                    dker.push(((o0 + slot) * d.c + c, plane));
                }
            }
        }
        (dkey_acc, dker)
    });
    let mut dkey_spec = vec![Plan::<T>::zeros(n1 * n2); d.c];
    let mut dker = vec![0f32; d.o * d.c * kn];
    for (acc, planes) in parts {
        for (total, part) in dkey_spec.iter_mut().zip(acc) {
            for (t, p) in total.iter_mut().zip(part) {
                *t += p;
            }
        }
        for (i, plane) in planes {
            dker[i * kn..(i + 1) * kn].copy_from_slice(&plane);
        }
    }
    // ∂key: channels two per inverse, read in the un-padded window (the accumulated spectra
    // are twice ∂key's).
    let half_scale = scale * real::<T>(0.5);
    let mut dkey = vec![0f32; d.c * d.h * d.w];
    let chans: Vec<usize> = (0..d.c).collect();
    for pair in chans.chunks(2) {
        // ∂key[c0] + i·∂key[c1] (times two).
        let mut acc = std::mem::take(&mut dkey_spec[pair[0]]);
        if let Some(&c1) = pair.get(1) {
            for (a, v) in acc.iter_mut().zip(&dkey_spec[c1]) {
                a.re -= v.im;
                a.im += v.re;
            }
        }
        let acc = plan.inverse_rows(&mut acc, d.pad, d.h);
        for (j, &c) in pair.iter().enumerate() {
            for y in 0..d.h {
                for x in 0..d.w {
                    let v = acc[y * n2 + x + d.pad];
                    dkey[(c * d.h + y) * d.w + x] =
                        to_f32((if j == 0 { v.re } else { v.im }) * half_scale);
                }
            }
        }
    }
    (dkey, dker)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn values(n: usize, seed: u64) -> Vec<f32> {
        (0..n as u64)
            .map(|i| crate::checkpoint::formula_value("x", &[3, 3], seed * 7919 + i))
            .collect()
    }

    #[test]
    fn a_backward_with_the_kept_spectra_equals_one_that_recomputes_them() {
        let d = Dims {
            c: 3,
            h: 11,
            w: 9,
            o: 5,
            kh: 6,
            kw: 6,
            pad: 3,
        };
        let key: Vec<f32> = values(d.c * d.h * d.w, 1);
        let ker: Vec<f32> = values(d.o * d.c * d.kh * d.kw, 2);
        let grad: Vec<f32> = values(d.o * d.ho() * d.wo(), 3);
        let as64 = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
        let (key, ker, grad) = (as64(&key), as64(&ker), as64(&grad));
        let (out_kept, kept) = forward::<f64>(&d, &key, &ker, true);
        let (out_plain, none) = forward::<f64>(&d, &key, &ker, false);
        assert!(none.is_none() && out_kept == out_plain);
        let kept = kept.expect("spectra kept");
        assert_eq!((kept.key.len(), kept.kernels.len()), (d.c, d.o.div_ceil(2)));
        let with = backward::<f64>(&d, &key, &ker, &grad, Some(kept));
        let without = backward::<f64>(&d, &key, &ker, &grad, None);
        assert_eq!(with, without);
    }

    #[test]
    fn forward_and_gradients_equal_conv2d() {
        let dev = Device::Cpu;
        for &(c, h, w, o, k, pad) in &[
            (3, 20, 13, 5, 8, 4),
            (2, 9, 11, 4, 4, 2),
            (3, 12, 12, 1, 6, 3),
            (3, 60, 40, 4, 16, 8),
        ] {
            // (float32 transforms, value and gradient tolerance)
            for (single, tol_v, tol_g) in [(false, 2e-6, 2e-5), (true, 2e-6, 2e-5)] {
                let key = Var::from_vec(values(c * h * w, 1), (1, c, h, w), &dev).unwrap();
                let ker = Var::from_vec(values(o * c * k * k, 2), (o, c, k, k), &dev).unwrap();
                let ours = if single {
                    correlate_fft32(key.as_tensor(), ker.as_tensor(), pad).unwrap()
                } else {
                    correlate_fft(key.as_tensor(), ker.as_tensor(), pad).unwrap()
                };
                let direct = key.conv2d(&ker, pad, 1, 1, 1).unwrap();
                assert_eq!(ours.dims(), direct.dims());
                let dv = crate::nn::compare::max_rel_diff(&ours, &direct).unwrap();
                assert!(dv < tol_v, "f32 {single}: value differs by {dv}");
                // A loss weighting every output differently exercises all gradient entries.
                let wts =
                    Tensor::from_vec(values(direct.elem_count(), 3), direct.shape(), &dev).unwrap();
                let g1 = (ours * &wts)
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .backward()
                    .unwrap();
                let g2 = (direct * &wts)
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .backward()
                    .unwrap();
                for v in [&key, &ker] {
                    let (a, b) = (g1.get(v).unwrap(), g2.get(v).unwrap());
                    let dg = crate::nn::compare::max_rel_diff(a, b).unwrap();
                    assert!(dg < tol_g, "f32 {single}: gradient differs by {dg}");
                }
            }
        }
    }
}
