//! The arithmetic of a forward pass, counted from the layer shapes: every convolution adds its
//! multiply-adds (`B·O·Ho·Wo·C·k·k`, whatever algorithm computes it) to a per-thread counter.
//! A stage reads the counter of the thread it runs on before and after, so two stages running
//! on two threads at once are counted apart. `cliport bench --stages model` divides these
//! counts by the stage times to report the GFLOP/s achieved.

use std::cell::Cell;

thread_local! {
    static MACS: Cell<u64> = const { Cell::new(0) };
}

/// Adds the multiply-adds of one convolution: input `[b, c, ·, ·]`, `o` output channels on an
/// `ho × wo` grid, a `k × k` kernel.
pub fn count_conv(b: usize, c: usize, o: usize, ho: usize, wo: usize, k: usize) {
    let n = (b * o * ho * wo) as u64 * (c * k * k) as u64;
    MACS.with(|m| m.set(m.get().wrapping_add(n)));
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
    }
}
