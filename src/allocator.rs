//! The process allocator's policy for tensors of up to tens of MB.
//!
//! A training step allocates and frees the same few hundred tensors of up to tens of MB every
//! time, and so does a full-size act(). glibc's default hands blocks above a sliding threshold straight to `mmap`/`munmap`, so
//! every step pays page faults and the kernel's zeroing of fresh pages (`clear_page`) for memory
//! it just returned. [`keep_freed_memory`] raises that threshold to its maximum (32 MiB) and stops
//! the heap from being trimmed, so freed blocks are reused by the next step instead.

/// Makes the allocator keep and reuse freed memory (glibc on Linux; elsewhere nothing). Call it
/// once, early (every `cliport` command does); it only changes where memory comes from, never a
/// result, and raises the peak RSS a little (a full-size act: 3.1–3.3 against 2.9 GiB). Returns whether the settings were applied.
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallopt only changes allocator parameters; it is safe to call at any time.
        unsafe {
            let a = libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
            let b = libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
            let c = libc::mallopt(libc::M_TOP_PAD, 64 << 20);
            a == 1 && b == 1 && c == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    #[test]
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn glibc_takes_the_settings() {
        assert!(super::keep_freed_memory());
    }
}
