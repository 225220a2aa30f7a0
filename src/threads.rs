//! The number of threads each tensor operation uses, fixed once per process.
//!
//! candle asks for its thread count on every operation. When `RAYON_NUM_THREADS` is unset it
//! falls back to counting the physical cores, which on Linux re-reads `/proc/cpuinfo` each
//! time: measured on this 2-core machine, a `fast` training update took 0.46 s with the
//! variable unset and 0.22 s with `RAYON_NUM_THREADS=2`, the same thread count.
//! [`fix_op_threads`] sets the variable once, so every later lookup is a plain read.

/// The variable candle and rayon read.
pub const THREADS_ENV: &str = "RAYON_NUM_THREADS";

/// The variable that sizes candle's own pool for element-wise operations (its default is
/// [`THREADS_ENV`]).
pub const CANDLE_POOL_ENV: &str = "CANDLE_NUM_THREADS";

thread_local! {
    static KERNEL_THREADS: std::cell::Cell<Option<usize>> = const { std::cell::Cell::new(None) };
}

/// Threads one hand-written kernel call (convolution, resize) may use on this thread: the
/// process's per-operation count, unless [`with_kernel_threads`] narrowed it here.
pub fn kernel_threads() -> usize {
    KERNEL_THREADS
        .with(|k| k.get())
        .unwrap_or_else(candle_core::utils::get_num_threads)
        .clamp(1, 8)
}

/// The limit [`with_kernel_threads`] set on this thread, if any: work already split across
/// threads (a training shard), whose own helpers should not add more.
pub fn narrowed() -> Option<usize> {
    KERNEL_THREADS.with(|k| k.get())
}

/// Runs `f` with this thread's kernels limited to `n` threads (for work that is already split
/// across threads, such as the shards of a training batch).
pub fn with_kernel_threads<R>(n: usize, f: impl FnOnce() -> R) -> R {
    let before = KERNEL_THREADS.with(|k| k.replace(Some(n.max(1))));
    let r = f();
    KERNEL_THREADS.with(|k| k.set(before));
    r
}

/// Makes candle's element-wise operations run on the calling thread: its pool gets no worker
/// threads (which would otherwise spin-wait between operations, and serialise two threads that
/// both compute). For programs whose parallelism is their own: sharded training, an act()'s two
/// stream threads (every `cliport` command calls it). Call it
/// before any tensor work and before other threads exist (it writes the environment).
pub fn inline_elementwise_ops() {
    if std::env::var_os(CANDLE_POOL_ENV).is_none() {
        // SAFETY of the call: single-threaded at this point (the caller's contract).
        std::env::set_var(CANDLE_POOL_ENV, "1");
    }
}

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
