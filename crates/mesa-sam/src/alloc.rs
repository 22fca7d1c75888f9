//! glibc allocator settings for inference: keep freed memory for reuse.
//!
//! The decoder and encoder allocate and free tens-of-megabyte temporaries per prompt chunk.
//! glibc's defaults give such blocks back to the kernel (mmap above the dynamic threshold,
//! trimming of the heap top), and the kernel zero-fills every page again on first touch: on
//! the 2-core CPU this was ~15 % of a fast-mode generation's time (system time 2.0 s → 0.4 s,
//! wall 6.1 s → 5.3 s on a 640×480 image, 1 thread; docs/sam.md).

/// Makes glibc keep freed memory in the process instead of returning it to the kernel
/// (`mallopt`: no trimming of the heap top, a 256 MB top pad, the largest mmap threshold
/// glibc accepts), so the temporaries of every decoder chunk reuse pages already touched.
/// Process-wide; [`crate::SamSegmenter::load`] calls it. Does nothing off glibc.
pub fn retain_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        use std::os::raw::c_int;
        extern "C" {
            fn mallopt(param: c_int, value: c_int) -> c_int;
        }
        const M_TRIM_THRESHOLD: c_int = -1;
        const M_TOP_PAD: c_int = -2;
        const M_MMAP_THRESHOLD: c_int = -3;
        // SAFETY: `mallopt` only changes allocator parameters; glibc rejects values it cannot
        // use (the mmap threshold is capped at 32 MB on 64-bit, which then applies).
        unsafe {
            mallopt(M_TRIM_THRESHOLD, c_int::MAX);
            mallopt(M_TOP_PAD, 256 << 20);
            if mallopt(M_MMAP_THRESHOLD, c_int::MAX) == 0 {
                mallopt(M_MMAP_THRESHOLD, 32 << 20);
            }
        }
    }
}
