//! One module per `vla` subcommand.
pub mod augment;
pub mod bench_loader;
pub mod compare;
pub mod config_args;
pub mod convert;
pub mod datagen;
pub mod eval;
pub mod expert_check;
pub mod export;
pub mod inspect;
pub mod plot;
pub mod report;
pub mod select;
pub mod serve;
pub mod sim_check;
pub mod sim_flags;
pub mod train;
