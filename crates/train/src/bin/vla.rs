//! `vla`: the project's command-line program (subcommands in `train::cli`).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    train::alloc::keep_freed_pages();
    train::cli::main()
}
