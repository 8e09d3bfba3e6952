//! Where one control step goes with each inner loop (`SimLoop::Python`, robosuite's `env.step`;
//! `SimLoop::Rust`, `sim::control::step`), on one scene and one scripted-expert episode: the
//! same actions replayed in both loops, medians per step without frames and with both cameras
//! drawn, and the Rust loop's parts. Each figure is given as wall time and as the process's CPU
//! time (all its threads, llvmpipe's included), which a loaded machine inflates far less.
//! Needs the venv (scripts/setup.sh).
//!
//! `cargo run --release -p sim --example profile_loop -- [suite task] [--steps N]`
use sim::expert::expert_for;
use sim::{Env, EnvOptions, Frames, LocalEnv, Reset, SimLoop};
use std::time::Instant;

/// CPU time of the whole process so far, in ms.
fn cpu_ms() -> f64 {
    let mut t = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut t) };
    t.tv_sec as f64 * 1e3 + t.tv_nsec as f64 / 1e6
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let steps = args.iter().position(|a| a == "--steps").and_then(|i| args.get(i + 1)).and_then(|s| s.parse().ok());
    let steps: usize = steps.unwrap_or(200);
    let pos: Vec<&String> = args.iter().filter(|a| !a.starts_with("--") && a.parse::<usize>().is_err()).collect();
    let (suite, task) = match pos.as_slice() {
        [s, t, ..] => (s.as_str(), t.as_str()),
        _ => ("libero_spatial", "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate"),
    };
    let opts = EnvOptions { image_size: 128, wrist: true, fast_render: true, ..Default::default() };
    let t = Instant::now();
    let mut env = LocalEnv::open(suite, task, &opts)?;
    println!("{suite}/{task}: scene open {:.1} s", t.elapsed().as_secs_f64());
    // The expert's actions from one episode in robosuite's loop, replayed below in both loops.
    let mut expert = expert_for(suite, task, 11)?;
    let mut obs = env.reset_with(&Reset::Init(0), Frames::Skip)?;
    let mut actions = Vec::new();
    while actions.len() < steps {
        let a = expert.act(&mut env, &obs)?;
        if expert.finished() {
            break;
        }
        obs = env.step_with(&a, Frames::Skip)?.obs;
        actions.push(a);
    }
    println!("{} expert actions; ms per control step (medians), load {}", actions.len(), load());
    for l in [SimLoop::Python, SimLoop::Rust] {
        env.set_sim_loop(l);
        let t = Instant::now();
        env.reset_with(&Reset::Init(0), Frames::Skip)?;
        let reset = t.elapsed().as_secs_f64() * 1e3;
        let before = env.rust_loop_timings();
        let (mut skip, mut draw) = (Vec::new(), Vec::new());
        for (i, a) in actions.iter().enumerate() {
            let frames = Frames::when(i % 8 == 0);
            let (t, c) = (Instant::now(), cpu_ms());
            env.step_with(a, frames)?;
            let ms = (t.elapsed().as_secs_f64() * 1e3, cpu_ms() - c);
            if frames.render() {
                draw.push(ms)
            } else {
                skip.push(ms)
            }
        }
        let wall = |v: &[(f64, f64)]| median(v.iter().map(|x| x.0).collect());
        let cpu = |v: &[(f64, f64)]| median(v.iter().map(|x| x.1).collect());
        println!(
            "  {:<6} loop: {:6.2} wall / {:6.2} cpu without frames, {:6.1} / {:6.1} with agentview + wrist drawn; reset + 10 settle steps {reset:.0} wall",
            l.name(),
            wall(&skip),
            cpu(&skip),
            wall(&draw),
            cpu(&draw)
        );
        if l == SimLoop::Rust {
            let t = env.rust_loop_timings();
            let n = (t.steps - before.steps).max(1) as f64;
            let ms = |a: std::time::Duration, b: std::time::Duration| (a - b).as_secs_f64() * 1e3 / n;
            println!(
                "         Rust loop parts (means over all its steps): begin {:.2}, substeps {:.2}, observables {:.2}, end {:.2}",
                ms(t.begin, before.begin),
                ms(t.substeps, before.substeps),
                ms(t.sample, before.sample),
                ms(t.end, before.end)
            );
        }
    }
    Ok(())
}

fn load() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split(' ').take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}
