//! Per-thread scratch memory for the hand-written CPU kernels: the column matrices and partial
//! products a convolution needs only while it runs. One buffer per thread is kept and grown,
//! so a kernel does not allocate (and the OS does not fault in and zero) tens of MB per call.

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
