//! Benchmark of the evaluation's policy step without the simulator: frame resize (the loader's
//! box filter), tensor conversion, one query of the model (the K actions of a chunk, K x 7 action
//! tokens) and de-tokenisation, on a checkpoint, batch 1 — what `vla eval` pays per query (with
//! `--action-horizon H` a query serves H env steps; with `--ensemble` every step queries). Run it next
//! to `vla eval`'s own figures (policy ms/step measured inside the loop, environment ms/step and
//! steps/s), which include contention with the simulator workers.
//!
//! `cargo run --release -p train --example bench_eval_policy -- CHECKPOINT [RENDER_SIZE] [STEPS] [THREADS]`
use std::path::PathBuf;
use std::time::Instant;
use train::eval::policy::PolicySource;
use train::eval::vla_policy::VlaSource;

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(ckpt) = args.first() else {
        anyhow::bail!("usage: bench_eval_policy CHECKPOINT [RENDER_SIZE=128] [STEPS=200] [THREADS]");
    };
    let render: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(128);
    let steps: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(200);
    let threads = model::configure_threads(args.get(3).map(|s| s.parse()).transpose()?, Some(1));
    let dir = train::rundir::resolve_checkpoint(&PathBuf::from(ckpt))?;
    let task = &data::tasks::CORE_TASKS[0].task;
    // With the checkpoint's own chunk execution (e.g. median decoding), as `vla eval` loads it.
    let section = VlaSource::load(&dir, &[task])?.run_config().eval.clone();
    let (src, exec) = train::cmd::eval::defaults::load_policy(&dir, &[task], &section, &Default::default())?;
    let prompt = src.prompt(&task.id()).cloned().ok_or_else(|| anyhow::anyhow!("no prompt"))?;
    let mut obs =
        sim::Observation { image_size: render, agentview: vec![0; render * render * 3], ..Default::default() };
    if src.needs_wrist() {
        obs.wrist = Some(vec![0; render * render * 3]);
    }
    let mut times = Vec::with_capacity(steps);
    for i in 0..steps + 10 {
        // A different frame each step, so nothing is cached by accident.
        for (j, p) in obs.agentview.iter_mut().enumerate() {
            *p = ((i * 31 + j * 7) % 256) as u8;
        }
        obs.ee_pos = [0.01 * i as f64, 0.0, 1.0];
        let t = Instant::now();
        let a = src.predict_chunk(&prompt, &obs)?;
        if i >= 10 {
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        std::hint::black_box(a);
    }
    times.sort_by(f64::total_cmp);
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    let q = |f: f64| times[((times.len() - 1) as f64 * f).round() as usize];
    let c = src.config();
    println!(
        "policy query ({}, {} px model, {} px render, {} parameters, width {}, {} layers, {threads} threads): mean {mean:.2} ms, p50 {:.2}, p90 {:.2}, p99 {:.2}, max {:.2} over {steps} queries; load {}",
        exec.describe(),
        c.image_size,
        render,
        c.num_params(),
        c.width,
        c.layers,
        q(0.5),
        q(0.9),
        q(0.99),
        q(1.0),
        std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim()
    );
    Ok(())
}
