//! `vla campaign run FILE`: a whole campaign of experiments (`configs/campaign/*.toml`,
//! `crate::campaign`) run step by step here, or as Ray tasks on a cluster with `--ray ADDRESS`.
//! `--dry-run` prints the plan — each step's command, whether its output is complete, partial
//! or missing — and the compute left. Every step is one run of an existing `vla` program as a
//! subprocess; a step whose output is complete is skipped, so a rerun continues where a stop
//! left off, and each attempt appends its wall time and machine to `STATE/timings.jsonl`.
//! `vla campaign step FILE NAME` runs one step of the plan (what each Ray task calls).
//! `--set KEY=VALUE` changes the file for one invocation (`crate::campaign::overrides`).
mod plan;
mod prepare;
mod ray;
mod records;
mod step;

use anyhow::Result;
use clap::Subcommand;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub cmd: Sub,
}

#[derive(Subcommand, Debug)]
pub enum Sub {
    /// Run (or continue) every step of a campaign file, or print the plan (--dry-run).
    Run(RunArgs),
    /// Run one step of a campaign, unless its output is complete (used by the Ray tasks).
    Step(StepArgs),
    /// Copy a campaign's files to commit into a directory (its `records` step).
    Records(records::RecordsArgs),
}

#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// The campaign file, e.g. configs/campaign/headline.toml.
    pub file: PathBuf,
    /// Print the plan, what is done and the compute estimate; run nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Run each step as a Ray task on the cluster at ADDRESS (`auto`, `HOST:6379`, or `local`
    /// for a Ray started inside the driver); needs scripts/setup_ray.sh. The working directory
    /// (the outputs) must be shared by every node.
    #[arg(long, value_name = "ADDRESS")]
    pub ray: Option<String>,
    /// Split every evaluation into N `vla eval --shard i/N` steps and a merge (default: each
    /// evaluation's `shards`).
    #[arg(long, value_name = "N")]
    pub eval_shards: Option<usize>,
    /// Change the file for this run: SECTION.KEY=VALUE (e.g. campaign.seeds=[0,1]) or
    /// SECTION.NAME.KEY=VALUE (e.g. evaluation.core.episodes=30); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

#[derive(clap::Args, Debug)]
pub struct StepArgs {
    pub file: PathBuf,
    /// The step's name, as the plan prints it (e.g. train:lt, eval:lt#1/2).
    pub name: String,
    #[arg(long, value_name = "N")]
    pub eval_shards: Option<usize>,
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

pub fn run(a: Args) -> Result<()> {
    match a.cmd {
        Sub::Run(r) => {
            let plan = plan::load(&r.file, r.eval_shards, &r.set)?;
            if r.dry_run {
                return plan::print(&plan);
            }
            prepare::restore(&plan)?;
            if let Some(address) = &r.ray {
                ray::run(&r.file, &plan, address, r.eval_shards, &r.set)
            } else {
                step::run_all(&plan)
            }
        }
        Sub::Step(s) => {
            let plan = plan::load(&s.file, s.eval_shards, &s.set)?;
            let st = plan.step(&s.name).ok_or_else(|| {
                anyhow::anyhow!("{}: the campaign has no step {:?} (see --dry-run)", s.file.display(), s.name)
            })?;
            step::run_one(&plan, st).map(|_| ())
        }
        Sub::Records(a) => records::run(&a),
    }
}
