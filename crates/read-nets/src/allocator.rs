//! The process's allocator, tuned for tensors that are freed and allocated again each step.
//!
//! candle allocates every result as a fresh `Vec`. Under glibc's defaults a large block
//! is mapped from the kernel and unmapped when freed, and the top of the heap is given back
//! once more than 128 KiB of it is free, so a training step faults in, zeroes and returns
//! the same pages every time: 17 % of a `small` reverse-network step's `perf` samples were
//! page faults (docs/performance.md, "The allocator").

/// Blocks above this many bytes are still mapped (and returned when freed): the largest
/// threshold glibc accepts on 64-bit targets.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const MMAP_THRESHOLD: i32 = 32 << 20;

/// Free memory at the top of the heap is returned to the kernel above this many bytes.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const TRIM_THRESHOLD: i32 = 1 << 30;

/// Environment variables through which a caller sets glibc's allocator itself.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const CALLER_SETTINGS: [&str; 4] =
    ["MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_", "MALLOC_MMAP_MAX_"];

/// Keeps freed memory in the process for the next allocations: glibc serves blocks up to
/// 32 MiB from its heap and returns free heap memory to the kernel only above 1 GiB. A
/// `small` reverse-network training step gets about 1.25x faster (docs/performance.md);
/// the peak memory of a process is unchanged, but memory it has freed stays mapped.
///
/// Process-wide, so the binaries call it (read-cli and xtask at start, the Python module
/// when imported), never the library itself. Does nothing, and returns false, where the
/// caller has set the allocator through its environment (`MALLOC_MMAP_THRESHOLD_`,
/// `MALLOC_TRIM_THRESHOLD_`, `MALLOC_TOP_PAD_`, `MALLOC_MMAP_MAX_` or a `glibc.malloc`
/// tunable) and on targets other than Linux with glibc. Returns true once the settings
/// are in place.
pub fn retain_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let tunables = std::env::var("GLIBC_TUNABLES").unwrap_or_default();
        if CALLER_SETTINGS.iter().any(|v| std::env::var_os(v).is_some())
            || tunables.contains("glibc.malloc.")
        {
            return false;
        }
        // SAFETY: `mallopt` takes the allocator's own lock; the values are in its range.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
                && libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}
