//! The one matrix product of the hand-written CPU kernels (the `gemm` crate candle itself
//! uses), on plain slices with explicit strides, and a process-wide count of the time spent in
//! it (`cliport bench --stages train` reports its share of a training step).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Instant;

static TIMING: AtomicBool = AtomicBool::new(false);
static NANOS: AtomicU64 = AtomicU64::new(0);
static FLOPS: AtomicU64 = AtomicU64::new(0);
static DIRECT_NANOS: AtomicU64 = AtomicU64::new(0);
static DIRECT_FLOPS: AtomicU64 = AtomicU64::new(0);

/// Time and multiply-adds of one kind of product kernel.
#[derive(Debug, Clone, Copy, Default)]
pub struct Spent {
    pub seconds: f64,
    pub macs: u64,
}

/// Starts counting the time and multiply-adds of [`sgemm`] and of the direct convolution
/// kernels ([`crate::nn::kernels::direct`]) from zero.
pub fn start_counting() {
    for a in [&NANOS, &FLOPS, &DIRECT_NANOS, &DIRECT_FLOPS] {
        a.store(0, Ordering::Relaxed);
    }
    TIMING.store(true, Ordering::Relaxed);
}

/// What [`sgemm`] and the direct kernels spent since [`start_counting`]; counting stops.
pub fn stop_counting() -> (Spent, Spent) {
    TIMING.store(false, Ordering::Relaxed);
    let spent = |n: &AtomicU64, f: &AtomicU64| Spent {
        seconds: n.load(Ordering::Relaxed) as f64 * 1e-9,
        macs: f.load(Ordering::Relaxed),
    };
    (spent(&NANOS, &FLOPS), spent(&DIRECT_NANOS, &DIRECT_FLOPS))
}

/// A clock for a direct kernel's call when counting is on ([`count_direct`] ends it).
pub(crate) fn direct_clock() -> Option<Instant> {
    TIMING.load(Ordering::Relaxed).then(Instant::now)
}

/// Adds a direct kernel's call, started at `t0`, of `macs` multiply-adds.
pub(crate) fn count_direct(t0: Option<Instant>, macs: usize) {
    if let Some(t0) = t0 {
        DIRECT_NANOS.fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
        DIRECT_FLOPS.fetch_add(macs as u64, Ordering::Relaxed);
    }
}

/// A row-major or strided view of an `rows × cols` matrix inside a slice.
#[derive(Clone, Copy)]
pub struct Mat<'a> {
    pub data: &'a [f32],
    pub rows: usize,
    pub cols: usize,
    /// Distance between rows and between columns, in elements.
    pub row_stride: usize,
    pub col_stride: usize,
}

impl<'a> Mat<'a> {
    /// A contiguous row-major matrix.
    pub fn rows(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// The transpose (no copy).
    pub fn t(self) -> Self {
        Self {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
        }
    }

    fn fits(&self) -> bool {
        self.rows == 0
            || self.cols == 0
            || (self.rows - 1) * self.row_stride + (self.cols - 1) * self.col_stride
                < self.data.len()
    }
}

/// `dst [m, n]` (row-major, `dst.len() ≥ m·n`) `= a × b` (`accumulate`: `+= a × b`), on up to
/// `threads` threads.
pub fn sgemm(dst: &mut [f32], a: Mat, b: Mat, accumulate: bool, threads: usize) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert!(b.rows == k, "sgemm: {m}×{k} times {}×{n}", b.rows);
    assert!(
        dst.len() >= m * n && a.fits() && b.fits(),
        "sgemm: slice too short"
    );
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst[..m * n].fill(0.0);
        }
        return;
    }
    let timing = TIMING.load(Ordering::Relaxed);
    let t0 = timing.then(Instant::now);
    let par = if threads > 1 && m * n * k >= 1 << 18 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: every index the product touches is inside the slices (checked above: the last
    // element of each view is in bounds, strides are non-negative), `dst` does not alias `a` or
    // `b` (it is borrowed mutably), and f32 is a type gemm supports.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a.col_stride as isize,
            a.row_stride as isize,
            b.data.as_ptr(),
            b.col_stride as isize,
            b.row_stride as isize,
            1.0f32,
            1.0f32,
            false,
            false,
            false,
            par,
        );
    }
    if let Some(t0) = t0 {
        NANOS.fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
        FLOPS.fetch_add((m * n * k) as u64, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn products_with_transposes_and_accumulation() {
        // a [2, 3], b [3, 2]
        let a = [1f32, 2.0, 3.0, 4.0, 5.0, 6.0];
        let b = [7f32, 8.0, 9.0, 10.0, 11.0, 12.0];
        let mut c = [0f32; 4];
        sgemm(&mut c, Mat::rows(&a, 2, 3), Mat::rows(&b, 3, 2), false, 1);
        assert_eq!(c, [58.0, 64.0, 139.0, 154.0]);
        sgemm(&mut c, Mat::rows(&a, 2, 3), Mat::rows(&b, 3, 2), true, 1);
        assert_eq!(c, [116.0, 128.0, 278.0, 308.0]);
        // aᵀ [3, 2] × a [2, 3] = [3, 3]
        let mut d = [0f32; 9];
        sgemm(
            &mut d,
            Mat::rows(&a, 2, 3).t(),
            Mat::rows(&a, 2, 3),
            false,
            2,
        );
        assert_eq!(d, [17.0, 22.0, 27.0, 22.0, 29.0, 36.0, 27.0, 36.0, 45.0]);
    }
}
