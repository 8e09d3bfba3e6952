//! `train --config FILE`: the same as `vla train --config FILE`.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

extern "C" {
    /// mimalloc's option setter (linked in by the `mimalloc` crate).
    fn mi_option_set(option: std::ffi::c_int, value: std::ffi::c_long);
}

/// Keeps freed pages instead of returning them to the OS after 10 ms (`mi_option_purge_delay`,
/// option 15, = -1), unless MIMALLOC_PURGE_DELAY is set: training steps free and re-allocate the
/// same buffers, and each page fault costs here (measured: 8% more samples per CPU-second).
fn keep_freed_pages() {
    if std::env::var_os("MIMALLOC_PURGE_DELAY").is_none() {
        // SAFETY: a plain option setter of the allocator linked into this binary.
        unsafe { mi_option_set(15, -1) };
    }
}

fn main() -> std::process::ExitCode {
    keep_freed_pages();
    train::cli::main_train()
}
