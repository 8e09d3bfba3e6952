//! `vla sim-check`: a smoke run of the LIBERO bridge — open a task, reset to an official init
//! state, step, and print image statistics, the end-effector path, success and steps/s. With
//! `--workers N` the same loop runs in N worker processes at once (a [`sim::Pool`] of N workers
//! given N jobs; total steps/s).
use anyhow::{Context, Result};
use sim::{Env, EnvOptions, LocalEnv, Pool, Processes, Reset, Scene, Seat};
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long, default_value = "libero_spatial")]
    pub suite: String,
    #[arg(long, default_value = "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate")]
    pub task: String,
    #[arg(long, default_value_t = 20)]
    pub steps: usize,
    #[arg(long, default_value_t = 128)]
    pub image_size: usize,
    #[arg(long)]
    pub wrist: bool,
    /// Faster rendering that changes the look (see `EnvOptions::fast_render`).
    #[arg(long)]
    pub fast_render: bool,
    /// The lean render profile (see `EnvOptions::lean_render`).
    #[arg(long)]
    pub lean_render: bool,
    #[arg(long, default_value_t = 0)]
    pub init_state: usize,
    /// Constant action to step with (7 comma-separated values); default the no-op with gripper open.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub action: Option<Vec<f32>>,
    /// Run the loop in this many worker processes at once (0 = in this process).
    #[arg(long, default_value_t = 0)]
    pub workers: usize,
    /// Write the last agentview frame here as PNG.
    #[arg(long)]
    pub save_png: Option<std::path::PathBuf>,
}

struct Outcome {
    first_image: Vec<u8>,
    last_image: Vec<u8>,
    ee_start: [f64; 3],
    ee_end: [f64; 3],
    success: bool,
    steps_per_s: f64,
}

fn run_loop(env: &mut dyn Env, a: &Args) -> Result<Outcome> {
    let action = a.action.clone().unwrap_or_else(|| vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
    let obs = env.reset(&Reset::Init(a.init_state))?;
    let (first_image, ee_start) = (obs.agentview.clone(), obs.ee_pos);
    let t = Instant::now();
    let mut last = obs;
    for _ in 0..a.steps {
        last = env.step(&action)?.obs;
    }
    let dt = t.elapsed().as_secs_f64();
    Ok(Outcome {
        first_image,
        last_image: last.agentview,
        ee_start,
        ee_end: last.ee_pos,
        success: env.check_success()?,
        steps_per_s: a.steps as f64 / dt.max(1e-9),
    })
}

fn image_stats(img: &[u8]) -> (u8, u8, f64) {
    let (mut lo, mut hi, mut sum) = (255u8, 0u8, 0u64);
    for &v in img {
        lo = lo.min(v);
        hi = hi.max(v);
        sum += u64::from(v);
    }
    (lo, hi, sum as f64 / img.len().max(1) as f64)
}

pub fn run(a: Args) -> Result<()> {
    let opts = EnvOptions {
        image_size: a.image_size,
        wrist: a.wrist,
        fast_render: a.fast_render || a.lean_render,
        lean_render: a.lean_render,
        ..Default::default()
    };
    let outcomes: Vec<Outcome> = if a.workers == 0 {
        let t = Instant::now();
        let mut env =
            LocalEnv::open(&a.suite, &a.task, &opts).with_context(|| format!("opening {}/{}", a.suite, a.task))?;
        println!("opened {}/{} in {:.1} s: \"{}\"", a.suite, a.task, t.elapsed().as_secs_f64(), env.info().language);
        println!("objects of interest: {:?}", env.info().obj_of_interest);
        vec![run_loop(&mut env, &a)?]
    } else {
        let exe = std::env::current_exe().context("locating the vla executable")?;
        let t = Instant::now();
        let pool = Pool::new(Processes::vla(exe), a.workers);
        let jobs: Vec<(Scene, ())> =
            (0..a.workers).map(|_| (Scene::new(&a.suite, &a.task, opts.clone()), ())).collect();
        let outs = pool.run(
            jobs,
            |seat: &mut Seat<'_, Processes, ()>, ()| -> Result<Outcome> { run_loop(seat.env()?, &a) },
            |_| Ok(()),
        )?;
        println!("{} workers finished in {:.1} s", a.workers, t.elapsed().as_secs_f64());
        outs
    };
    let mut total = 0.0;
    for (i, o) in outcomes.iter().enumerate() {
        let (lo, hi, mean) = image_stats(&o.last_image);
        let changed = o.first_image != o.last_image;
        println!(
            "[{i}] image {}x{} min {lo} max {hi} mean {mean:.1} (changed over the run: {changed}); ee {:?} -> {:?}; success {}; {:.1} steps/s",
            a.image_size, a.image_size, o.ee_start, o.ee_end, o.success, o.steps_per_s
        );
        total += o.steps_per_s;
    }
    println!("total: {total:.1} steps/s over {} environment(s)", outcomes.len());
    if let (Some(p), Some(o)) = (&a.save_png, outcomes.first()) {
        let img = image::RgbImage::from_raw(a.image_size as u32, a.image_size as u32, o.last_image.clone())
            .context("image buffer has the wrong size")?;
        img.save(p).with_context(|| format!("writing {}", p.display()))?;
        println!("wrote {}", p.display());
    }
    Ok(())
}
