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
    }
}
