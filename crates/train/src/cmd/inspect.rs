//! `vla inspect FILE|DIR...`: validates LIBERO-layout HDF5 files (required groups, shapes, dtypes,
//! NaN / inf, consistent T) and prints per-task demo counts, frames and instruction. Any invalid
//! file is reported with the dataset at fault, and the exit code is non-zero.
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// HDF5 files, or directories whose `*.hdf5` files are all inspected.
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
}

fn expand(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(p)?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "hdf5"))
                .collect();
            v.sort();
            anyhow::ensure!(!v.is_empty(), "{} contains no .hdf5 files", p.display());
            out.extend(v);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

pub fn run(a: Args) -> Result<()> {
    let files = expand(&a.paths)?;
    let (mut bad, mut demos, mut frames) = (0usize, 0usize, 0usize);
    for f in &files {
        match data::format::validate(f) {
            Ok(r) => {
                demos += r.num_demos;
                frames += r.total_frames;
                println!("ok    {r}");
            }
            Err(e) => {
                bad += 1;
                println!("FAIL  {e}");
            }
        }
    }
    println!("{} file(s): {} valid, {bad} invalid; {demos} demos, {frames} frames", files.len(), files.len() - bad);
    anyhow::ensure!(bad == 0, "{bad} invalid file(s)");
    Ok(())
}
