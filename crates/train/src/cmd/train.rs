//! `vla train --config FILE [--set section.key=value ...] [--resume]` (also the `train` binary).
use anyhow::Result;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub config: super::config_args::ConfigArgs,
    /// Continue the run in train.out from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
}

pub fn run(a: Args) -> Result<()> {
    let cfg = a.config.load()?;
    let s = crate::trainer::run(&cfg, a.resume)?;
    if s.already_complete {
        println!(
            "{} is already trained to step {} of {} (last loss {:.4}); nothing to train. Checkpoint {}",
            s.out.display(),
            s.steps,
            s.steps,
            s.last_loss,
            s.last_checkpoint.display()
        );
        return Ok(());
    }
    println!(
        "trained {}: {} steps, last loss {:.4}, {:.0} samples/s; checkpoint {}",
        s.out.display(),
        s.steps,
        s.last_loss,
        s.samples_per_s,
        s.last_checkpoint.display()
    );
    Ok(())
}
