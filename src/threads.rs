//! The number of threads each tensor operation uses, fixed once per process.
//!
//! candle asks for its thread count on every operation. When `RAYON_NUM_THREADS` is unset it
//! falls back to counting the physical cores, which on Linux re-reads `/proc/cpuinfo` each
//! time: measured on this 2-core machine, a `fast` training update took 0.46 s with the
//! variable unset and 0.22 s with `RAYON_NUM_THREADS=2`, the same thread count.
//! [`fix_op_threads`] sets the variable once, so every later lookup is a plain read.

/// The variable candle and rayon read.
pub const THREADS_ENV: &str = "RAYON_NUM_THREADS";

/// Sets the per-operation thread count to `preferred`, or every available core, unless the
/// process already has one (`RAYON_NUM_THREADS`). Returns the count in force. Call it before
/// any tensor work and before other threads exist (it writes the environment).
pub fn fix_op_threads(preferred: Option<usize>) -> usize {
    if let Some(n) = std::env::var(THREADS_ENV)
        .ok()
        .and_then(|s| s.parse::<usize>().ok())
        .filter(|&n| n > 0)
    {
        return n;
    }
    let n = preferred.filter(|&n| n > 0).unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    // SAFETY of the call: single-threaded at this point (the caller's contract); Rust 2021
    // keeps `set_var` safe to call.
    std::env::set_var(THREADS_ENV, n.to_string());
    n
}
