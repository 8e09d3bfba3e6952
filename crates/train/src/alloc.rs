//! Allocator tuning shared by the `vla` and `train` binaries (each declares mimalloc as its
//! global allocator; this library does not, so tests keep the system allocator).

extern "C" {
    /// mimalloc's option setter (linked in by the `mimalloc` crate).
    fn mi_option_set(option: std::ffi::c_int, value: std::ffi::c_long);
}

/// Keeps freed pages instead of returning them to the OS after 10 ms (`mi_option_purge_delay`,
/// option 15, = -1), unless MIMALLOC_PURGE_DELAY is set: training steps free and re-allocate the
/// same buffers, and each page fault costs here (measured: 8% more samples per CPU-second).
pub fn keep_freed_pages() {
    if std::env::var_os("MIMALLOC_PURGE_DELAY").is_none() {
        // SAFETY: a plain option setter of the allocator linked into this binary.
        unsafe { mi_option_set(15, -1) };
    }
}
