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
//! because every output and kernel fits inside it. Two real planes share one complex transform.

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
    let out = crate::nn::resample::resize_bilinear(&out, hk, wk, false)?;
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
    /// For each output channel, its `C` kernel spectra.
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
struct Plan<T: Real> {
    n1: usize,
    n2: usize,
    row_f: Arc<dyn Fft<T>>,
    col_f: Arc<dyn Fft<T>>,
    row_i: Arc<dyn Fft<T>>,
    col_i: Arc<dyn Fft<T>>,
}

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

    /// Forward transform of `a` whose rows ≥ `rows` are zero.
    fn forward(&self, a: &mut [Complex<T>], rows: usize) {
        for r in a.chunks_mut(self.n2).take(rows) {
            self.row_f.process(r);
        }
        let mut col = vec![Complex::<T>::new(T::zero(), T::zero()); self.n1];
        for x in 0..self.n2 {
            for y in 0..self.n1 {
                col[y] = a[y * self.n2 + x];
            }
            self.col_f.process(&mut col);
            for y in 0..self.n1 {
                a[y * self.n2 + x] = col[y];
            }
        }
    }

    /// Unscaled inverse transform, exact only in rows `r0 .. r0+nr` (the rows read back).
    fn inverse_rows(&self, a: &mut [Complex<T>], r0: usize, nr: usize) {
        let mut col = vec![Complex::<T>::new(T::zero(), T::zero()); self.n1];
        for x in 0..self.n2 {
            for y in 0..self.n1 {
                col[y] = a[y * self.n2 + x];
            }
            self.col_i.process(&mut col);
            for y in r0..r0 + nr {
                a[y * self.n2 + x] = col[y];
            }
        }
        for r in a.chunks_mut(self.n2).skip(r0).take(nr) {
            self.row_i.process(r);
        }
    }

    /// Spectra of two real planes (`None` = zero) given as `(values, rows, cols, row offset,
    /// col offset)` in an `n1 × n2` grid, through one complex transform.
    fn pair(&self, a: Option<Embed<T>>, b: Option<Embed<T>>) -> (Spec<T>, Spec<T>) {
        let (n1, n2) = (self.n1, self.n2);
        let mut z = vec![Complex::<T>::new(T::zero(), T::zero()); n1 * n2];
        let mut rows = 0;
        for (slot, e) in [a, b].into_iter().enumerate() {
            let Some(e) = e else { continue };
            rows = rows.max(e.r0 + e.h);
            for y in 0..e.h {
                for x in 0..e.w {
                    let v = e.v[y * e.w + x];
                    let cell = &mut z[(y + e.r0) * n2 + x + e.c0];
                    if slot == 0 {
                        cell.re = v;
                    } else {
                        cell.im = v;
                    }
                }
            }
        }
        self.forward(&mut z, rows);
        let mut p = vec![Complex::<T>::new(T::zero(), T::zero()); n1 * n2];
        let mut q = vec![Complex::<T>::new(T::zero(), T::zero()); n1 * n2];
        let half = real::<T>(0.5);
        // Z[k] and conj Z[−k] (indices mod n1, n2) give the two real planes' spectra.
        for y in 0..n1 {
            let ym = if y == 0 { 0 } else { n1 - y };
            let (zrow, mrow) = (&z[y * n2..][..n2], &z[ym * n2..][..n2]);
            let (prow, qrow) = (&mut p[y * n2..][..n2], &mut q[y * n2..][..n2]);
            for x in 0..n2 {
                let xm = if x == 0 { 0 } else { n2 - x };
                let (zk, zm) = (zrow[x], mrow[xm].conj());
                prow[x] = (zk + zm) * half;
                qrow[x] = (zk - zm) * Complex::new(T::zero(), -half);
            }
        }
        (p, q)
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

fn kernel_planes<'a, T>(d: &Dims, ker: &'a [T], o: usize) -> Vec<Embed<'a, T>> {
    let n = d.kh * d.kw;
    (0..d.c)
        .map(|c| Embed {
            v: &ker[(o * d.c + c) * n..(o * d.c + c + 1) * n],
            h: d.kh,
            w: d.kw,
            r0: 0,
            c0: 0,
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
    let (n2, ho, wo) = (d.n2(), d.ho(), d.wo());
    let l = plan.spectra(key_planes(d, key));
    let scale = T::one() / real::<T>((d.n1() * n2) as f32);
    let parts = over_pairs(d.o, |pairs| {
        let mut res = Vec::new();
        for &o0 in pairs {
            let outs: Vec<usize> = (o0..(o0 + 2).min(d.o)).collect();
            let mut acc = vec![Complex::<T>::new(T::zero(), T::zero()); d.n1() * n2];
            let mut spectra = Vec::new();
            for (slot, &oi) in outs.iter().enumerate() {
                let k = plan.spectra(kernel_planes(d, ker, oi));
                let unit = if slot == 0 {
                    Complex::new(T::one(), T::zero())
                } else {
                    Complex::new(T::zero(), T::one())
                };
                for c in 0..d.c {
                    for ((a, kk), ll) in acc.iter_mut().zip(&k[c]).zip(&l[c]) {
                        *a += unit * (kk.conj() * ll);
                    }
                }
                if keep {
                    spectra.push(k);
                }
            }
            plan.inverse_rows(&mut acc, 0, ho);
            let mut spectra = spectra.into_iter();
            for (slot, &oi) in outs.iter().enumerate() {
                let mut plane = vec![0f32; ho * wo];
                for y in 0..ho {
                    for x in 0..wo {
                        let v = acc[y * n2 + x];
                        plane[y * wo + x] = to_f32((if slot == 0 { v.re } else { v.im }) * scale);
                    }
                }
                res.push((oi, plane, spectra.next()));
            }
        }
        res
    });
    let mut out = vec![0f32; d.o * ho * wo];
    let mut kernels: Vec<Option<Vec<Spec<T>>>> = (0..d.o).map(|_| None).collect();
    for (oi, plane, k) in parts.into_iter().flatten() {
        out[oi * ho * wo..(oi + 1) * ho * wo].copy_from_slice(&plane);
        kernels[oi] = k;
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
    // Each worker: its share of Σ_o Ĝ[o]·K̂[o,c] and its ∂kernel planes.
    let parts = over_pairs(d.o, |pairs| {
        let mut dkey_acc = vec![vec![Complex::<T>::new(T::zero(), T::zero()); n1 * n2]; d.c];
        let mut dker = Vec::new();
        for &o0 in pairs {
            let outs: Vec<usize> = (o0..(o0 + 2).min(d.o)).collect();
            let g_planes: Vec<Embed<T>> = outs
                .iter()
                .map(|&oi| Embed {
                    v: &grad[oi * ho * wo..(oi + 1) * ho * wo],
                    h: ho,
                    w: wo,
                    r0: 0,
                    c0: 0,
                })
                .collect();
            let g = plan.spectra(g_planes);
            for (slot, &oi) in outs.iter().enumerate() {
                let computed;
                let k = match &kept_kernels {
                    Some(all) => &all[oi],
                    None => {
                        computed = plan.spectra(kernel_planes(d, ker, oi));
                        &computed
                    }
                };
                for c in 0..d.c {
                    for ((a, kk), gg) in dkey_acc[c].iter_mut().zip(&k[c]).zip(&g[slot]) {
                        *a += gg * kk;
                    }
                }
            }
            // ∂kernel[oi, c] for every c, two (o, c) planes per inverse transform.
            let jobs: Vec<(usize, usize, usize)> = outs
                .iter()
                .enumerate()
                .flat_map(|(slot, &oi)| (0..d.c).map(move |c| (slot, oi, c)))
                .collect();
            for job in jobs.chunks(2) {
                let mut acc = vec![Complex::<T>::new(T::zero(), T::zero()); n1 * n2];
                for (j, &(slot, _, c)) in job.iter().enumerate() {
                    let unit = if j == 0 {
                        Complex::new(T::one(), T::zero())
                    } else {
                        Complex::new(T::zero(), T::one())
                    };
                    for ((a, ll), gg) in acc.iter_mut().zip(&l[c]).zip(&g[slot]) {
                        *a += unit * (ll * gg.conj());
                    }
                }
                plan.inverse_rows(&mut acc, 0, d.kh);
                for (j, &(_, oi, c)) in job.iter().enumerate() {
                    let mut plane = vec![0f32; kn];
                    for y in 0..d.kh {
                        for x in 0..d.kw {
                            let v = acc[y * n2 + x];
                            plane[y * d.kw + x] =
                                to_f32((if j == 0 { v.re } else { v.im }) * scale);
                        }
                    }
                    dker.push((oi * d.c + c, plane));
                }
            }
        }
        (dkey_acc, dker)
    });
    let mut dkey_spec = vec![vec![Complex::<T>::new(T::zero(), T::zero()); n1 * n2]; d.c];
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
    // ∂key: channels two per inverse, read in the un-padded window.
    let mut dkey = vec![0f32; d.c * d.h * d.w];
    let chans: Vec<usize> = (0..d.c).collect();
    for pair in chans.chunks(2) {
        let mut acc = vec![Complex::<T>::new(T::zero(), T::zero()); n1 * n2];
        for (j, &c) in pair.iter().enumerate() {
            let unit = if j == 0 {
                Complex::new(T::one(), T::zero())
            } else {
                Complex::new(T::zero(), T::one())
            };
            for (a, s) in acc.iter_mut().zip(&dkey_spec[c]) {
                *a += unit * s;
            }
        }
        plan.inverse_rows(&mut acc, d.pad, d.h);
        for (j, &c) in pair.iter().enumerate() {
            for y in 0..d.h {
                for x in 0..d.w {
                    let v = acc[(y + d.pad) * n2 + x + d.pad];
                    dkey[(c * d.h + y) * d.w + x] =
                        to_f32((if j == 0 { v.re } else { v.im }) * scale);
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
        assert_eq!((kept.key.len(), kept.kernels.len()), (d.c, d.o));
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
