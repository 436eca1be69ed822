//! Process-wide allocator settings for the long-running nodes.
//!
//! glibc's malloc serves a block of at least `M_MMAP_THRESHOLD` bytes with its own `mmap` and
//! unmaps it on free, but by default it raises that threshold to the size of each such block
//! freed (up to 32 MiB). Loading a model frees several weight-sized blocks (the file, the ONNX
//! proto, tract's unpacked tensors), so after the first one the threshold sits above the
//! weights' size and the rest come from the heap, where a free block below the top is never
//! given back: 15 MB of the 3 × 64 × 64 model's 31 MB of anonymous memory was such freed heap.
//! A fixed threshold turns the adjustment off. 1 MiB keeps the 520 KB cloud buffers, which are
//! allocated and freed ten times a second, in the heap (reused, no page faults) and sends
//! anything weight-sized to `mmap`.

/// Blocks at least this large are mapped on their own and unmapped when freed.
pub const MMAP_THRESHOLD_BYTES: usize = 1 << 20;

/// Fixes the allocator's mmap threshold at [`MMAP_THRESHOLD_BYTES`]. Call once, first thing in
/// `main`, before any large allocation. A no-op where the C library is not glibc.
pub fn return_large_blocks_to_the_os() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    #[allow(unsafe_code)]
    {
        // SAFETY: mallopt only sets a malloc tunable; it takes plain integers, touches no
        // memory of ours, and is thread-safe in glibc (it takes the arena locks).
        let ok = unsafe { libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES as i32) };
        debug_assert_eq!(ok, 1, "mallopt(M_MMAP_THRESHOLD) refused");
    }
}
