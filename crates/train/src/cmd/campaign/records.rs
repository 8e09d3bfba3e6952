//! `vla campaign records --out DIR --run NAME=EVAL_DIR ... --compare DIR ... --timings LOG`: the
//! files of a campaign to commit, since `runs/` may not outlive the machine they were made on
//! (the campaign's `records` step, after its report, when `[report] records = true`). Each
//! run's `eval.json`, `eval.md`, `eval_config.json` and `success.png`, its run directory's
//! `selection.md` and its `episodes.jsonl` (gzipped, so a per-episode claim can be checked later:
//! tests/results_records.rs) go to `DIR/NAME/`; each comparison's `compare.md` to
//! `DIR/<its directory's name>.md`; the timings log to `DIR/timings.jsonl`. Only files that
//! exist are copied (a restored run has its `eval.json` alone, so its richer committed records
//! stay); a run with no `eval.json` is left out. Every file is written through a temporary name.
use crate::rundir::write_atomic;
use anyhow::{bail, Context, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct RecordsArgs {
    #[arg(long)]
    pub out: PathBuf,
    /// NAME=EVAL_DIR, repeatable.
    #[arg(long = "run", value_name = "NAME=EVAL_DIR")]
    pub runs: Vec<String>,
    /// A comparison's output directory, repeatable.
    #[arg(long = "compare", value_name = "DIR")]
    pub compares: Vec<PathBuf>,
    #[arg(long)]
    pub timings: Option<PathBuf>,
}

fn copy(from: &Path, to: &Path) -> Result<bool> {
    if !from.is_file() {
        return Ok(false);
    }
    write_atomic(to, &std::fs::read(from).with_context(|| format!("reading {}", from.display()))?)?;
    Ok(true)
}

fn gzip(bytes: &[u8]) -> Result<Vec<u8>> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    e.write_all(bytes)?;
    Ok(e.finish()?)
}

pub fn run(a: &RecordsArgs) -> Result<()> {
    let mut n = 0;
    for r in &a.runs {
        let Some((name, dir)) = r.split_once('=') else { bail!("--run {r}: give NAME=EVAL_DIR") };
        let dir = Path::new(dir);
        if !dir.join("eval.json").is_file() {
            continue;
        }
        let to = a.out.join(name);
        std::fs::create_dir_all(&to).with_context(|| format!("creating {}", to.display()))?;
        for f in ["eval.json", "eval.md", "eval_config.json", "success.png"] {
            copy(&dir.join(f), &to.join(f))?;
        }
        if let Some(run) = dir.parent() {
            copy(&run.join("selection.md"), &to.join("selection.md"))?;
        }
        let ep = dir.join("episodes.jsonl");
        if ep.is_file() {
            let bytes = std::fs::read(&ep).with_context(|| format!("reading {}", ep.display()))?;
            write_atomic(&to.join("episodes.jsonl.gz"), &gzip(&bytes)?)?;
        }
        n += 1;
    }
    for c in &a.compares {
        let Some(base) = c.file_name() else { continue };
        if copy(&c.join("compare.md"), &a.out.join(format!("{}.md", base.to_string_lossy())))? {
            n += 1;
        }
    }
    if let Some(t) = &a.timings {
        copy(t, &a.out.join("timings.jsonl"))?;
    }
    println!("records: {n} runs and comparisons into {}", a.out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_records_are_the_files_that_exist_under_the_run_names() {
        let d = tempfile::tempdir().unwrap();
        let p = |s: &str| d.path().join(s);
        std::fs::create_dir_all(p("runs/lt_s1/eval")).unwrap();
        std::fs::write(p("runs/lt_s1/eval/eval.json"), "{}").unwrap();
        std::fs::write(p("runs/lt_s1/eval/episodes.jsonl"), "{\"e\":1}\n").unwrap();
        std::fs::write(p("runs/lt_s1/selection.md"), "sel").unwrap();
        std::fs::create_dir_all(p("runs/apa/eval")).unwrap();
        std::fs::create_dir_all(p("state/compare_apa_vs_lt")).unwrap();
        std::fs::write(p("state/compare_apa_vs_lt/compare.md"), "cmp").unwrap();
        std::fs::write(p("state/timings.jsonl"), "t\n").unwrap();
        std::fs::create_dir_all(p("out")).unwrap();
        let a = RecordsArgs {
            out: p("out"),
            runs: vec![
                format!("lt_s1={}", p("runs/lt_s1/eval").display()),
                format!("apa={}", p("runs/apa/eval").display()),
            ],
            compares: vec![p("state/compare_apa_vs_lt"), p("state/compare_none")],
            timings: Some(p("state/timings.jsonl")),
        };
        run(&a).unwrap();
        assert_eq!(std::fs::read_to_string(p("out/lt_s1/eval.json")).unwrap(), "{}");
        assert_eq!(std::fs::read_to_string(p("out/lt_s1/selection.md")).unwrap(), "sel");
        assert!(!p("out/lt_s1/eval.md").exists() && !p("out/apa").exists(), "only what exists");
        let gz = std::fs::read(p("out/lt_s1/episodes.jsonl.gz")).unwrap();
        let mut text = String::new();
        std::io::Read::read_to_string(&mut flate2::read::GzDecoder::new(&gz[..]), &mut text).unwrap();
        assert_eq!(text, "{\"e\":1}\n");
        assert_eq!(std::fs::read_to_string(p("out/compare_apa_vs_lt.md")).unwrap(), "cmp");
        assert_eq!(std::fs::read_to_string(p("out/timings.jsonl")).unwrap(), "t\n");
        let left: Vec<_> = std::fs::read_dir(p("out/lt_s1")).unwrap().filter_map(|e| e.ok()).collect();
        assert!(left.iter().all(|e| !e.file_name().to_string_lossy().ends_with(".tmp")));
    }
}
