//! `--config FILE [--set section.key=value ...]`: the experiment config a subcommand runs
//! (`vla train`, `vla augment`, `vla bench-loader`), one definition for all of them.
use anyhow::{Context, Result};
use std::path::PathBuf;

#[derive(clap::Args, Debug, Clone)]
pub struct ConfigArgs {
    /// Experiment config (TOML), e.g. configs/apa.toml (`vla augment` needs its [apa] section
    /// and data.augmented).
    #[arg(long = "config", value_name = "FILE")]
    pub path: PathBuf,
    /// Override a config value, e.g. --set train.steps=200 (repeatable).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub set: Vec<String>,
}

impl ConfigArgs {
    /// The config as written, with the overrides applied and validated.
    pub fn load(&self) -> Result<crate::config::Config> {
        crate::config::Config::load(&self.path, &self.set).with_context(|| format!("loading {}", self.path.display()))
    }
}
