//! The C allocator's settings for the network passes' buffers.
//!
//! A TD3 update allocates and frees the same buffers every time: weight
//! gradients (a compact critic's 292 kB, the image critic's 3.7 MB),
//! candle's gradient sums and loss tensors. glibc's malloc serves blocks
//! over its mmap threshold (128 kB, raised as such blocks are freed) with
//! fresh pages and returns heap tops over its trim threshold to the
//! kernel, so every update page-faulted and zeroed its buffers anew
//! (measured on the compact update: 300 000 to 480 000 minor faults in
//! 3 000 updates, a sixth of the process's CPU time in the kernel; with
//! [`keep_freed_memory`], 3 600).

/// The largest block glibc still allocates from its heap: its maximum
/// mmap threshold on 64-bit (`DEFAULT_MMAP_THRESHOLD_MAX`, 32 MiB).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const MMAP_THRESHOLD_BYTES: libc::c_int = 32 << 20;

/// Free memory at the heap's top that stays with the process: room for
/// an image update's transient buffers (tens of MB) several times over.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const TRIM_THRESHOLD_BYTES: libc::c_int = 512 << 20;

/// Keeps freed blocks of up to 32 MiB for reuse instead of handing them
/// back to the kernel (glibc; a no-op returning `false` elsewhere).
/// Returns whether both settings took. Process-wide: call it once, before
/// training starts.
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallopt only changes malloc's parameters, under malloc's
        // own lock; both are documented parameters with in-range values.
        let (a, b) = unsafe {
            (
                libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES),
                libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES),
            )
        };
        a == 1 && b == 1
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}
