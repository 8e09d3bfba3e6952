//! The `vla` command line: one binary, one subcommand per job. `train` is also its own binary
//! (`train --config configs/apa.toml`), equal to `vla train`.
use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "vla",
    version,
    about = "Tiny VLA policies on long-tail LIBERO data (paper: Beyond the Majority, APA)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Open a LIBERO task, reset, step, and report what the simulator returns.
    SimCheck(crate::cmd::sim_check::Args),
    /// Generate expert demonstrations in the official LIBERO HDF5 layout (resumable).
    Datagen(crate::cmd::datagen::Args),
    /// APA (paper §IV): graft tail objects into head-demo approach segments: `vla augment --config configs/apa.toml`.
    Augment(crate::cmd::augment::Args),
    /// Convert datasets: `vla convert --from libero-hdf5 DIR --to lerobot OUT` (LeRobot v3.0), or
    /// `--from lerobot DIR --to libero-hdf5 OUT` (HDF5 without simulator state).
    Convert(crate::cmd::convert::Args),
    /// Validate LIBERO-layout HDF5 files and print what they hold.
    Inspect(crate::cmd::inspect::Args),
    /// Run the scripted experts from official init states and print a per-task success table.
    ExpertCheck(crate::cmd::expert_check::Args),
    /// Train a policy: `vla train --config configs/lt.toml`.
    Train(crate::cmd::train::Args),
    /// Evaluate a policy closed-loop in LIBERO with the phase-wise failure analysis (resumable).
    Eval(crate::cmd::eval::Args),
    /// Pick a run's best checkpoint by sampled-layout rollouts; writes RUN/best (resumable).
    Select(crate::cmd::select::Args),
    /// Compare two evaluations: relative risk per phase (paper Eq. 5-6, Table 3) and Fig. 1.
    Compare(crate::cmd::compare::Args),
    /// Package a checkpoint as a shippable policy directory (models/...): weights, configs, stats, provenance.
    Export(crate::cmd::export::Args),
    /// Serve a policy over openpi's websocket + msgpack-numpy protocol (`openpi_client` connects as is).
    Serve(crate::cmd::serve::Args),
    /// Plot a run's training curves (loss, validation loss, accuracy, lr; selection success) as PNG.
    Plot(crate::cmd::plot::Args),
    /// The paper's Table 3, Fig. 1, 2 and 4 from named evaluations, beside the paper's values, with verdicts.
    Report(crate::cmd::report::Args),
    /// Run a campaign of experiments (configs/campaign/*.toml) step by step, here or on Ray.
    Campaign(crate::cmd::campaign::Args),
    /// Benchmark: loader batches/s vs training steps/s, and peak memory.
    BenchLoader(crate::cmd::bench_loader::Args),
    /// Serve one LIBERO environment over stdin/stdout (used by the worker pool; not for people).
    #[command(hide = true)]
    SimWorker,
}

pub fn main() -> ExitCode {
    no_hdf5_file_locks();
    crate::logging::init();
    dispatch(Cli::parse())
}

fn dispatch(cli: Cli) -> ExitCode {
    let r = match cli.cmd {
        Cmd::SimCheck(a) => crate::cmd::sim_check::run(a),
        Cmd::Datagen(a) => crate::cmd::datagen::run(a),
        Cmd::Augment(a) => crate::cmd::augment::run(a),
        Cmd::Convert(a) => crate::cmd::convert::run(a),
        Cmd::Inspect(a) => crate::cmd::inspect::run(a),
        Cmd::ExpertCheck(a) => crate::cmd::expert_check::run(a),
        Cmd::Train(a) => crate::cmd::train::run(a),
        Cmd::Eval(a) => crate::cmd::eval::run(a),
        Cmd::Select(a) => crate::cmd::select::run(a),
        Cmd::Compare(a) => crate::cmd::compare::run(a),
        Cmd::Export(a) => crate::cmd::export::run(a),
        Cmd::Serve(a) => crate::cmd::serve::run(a),
        Cmd::Plot(a) => crate::cmd::plot::run(a),
        Cmd::Report(a) => crate::cmd::report::run(a),
        Cmd::Campaign(a) => crate::cmd::campaign::run(a),
        Cmd::BenchLoader(a) => crate::cmd::bench_loader::run(a),
        Cmd::SimWorker => sim::serve_stdio().map_err(anyhow::Error::from),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Turns libhdf5's own file locks off for this process and its children (the sim workers' h5py
/// included), unless the user set `HDF5_USE_FILE_LOCKING`. libhdf5 opens files without
/// O_CLOEXEC and flocks them; a child spawned by another thread in the instant between an open
/// and our close-on-exec (`format::h5io::set_cloexec`) inherits the descriptor and keeps the lock
/// for its whole life, and every later open of that file then fails with "unable to lock file".
/// One writer per output is already ours to guarantee (`outlock.rs`, write-then-rename), so the
/// library's lock adds nothing but that failure. Called first in `main`, before any thread.
fn no_hdf5_file_locks() {
    if std::env::var_os("HDF5_USE_FILE_LOCKING").is_none() {
        std::env::set_var("HDF5_USE_FILE_LOCKING", "FALSE");
    }
}

/// Entry point of the `train` binary: `train ARGS` is `vla train ARGS`.
pub fn main_train() -> ExitCode {
    let mut args: Vec<std::ffi::OsString> = std::env::args_os().collect();
    args.insert(1, "train".into());
    args[0] = "vla".into();
    no_hdf5_file_locks();
    crate::logging::init();
    match Cli::try_parse_from(args) {
        Ok(cli) => dispatch(cli),
        Err(e) => e.exit(),
    }
}
