//! Memory for the hand-written CPU kernels:
//!
//! * per-thread scratch: the column matrices and partial products a convolution needs only
//!   while it runs. One buffer per thread is kept and grown, so a kernel does not allocate
//!   (and the OS does not fault in and zero) tens of MB per call;
//! * `output_buffer`: a kernel's result vector, not zero-filled first when the kernel writes
//!   every value of it anyway.

use std::cell::RefCell;

thread_local! {
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` with this thread's scratch buffer of at least `n` elements (contents unspecified:
/// whatever the last user left). A nested call on the same thread gets a fresh buffer of its
/// own instead of the borrowed one.
pub fn with_scratch<R>(n: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    SCRATCH.with(|c| match c.try_borrow_mut() {
        Ok(mut buf) => {
            if buf.len() < n {
                buf.resize(n, 0.0);
            }
            f(&mut buf[..n])
        }
        Err(_) => f(&mut vec![0f32; n]),
    })
}

/// A vector of `n` values for a kernel that writes every one of them before anything reads
/// it, without the zero fill `vec![0.0; n]` spends a pass over memory on. In debug builds and
/// unit tests the values start as NaN, so that a value left unwritten shows up in the results.
///
/// # Safety
/// In release builds the values are uninitialised memory: the caller must write every element
/// before any element is read (or the vector is handed to anything that may read it). Crate
/// internal: only the kernels whose loops provably write all of their output call it.
pub(crate) unsafe fn output_buffer(n: usize) -> Vec<f32> {
    if cfg!(any(test, debug_assertions)) {
        return vec![f32::NAN; n];
    }
    let mut v = Vec::with_capacity(n);
    // SAFETY: the capacity is `n`, and f32 has no invalid bit patterns nor drop glue; the
    // caller's contract (every value written before any is read) is the one candle's own
    // `alloc_uninit` has.
    #[allow(clippy::uninit_vec)]
    unsafe {
        v.set_len(n)
    };
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_buffer_is_reused_and_nesting_is_safe() {
        let p1 = with_scratch(1000, |b| {
            b[999] = 7.0;
            b.as_ptr() as usize
        });
        let (p2, seen) = with_scratch(10, |b| (b.as_ptr() as usize, b.len()));
        assert_eq!((p1, seen), (p2, 10));
        let inner = with_scratch(8, |outer| {
            outer[0] = 1.0;
            with_scratch(8, |inner| !std::ptr::eq(inner.as_ptr(), outer.as_ptr()))
        });
        assert!(inner);
    }
}
