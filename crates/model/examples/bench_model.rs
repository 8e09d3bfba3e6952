//! Benchmark of the presets: parameters, FLOPs, batch-1 chunk-prediction latency (`Vla::predict`:
//! ms per predicted chunk of `chunk` actions = `chunk * 7` tokens; one forward pass with parallel
//! decoding, KV-cached greedy steps otherwise) and training throughput (batch 32, AdamW, samples/s).
//! `scripts/bench_train.sh` runs it back to back with the PyTorch reference of the same model
//! (`scripts/bench/torch_vla.py`) and parses its `CANDLE_RESULT` lines.
//!
//! `cargo run --release -p model --example bench_model [tiny|small|libero128 ...] [--train-steps N]
//! [--infer-calls N] [--batch B] [--layers]` (`--train-steps 0`: inference only; `--table`: the
//! parameter/FLOP table only; `--config-json PRESET`: print the preset's `VlaConfig` as JSON, which
//! bench_train.sh hands to torch_vla.py; `--layers`: train through the Candle layer graph instead
//! of the engine, for comparison). Threads: `model::configure_threads` (RAYON_NUM_THREADS, else one per
//! core: 2 here); Candle's elementwise ops on the calling thread. Each step runs in `in_pool`.
//! The optimiser is `model::AdamW` (fused, in place; PyTorch's default hyper-parameters).
//! mimalloc's purge delay is set to -1 (keep freed pages) unless MIMALLOC_PURGE_DELAY is set.

use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use model::{count_params, seeded_var_builder, AdamW, AdamWConfig, Batch, Vla, VlaConfig, PROPRIO_DIM};
use rand::{Rng, SeedableRng};
use std::time::Instant;

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

extern "C" {
    /// mimalloc's option setter (linked in by the `mimalloc` crate).
    fn mi_option_set(option: std::ffi::c_int, value: std::ffi::c_long);
}
/// `mi_option_purge_delay` in mimalloc's `mi_option_e`.
const MI_OPTION_PURGE_DELAY: std::ffi::c_int = 15;

const TEXT_LEN: usize = 16;

fn batch(cfg: &VlaConfig, b: usize, seed: u64) -> Batch {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let dev = Device::Cpu;
    let s = cfg.image_size;
    let mut img =
        || Tensor::from_vec((0..b * 3 * s * s).map(|_| rng.random::<f32>()).collect::<Vec<_>>(), (b, 3, s, s), &dev);
    let images = img().unwrap();
    let wrist = if cfg.use_wrist { Some(img().unwrap()) } else { None };
    let proprio = cfg.use_proprio.then(|| Tensor::zeros((b, PROPRIO_DIM), candle_core::DType::F32, &dev).unwrap());
    let ids: Vec<u32> = (0..b * TEXT_LEN).map(|i| 2 + (i as u32 * 7919) % (cfg.text_vocab_size as u32 - 2)).collect();
    let s_tok = cfg.action_tokens();
    let acts: Vec<u32> = (0..b * s_tok).map(|i| (i as u32 * 104_729) % 256).collect();
    Batch {
        images,
        wrist,
        proprio,
        text_ids: Tensor::from_vec(ids, (b, TEXT_LEN), &dev).unwrap(),
        text_len: vec![TEXT_LEN; b],
        action_tokens: Tensor::from_vec(acts, (b, s_tok), &dev).unwrap(),
    }
}

/// User + system CPU seconds of this process so far (Linux /proc/self/stat, 100 ticks/s).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let tick = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim().to_string()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

struct Opts {
    train_steps: usize,
    infer_calls: usize,
    batch: usize,
    layers: bool,
}

fn bench(name: &str, cfg: &VlaConfig, o: &Opts) -> candle_core::Result<()> {
    let vm = VarMap::new();
    let model = Vla::new(cfg, seeded_var_builder(&vm, 0))?;
    let n = count_params(&vm);
    let flops = cfg.flops_per_sample_at(TEXT_LEN);
    let s_tok = cfg.action_tokens();
    let mode = if cfg.parallel_decoding { "parallel" } else { "autoregressive" };
    println!(
        "== candle {name}: {n} parameters ({:.2} M; num_params() {}), {:.1} MFLOP forward / sample at {TEXT_LEN} text tokens, sequence {} tokens (chunk {}, {s_tok} action tokens, {mode})",
        n as f64 / 1e6,
        cfg.num_params(),
        flops as f64 / 1e6,
        cfg.prefix_len() + TEXT_LEN + s_tok,
        cfg.chunk
    );
    if n != cfg.num_params() {
        println!("WARNING: VarMap holds {n} parameters but VlaConfig::num_params() says {}", cfg.num_params());
    }
    println!("CANDLE_RESULT preset={name} params={n}");
    println!("load before: {}", loadavg());

    // Batch-1 chunk prediction (`Vla::predict`, as `vla eval` calls it).
    let one = batch(cfg, 1, 1);
    let predict = || model.predict(&one.images, one.wrist.as_ref(), one.proprio.as_ref(), &one.text_ids, &one.text_len);
    for _ in 0..5 {
        let chunk = predict()?;
        assert_eq!(chunk[0].len(), cfg.chunk, "predict returned {} actions for chunk {}", chunk[0].len(), cfg.chunk);
    }
    let mut lat = Vec::new();
    for _ in 0..o.infer_calls.max(1) {
        let t = Instant::now();
        model::in_pool(predict)?;
        lat.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let mean = lat.iter().sum::<f64>() / lat.len() as f64;
    let med = median(lat);
    let how = if cfg.parallel_decoding { "one forward".to_string() } else { format!("{s_tok} greedy steps, KV cache") };
    println!("inference batch 1: median {med:.2} ms, mean {mean:.2} ms per chunk of {} action(s) ({how})", cfg.chunk);
    println!("CANDLE_RESULT infer_ms={med:.3}");
    if o.train_steps == 0 {
        println!("load after: {}", loadavg());
        return Ok(());
    }

    // Training.
    let bs = o.batch;
    let b = batch(cfg, bs, 2);
    let mut opt = AdamW::new(vm.all_vars(), AdamWConfig::default())?;
    let loss_of = |b: &Batch| if o.layers { model.loss_layers(b, true) } else { model.loss(b, true) };
    for _ in 0..3 {
        let (loss, _) = model::in_pool(|| loss_of(&b))?;
        let grads = model::in_pool(|| loss.backward())?;
        opt.step(&grads, 1e-4, 1.0)?;
    }
    let (mut tf, mut tb, mut to) = (0.0, 0.0, 0.0);
    let mut last = 0f32;
    let cpu0 = cpu_seconds();
    let start = Instant::now();
    for _ in 0..o.train_steps {
        let (t0, t1, t2, t3, l) = model::in_pool(|| -> candle_core::Result<_> {
            let t0 = Instant::now();
            let (loss, _) = loss_of(&b)?;
            let t1 = Instant::now();
            let grads = loss.backward()?;
            let t2 = Instant::now();
            opt.step(&grads, 1e-4, 1.0)?;
            Ok((t0, t1, t2, Instant::now(), loss.to_scalar::<f32>()?))
        })?;
        tf += (t1 - t0).as_secs_f64();
        tb += (t2 - t1).as_secs_f64();
        to += (t3 - t2).as_secs_f64();
        last = l;
    }
    let total = start.elapsed().as_secs_f64();
    let cpu = cpu_seconds() - cpu0;
    let k = o.train_steps as f64;
    let sps = bs as f64 * k / total;
    println!(
        "training batch {bs} ({}): {sps:.1} samples/s ({:.1} ms/step: loss+gradients {:.1}, backward {:.1}, AdamW {:.1}), loss {last:.4}; {:.1} GFLOP/s at 3x forward FLOPs",
        if o.layers { "layer graph" } else { "engine" },
        1e3 * total / k,
        1e3 * tf / k,
        1e3 * tb / k,
        1e3 * to / k,
        3.0 * flops as f64 * bs as f64 * k / total / 1e9
    );
    let cpu_sps = bs as f64 * k / cpu;
    println!(
        "  CPU time {cpu:.2} s for {} samples: {cpu_sps:.1} samples per CPU-second ({} threads)",
        bs * o.train_steps,
        rayon::current_num_threads()
    );
    println!("CANDLE_RESULT train_sps={sps:.3} cpu_sps={cpu_sps:.3}");
    println!("load after: {}", loadavg());
    Ok(())
}

/// Markdown table of parameters and FLOPs: the presets, and tiny / small with the optional inputs.
fn table() {
    println!("| config | params | prefix tokens | action tokens | fwd MFLOP/sample (16 text tok) | fwd MFLOP/sample (max_text_len) |");
    println!("|---|---:|---:|---:|---:|---:|");
    let mut rows = Vec::new();
    for name in ["tiny", "small"] {
        let base = VlaConfig::preset(name).expect("preset");
        rows.push((name.to_string(), base.clone()));
        rows.push((format!("{name} + wrist + proprio"), VlaConfig { use_wrist: true, use_proprio: true, ..base }));
    }
    rows.push(("libero128".to_string(), VlaConfig::preset("libero128").expect("preset")));
    for (label, cfg) in rows {
        println!(
            "| {label} | {} | {} | {} | {:.1} | {:.1} ({} tok) |",
            cfg.num_params(),
            cfg.prefix_len(),
            cfg.action_tokens(),
            cfg.flops_per_sample_at(TEXT_LEN) as f64 / 1e6,
            cfg.flops_per_sample() as f64 / 1e6,
            cfg.max_text_len
        );
    }
}

fn main() -> candle_core::Result<()> {
    if std::env::var_os("MIMALLOC_PURGE_DELAY").is_none() {
        // SAFETY: a plain option setter of the allocator linked into this binary.
        unsafe { mi_option_set(MI_OPTION_PURGE_DELAY, -1) };
    }
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "--table") {
        table();
        return Ok(());
    }
    if let Some(i) = args.iter().position(|a| a == "--config-json") {
        let name = args.get(i + 1).map(String::as_str).unwrap_or("tiny");
        let cfg = VlaConfig::preset(name).map_err(|e| candle_core::Error::Msg(e.to_string()))?;
        println!("{}", serde_json::to_string(&cfg).map_err(|e| candle_core::Error::Msg(e.to_string()))?);
        return Ok(());
    }
    let mut presets = Vec::new();
    let mut o = Opts { train_steps: 10, infer_calls: 50, batch: 32, layers: false };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut num = |default: usize| it.next().and_then(|s| s.parse().ok()).unwrap_or(default);
        match a.as_str() {
            "--train-steps" => o.train_steps = num(o.train_steps),
            "--infer-calls" => o.infer_calls = num(o.infer_calls),
            "--batch" => o.batch = num(o.batch).max(1),
            "--layers" => o.layers = true,
            other => presets.push(other.to_string()),
        }
    }
    if presets.is_empty() {
        presets = vec!["tiny".into(), "small".into(), "libero128".into()];
    }
    let candle_elem = std::env::var("BENCH_CANDLE_THREADS").ok().and_then(|s| s.parse().ok()).or(Some(1));
    let threads = model::configure_threads(None, candle_elem);
    println!("threads: {threads} (candle elementwise: {candle_elem:?})");
    for p in &presets {
        let cfg = VlaConfig::preset(p).map_err(|e| candle_core::Error::Msg(e.to_string()))?;
        bench(p, &cfg, &o)?;
    }
    Ok(())
}
