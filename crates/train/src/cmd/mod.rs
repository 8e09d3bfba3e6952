//! One module per `vla` subcommand.
pub mod sim_check;
