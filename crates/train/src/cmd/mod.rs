//! One module per `vla` subcommand.
pub mod bench_loader;
pub mod datagen;
pub mod expert_check;
pub mod inspect;
pub mod sim_check;
pub mod train;
