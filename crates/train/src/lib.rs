//! The training side of the project: configs, the training loop, checkpoints, closed-loop
//! evaluation, the paper's tables and figures from evaluations (`report`) and the `vla` /
//! `train` command-line programs.
pub mod alloc;
pub mod cli;
pub mod cmd;
pub mod config;
pub mod eval;
pub mod layouts;
pub mod logging;
pub mod outlock;
pub mod outputs;
pub mod progress;
pub mod report;
pub mod rundir;
pub mod schedule;
pub mod serve;
pub mod trainer;
