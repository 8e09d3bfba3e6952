//! `train --config FILE`: the same as `vla train --config FILE`.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    train::alloc::keep_freed_pages();
    train::cli::main_train()
}
