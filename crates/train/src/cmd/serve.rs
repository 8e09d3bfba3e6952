//! `vla serve`: a checkpoint or exported policy behind openpi's websocket + msgpack-numpy
//! protocol (`crate::serve`), for openpi's `WebsocketClientPolicy`, a LIBERO or robot control
//! loop in Python, or anything else that speaks it.
use crate::serve::{serve, Settings};
use anyhow::{Context, Result};
use policy::{Orientation, Session};
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Policy directory (`vla export` output or a checkpoint), a run directory (its `last`), or a
    /// run's `last` / `best` file.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Port (0: any free port; the address is printed once the server accepts connections).
    #[arg(long, default_value_t = 8000)]
    pub port: u16,
    /// Interface to listen on.
    #[arg(long, default_value = "0.0.0.0")]
    pub host: String,
    /// Requests that may wait for inference; a request beyond them is refused with a message.
    #[arg(long, default_value_t = 8)]
    pub queue: usize,
    /// Inference threads taking requests off the queue (each query is batch 1).
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// Threads of the model's matrix products (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// How the frames of a request are oriented: `raw` (as LIBERO's environments render them,
    /// upside down) or `upright` (flipped on both axes already, as openpi's LIBERO client does).
    #[arg(long, default_value = "raw")]
    pub images: String,
}

pub fn run(a: Args) -> Result<()> {
    let orientation: Orientation = a.images.parse()?;
    let threads = model::configure_threads(a.threads, Some(1));
    let session = Session::load(&a.checkpoint).with_context(|| format!("loading {}", a.checkpoint.display()))?;
    let addr: SocketAddr = format!("{}:{}", a.host, a.port)
        .parse()
        .with_context(|| format!("--host {} --port {} is not a socket address", a.host, a.port))?;
    let settings = Settings { addr, queue: a.queue, workers: a.workers, orientation };
    tracing::info!(
        "policy {} ({}, {} images, {threads} threads, {} inference threads, queue {})",
        session.loaded().dir.display(),
        session.execution().describe(),
        orientation.name(),
        a.workers,
        a.queue
    );
    serve(session, &settings, |bound| {
        println!("listening on ws://{bound} (health: http://{bound}/healthz)");
        let _ = std::io::stdout().flush();
    })
}
