//! Benchmark of the LeRobot reader beside our HDF5 reader: random single frames per second (one
//! thread, then a rayon pool of every core), the access pattern of the training loader. A LeRobot
//! root decodes AV1 MP4 (dav1d, from the last keyframe) or PNG / JPEG inside parquet, whichever
//! its features say; an HDF5 file inflates one gzip chunk per frame.
//!
//! usage: cargo run --release -p data --example bench_lerobot -- PATH [--reads N] [--cache-mb M]
//! PATH is a LeRobot dataset directory (meta/info.json) or a LIBERO HDF5 file. A LeRobot root is
//! read twice: without the dataset's cache of decoded row groups / frames (every read a miss:
//! what random reads over a dataset much larger than the cache see) and with it (M MiB, default
//! the reader's). Figures are printed, never asserted.

use std::path::PathBuf;
use std::time::Instant;

use data::format::DatasetReader;
use data::lerobot::{Camera, Dataset, Mapping};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

type Res<T> = Result<T, Box<dyn std::error::Error + Send + Sync>>;

fn main() -> Res<()> {
    let mut args = std::env::args().skip(1);
    let path = PathBuf::from(args.next().ok_or("usage: bench_lerobot PATH [--reads N]")?);
    let mut reads = 2000usize;
    let mut cache_mb: Option<usize> = None;
    while let Some(a) = args.next() {
        if a == "--reads" {
            reads = args.next().and_then(|n| n.parse().ok()).ok_or("--reads N")?;
        } else if a == "--cache-mb" {
            cache_mb = Some(args.next().and_then(|n| n.parse().ok()).ok_or("--cache-mb M")?);
        }
    }
    let mut rng = StdRng::seed_from_u64(0);
    if data::lerobot::is_lerobot(&path) {
        for cached in [false, true] {
            let mut d = Dataset::open(&path, &Mapping::default())?;
            match (cached, cache_mb) {
                (false, _) => d.set_cache_budget(0),
                (true, Some(mb)) => d.set_cache_budget(mb << 20),
                (true, None) => {}
            }
            let key = &d.mapping().agentview;
            let kind = &d.info().features[key].dtype;
            let (h, w) = d.frame_size(Camera::Agentview)?;
            let picks: Vec<(usize, usize)> = (0..reads)
                .map(|_| {
                    let i = rng.random_range(0..d.episodes().len());
                    (i, rng.random_range(0..d.episodes()[i].len))
                })
                .collect();
            let t = Instant::now();
            for &(i, f) in &picks[..reads / 4] {
                d.frame(i, f, Camera::Agentview)?;
            }
            let one = (reads / 4) as f64 / t.elapsed().as_secs_f64();
            let t = Instant::now();
            picks.par_iter().try_for_each(|&(i, f)| d.frame(i, f, Camera::Agentview).map(|_| ()))?;
            let all = reads as f64 / t.elapsed().as_secs_f64();
            let (n, bytes) = d.cache_usage();
            println!(
                "lerobot {kind} {h}x{w} {} ({}): {one:.0} frames/s on 1 thread, {all:.0} frames/s on {} threads{}",
                path.display(),
                if cached { "cache" } else { "no cache" },
                rayon::current_num_threads(),
                if cached {
                    format!(" (cache holds {n} entries, {:.1} MiB)", bytes as f64 / 1048576.0)
                } else {
                    String::new()
                }
            );
        }
    } else {
        let r = DatasetReader::open(&path)?;
        let (h, w) = r.image_size(0)?;
        let picks: Vec<(usize, usize)> = (0..reads)
            .map(|_| {
                let i = rng.random_range(0..r.num_demos());
                (i, rng.random_range(0..r.demo_len(i).unwrap_or(1)))
            })
            .collect();
        let t = Instant::now();
        for &(i, f) in &picks[..reads / 4] {
            r.frame(i, f)?;
        }
        let one = (reads / 4) as f64 / t.elapsed().as_secs_f64();
        let t = Instant::now();
        picks.par_iter().try_for_each(|&(i, f)| r.frame(i, f).map(|_| ()))?;
        let all = reads as f64 / t.elapsed().as_secs_f64();
        println!(
            "hdf5 {h}x{w} {}: {one:.0} frames/s on 1 thread, {all:.0} frames/s on {} threads",
            path.display(),
            rayon::current_num_threads()
        );
    }
    Ok(())
}
