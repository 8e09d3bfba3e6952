//! Benchmark of the HDF5 format: random single-frame reads per second (one thread and a rayon
//! pool), whole-demo reads, and write throughput / size of a synthetic LIBERO-sized file.
//!
//! usage: cargo run --release -p data --example bench_read [FILE.hdf5] [--reads N]
//! Without FILE a synthetic file (10 demos x 150 frames, 128x128, wrist camera) is written to
//! a temporary directory first. Figures are printed, never asserted.

use std::time::Instant;

use data::format::{DatasetHeader, DatasetReader, DatasetWriter, Demo, Image, ImageConvention};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

const H: usize = 128;
const W: usize = 128;

/// A frame with rendering-like statistics: smooth shading plus a little sensor-like noise.
fn frame(rng: &mut StdRng, d: usize, t: usize) -> Image {
    let mut data = Vec::with_capacity(H * W * 3);
    for y in 0..H {
        for x in 0..W {
            let base = ((x + t) / 8 * 9 + (y + d) / 16 * 13) as u8;
            for c in 0..3u8 {
                data.push(base.wrapping_add(c * 40).wrapping_add(rng.random_range(0..4)));
            }
        }
    }
    Image { h: H, w: W, data }
}

fn synthetic_demo(rng: &mut StdRng, d: usize, t: usize) -> Demo {
    Demo {
        actions: (0..t).map(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0))).collect(),
        states: (0..t).map(|_| (0..92).map(|_| rng.random_range(-1.0..1.0)).collect()).collect(),
        robot_states: vec![[0.0; 9]; t],
        rewards: (0..t).map(|s| u8::from(s + 1 == t)).collect(),
        dones: (0..t).map(|s| u8::from(s + 1 == t)).collect(),
        agentview: (0..t).map(|s| frame(rng, d, s)).collect(),
        eye_in_hand: Some((0..t).map(|s| frame(rng, d + 7, s)).collect()),
        gripper_states: vec![[0.04, -0.04]; t],
        joint_states: vec![[0.0; 7]; t],
        ee_states: vec![[0.0; 6]; t],
        init_state: vec![0.0; 92],
        model_file: "<mujoco/>".into(),
        extra: Default::default(),
    }
}

fn write_synthetic(path: &std::path::Path) -> Result<(), Box<dyn std::error::Error>> {
    let header = DatasetHeader {
        env_name: "Libero_Tabletop_Manipulation".into(),
        problem_info: DatasetHeader::libero_problem_info("bench", "benchmark task"),
        bddl_file_name: "bench.bddl".into(),
        bddl_file_content: String::new(),
        env_args: serde_json::json!({}),
        image_convention: ImageConvention::OpenCv,
    };
    let mut rng = StdRng::seed_from_u64(1);
    let demos: Vec<Demo> = (0..10).map(|d| synthetic_demo(&mut rng, d, 150)).collect();
    let t0 = Instant::now();
    let mut w = DatasetWriter::create(path, &header)?;
    for d in &demos {
        w.add_demo(d)?;
    }
    let frames = w.total_frames();
    w.finish()?;
    let secs = t0.elapsed().as_secs_f64();
    let size = std::fs::metadata(path)?.len() as f64;
    println!(
        "write: {frames} frames (+wrist) in {secs:.2} s = {:.0} frames/s; file {:.1} MB = {:.1} KB/frame (raw {:.1} KB per camera frame)",
        frames as f64 / secs,
        size / 1e6,
        size / 1e3 / frames as f64,
        (H * W * 3) as f64 / 1e3
    );
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let reads: usize = match args.iter().position(|a| a == "--reads") {
        Some(i) => args.get(i + 1).ok_or("--reads needs a number")?.parse()?,
        None => 4000,
    };
    let tmp = tempfile::tempdir()?;
    let path = match args.iter().find(|a| !a.starts_with("--") && a.parse::<usize>().is_err()) {
        Some(p) => std::path::PathBuf::from(p),
        None => {
            let p = tmp.path().join("bench.hdf5");
            write_synthetic(&p)?;
            p
        }
    };

    let t0 = Instant::now();
    let r = DatasetReader::open(&path)?;
    println!("open: {:.2} ms ({} demos, {} frames)", t0.elapsed().as_secs_f64() * 1e3, r.num_demos(), r.total_frames());
    let lens: Vec<usize> = (0..r.num_demos()).map(|i| r.demo_len(i)).collect::<Result<_, _>>()?;

    let mut rng = StdRng::seed_from_u64(7);
    let picks: Vec<(usize, usize)> = (0..reads)
        .map(|_| {
            let i = rng.random_range(0..lens.len());
            (i, rng.random_range(0..lens[i]))
        })
        .collect();

    let t0 = Instant::now();
    let mut checksum = 0u64;
    for &(i, t) in &picks {
        checksum += r.frame(i, t)?.data[0] as u64;
    }
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "random frame(), 1 thread: {:.0} reads/s ({:.1} us/read, checksum {checksum})",
        reads as f64 / secs,
        secs * 1e6 / reads as f64
    );

    let t0 = Instant::now();
    let sum: u64 = picks
        .par_iter()
        .map(|&(i, t)| r.frame(i, t).map(|f| f.data[0] as u64))
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .sum();
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "random frame(), rayon ({} threads, shared reader): {:.0} reads/s (checksum {sum})",
        rayon::current_num_threads(),
        reads as f64 / secs
    );

    let t0 = Instant::now();
    let mut n = 0;
    for i in 0..r.num_demos().min(5) {
        n += r.read_demo(i)?.len();
    }
    let secs = t0.elapsed().as_secs_f64();
    println!("read_demo(): {:.0} frames/s (all arrays, both cameras)", n as f64 / secs);

    let t0 = Instant::now();
    let rep = data::format::validate(&path)?;
    println!("validate: {:.1} ms -> {rep}", t0.elapsed().as_secs_f64() * 1e3);
    Ok(())
}
