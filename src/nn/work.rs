//! The arithmetic of a forward pass, counted from the layer shapes: every convolution adds its
//! multiply-adds (`B·O·Ho·Wo·C·k·k`, whatever algorithm computes it) to a per-thread counter,
//! and to a second one the multiply-adds its algorithm actually computes (fewer for Winograd:
//! [`crate::nn::plan::ConvShape::macs_computed`]). A stage reads the counters of the thread it
//! runs on before and after, so two stages running on two threads at once are counted apart.
//! `cliport bench --stages model` divides these counts by the stage times to report the
//! effective GFLOP/s (shape's work per second) and the computed ones.

use std::cell::Cell;

thread_local! {
    static MACS: Cell<u64> = const { Cell::new(0) };
    static COMPUTED: Cell<u64> = const { Cell::new(0) };
}

/// Multiply-adds of some work: what the layer shapes imply, and what the algorithms computed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Work {
    pub implied: u64,
    pub computed: u64,
}

/// Adds a convolution planned as `algorithm`: its shape's multiply-adds, and those the
/// algorithm computes.
pub fn count_planned(shape: crate::nn::plan::ConvShape, algorithm: crate::nn::plan::Algorithm) {
    MACS.with(|m| m.set(m.get().wrapping_add(shape.macs())));
    COMPUTED.with(|m| m.set(m.get().wrapping_add(shape.macs_computed(algorithm))));
}

/// [`Work`] `f` counts on this thread, with its result.
pub fn counted_work<R>(f: impl FnOnce() -> R) -> (R, Work) {
    let (m0, c0) = (macs_on_this_thread(), COMPUTED.with(|c| c.get()));
    let r = f();
    let work = Work {
        implied: macs_on_this_thread().wrapping_sub(m0),
        computed: COMPUTED.with(|c| c.get()).wrapping_sub(c0),
    };
    (r, work)
}

/// Adds the multiply-adds of one convolution: input `[b, c, ·, ·]`, `o` output channels on an
/// `ho × wo` grid, a `k × k` kernel.
pub fn count_conv(b: usize, c: usize, o: usize, ho: usize, wo: usize, k: usize) {
    let n = (b * o * ho * wo) as u64 * (c * k * k) as u64;
    MACS.with(|m| m.set(m.get().wrapping_add(n)));
    COMPUTED.with(|m| m.set(m.get().wrapping_add(n)));
}

/// As [`count_conv`] for input `[b, c, h, w]` at stride `s` and zero padding `p` (nothing for a
/// kernel that does not fit).
pub fn count_conv_on(input: (usize, usize, usize, usize), o: usize, k: usize, s: usize, p: usize) {
    let (b, c, h, w) = input;
    if s > 0 && h + 2 * p >= k && w + 2 * p >= k {
        count_conv(b, c, o, (h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1, k);
    }
}

/// Multiply-adds counted on this thread so far (a running total: take differences).
pub fn macs_on_this_thread() -> u64 {
    MACS.with(|m| m.get())
}

/// Multiply-adds `f` counts on this thread, with its result.
pub fn counted<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let before = macs_on_this_thread();
    let r = f();
    (r, macs_on_this_thread().wrapping_sub(before))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threads_count_apart() {
        let ((), here) = counted(|| count_conv(2, 3, 4, 5, 6, 3));
        assert_eq!(here, 2 * 4 * 5 * 6 * 3 * 9);
        let there = std::thread::spawn(|| counted(|| count_conv(1, 1, 1, 1, 1, 1)).1)
            .join()
            .unwrap();
        assert_eq!(there, 1);
        let ((), none) = counted(|| ());
        assert_eq!(none, 0);
        let shape = crate::nn::plan::ConvShape {
            b: 1,
            c: 64,
            h: 8,
            w: 8,
            o: 64,
            k: 3,
            s: 1,
            p: 1,
        };
        let ((), w) = counted_work(|| {
            count_planned(shape, crate::nn::plan::Algorithm::Winograd(4));
            count_conv(1, 1, 1, 1, 1, 1);
        });
        assert_eq!(w.implied, shape.macs() + 1);
        assert_eq!(w.computed, 4 * 36 * 64 * 64 + 1);
    }
}
