//! `vla bench-loader --config FILE`: the loader alone (batches/s) against training steps/s on the
//! same config, and the process's peak memory — the loader must stay well ahead of training
//! (target ≥ 10x) without holding the dataset in memory. The loader runs as training runs it:
//! wrist frames with `model.use_wrist`, chunks of `model.chunk` actions, `[data]` augmentation.
use anyhow::Result;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub config: super::config_args::ConfigArgs,
    /// Batches drawn from the loader alone.
    #[arg(long, default_value_t = 200)]
    pub batches: usize,
    /// Training steps timed.
    #[arg(long, default_value_t = 20)]
    pub steps: usize,
}

fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

pub fn run(a: Args) -> Result<()> {
    let cfg = a.config.load()?;
    model::configure_threads(None, Some(1));
    let t = Instant::now();
    let s = crate::trainer::setup::prepare(&cfg, None)?;
    println!(
        "setup {:.1} s: {} demos, {} frames; peak RSS so far {:.0} MiB",
        t.elapsed().as_secs_f64(),
        s.set.demos.len(),
        s.set.total_frames(),
        peak_rss_mib()
    );
    let opts = crate::trainer::setup::loader_options(&cfg, &s.files.model_config);
    let loader = data::loader::Loader::start(s.set.clone(), s.stream.clone(), opts)?;
    let _ = loader.next_batch()?;
    let t = Instant::now();
    for _ in 0..a.batches {
        loader.next_batch()?;
    }
    let loader_bps = a.batches as f64 / t.elapsed().as_secs_f64();
    drop(loader);
    let loader = data::loader::Loader::start(s.set.clone(), s.stream, opts)?;
    let at = model::ActionTokenizer::new(s.files.action_stats.clone())?;
    let vars: Vec<(String, candle_core::Var)> = s
        .varmap
        .data()
        .lock()
        .map_err(|_| anyhow::anyhow!("poisoned"))?
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let p = crate::trainer::optim::AdamWParams {
        beta1: cfg.optim.beta1,
        beta2: cfg.optim.beta2,
        eps: cfg.optim.eps,
        weight_decay: cfg.optim.weight_decay,
    };
    let mut opt = crate::trainer::optim::AdamW::new(vars, p)?;
    let mut step = || -> Result<()> {
        let raw = loader.next_batch()?;
        let b = crate::trainer::to_batch(&raw, &s.text, &at, &s.files.model_config, s.files.proprio_stats.as_ref())?;
        model::in_pool(|| -> Result<()> {
            let (loss, _) = s.model.loss_with(cfg.train.engine, &b, true)?;
            let g = loss.backward()?;
            opt.step(&g, cfg.optim.lr, 1.0)
        })
    };
    step()?;
    let t = Instant::now();
    for _ in 0..a.steps {
        step()?;
    }
    let train_sps = a.steps as f64 / t.elapsed().as_secs_f64();
    println!("machine load: {}", std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim());
    println!(
        "loader alone: {loader_bps:.1} batches/s ({:.0} samples/s) at batch {}",
        loader_bps * cfg.train.batch_size as f64,
        cfg.train.batch_size
    );
    println!("training: {train_sps:.2} steps/s ({:.0} samples/s)", train_sps * cfg.train.batch_size as f64);
    println!("peak RSS: {:.0} MiB", peak_rss_mib());
    println!("loader/training ratio: {:.1}", loader_bps / train_sps);
    Ok(())
}
