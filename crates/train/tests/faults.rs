//! Fault injection: each writing program is SIGKILLed at seeded points and then run again with
//! the same command, and what it leaves must be whole: every file parses, record counts equal
//! a clean run's (nothing lost, nothing doubled), checkpoints and exports load and match their
//! recorded sha256. Kill points are of two kinds, both chosen by a seeded generator:
//! - events of the program's progress (the k-th `metrics.jsonl` step, the k-th episode record,
//!   the k-th demo part), the kill sent from here once the event is seen;
//! - write points: with `VLA_FAULT_KILL_AT=n` the program SIGKILLs itself at its n-th file about
//!   to become visible (`train::rundir::fault_point`: before each rename, between the renames of
//!   a checkpoint or export), the points a kill from outside rarely hits.
//!
//! Then a full disk (a small tmpfs) and a read-only output (the tmpfs remounted read-only): the
//! programs fail with a message naming the file and the cause, and what was there survives.
//! Mounting needs privileges; where the machine refuses, those cases print why and return.
//!
//! The simulator cases (eval, select, datagen) are `#[ignore]`d like every test that needs the
//! venv; inputs are tiny (a synthetic dataset, 5-step episodes, one worker) to keep the suite's
//! wall time small.
mod common;
use common::*;
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::Mutex;

/// At most one simulator job of this file at a time (the machine has two cores).
static SIM: Mutex<()> = Mutex::new(());

fn rng() -> rand_chacha::ChaCha8Rng {
    rand_chacha::ChaCha8Rng::seed_from_u64(43)
}

fn vla() -> Command {
    let mut c = venv::command(env!("CARGO_BIN_EXE_vla"));
    c.env("RAYON_NUM_THREADS", "2");
    c
}

fn train_cmd(config: &Path, resume: bool) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_train"));
    c.arg("--config").arg(config).env("RAYON_NUM_THREADS", "2");
    if resume {
        c.arg("--resume");
    }
    c
}

fn ok(o: Output) -> Output {
    assert!(o.status.success(), "{}", text(&o));
    o
}

/// Runs `c` with the write point `n` armed; returns whether it was killed there.
fn killed_at(mut c: Command, n: usize) -> bool {
    let o = c.env("VLA_FAULT_KILL_AT", n.to_string()).output().unwrap();
    use std::os::unix::process::ExitStatusExt;
    match o.status.signal() {
        Some(9) => true,
        _ => {
            assert!(o.status.success(), "not killed at write point {n}, and failed: {}", text(&o));
            false
        }
    }
}

/// Spawns `c`, waits for `event`, SIGKILLs it. Returns false when `c` finished first.
fn kill_when(mut c: Command, what: &str, event: impl Fn() -> bool) -> bool {
    let mut child = c.stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    loop {
        if event() {
            child.kill().unwrap();
            child.wait().unwrap();
            return true;
        }
        if let Some(st) = child.try_wait().unwrap() {
            assert!(st.success(), "{what}: the program failed before the kill ({st})");
            return false;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}

/// Every `.json` file under `dir` parses, every `.jsonl` line parses; hidden temporaries
/// (`.name.tmp`) are not outputs and are skipped. Returns the files checked.
fn all_parse(dir: &Path) -> usize {
    let mut n = 0;
    for e in walk(dir) {
        let name = e.file_name().and_then(|n| n.to_str()).unwrap_or("").to_string();
        if name.starts_with('.') && name.ends_with(".tmp") {
            continue;
        }
        let text = || std::fs::read_to_string(&e).unwrap();
        if name.ends_with(".json") {
            serde_json::from_str::<serde_json::Value>(&text()).unwrap_or_else(|err| panic!("{}: {err}", e.display()));
            n += 1;
        } else if name.ends_with(".jsonl") {
            for (i, l) in text().lines().enumerate() {
                serde_json::from_str::<serde_json::Value>(l)
                    .unwrap_or_else(|err| panic!("{} line {}: {err}", e.display(), i + 1));
            }
            n += 1;
        } else if name.ends_with(".toml") {
            toml::from_str::<toml::Value>(&text()).unwrap_or_else(|err| panic!("{}: {err}", e.display()));
            n += 1;
        }
    }
    n
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// A checkpoint or export directory loads: weights match their record and the model config.
fn loads(dir: &Path) {
    policy::weights::verify_weights(dir).unwrap_or_else(|e| panic!("{}: {e:#}", dir.display()));
    let f = train::trainer::checkpoint::read_policy_files(dir).unwrap_or_else(|e| panic!("{}: {e:#}", dir.display()));
    model::load_model(&f.model_config, &dir.join("model.safetensors"))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
}

/// Published checkpoints of a run, each loaded; `last` names one of them.
fn check_run(run: &Path) -> Vec<String> {
    let mut cks: Vec<String> = std::fs::read_dir(run)
        .unwrap()
        .flatten()
        .filter_map(|e| e.file_name().to_str().map(String::from))
        .filter(|n| n.starts_with("ckpt-"))
        .collect();
    cks.sort();
    for c in &cks {
        loads(&run.join(c));
    }
    let last = std::fs::read_to_string(run.join("last")).unwrap();
    assert!(cks.contains(&last.trim().to_string()), "last names {last}, not one of {cks:?}");
    all_parse(run);
    cks
}

/// (step, loss) of the training lines; each step once.
fn steps_once(run: &Path) -> Vec<(u64, f64)> {
    let l = losses(run);
    let mut steps: Vec<u64> = l.iter().map(|p| p.0).collect();
    steps.dedup();
    assert_eq!(steps.len(), l.len(), "a step logged twice: {steps:?}");
    l
}

#[test]
fn train_killed_at_seeded_points_resumes_to_the_clean_runs_record() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset(&root);
    let clean = d.path().join("clean");
    ok(train_cmd(&config(d.path(), &root, &clean, ""), false).output().unwrap());
    let want = steps_once(&clean);
    assert_eq!(want.len(), 16);

    let run = d.path().join("faulted");
    let cfg = config(d.path(), &root, &run, "");
    let mut r = rng();
    // Kills seen from outside, at seeded steps (sorted: each resumed run goes further).
    let mut at: Vec<u64> = (0..3).map(|_| r.random_range(2..15)).collect();
    at.sort();
    let mut kills = 0;
    for k in &at {
        let metrics = run.join("metrics.jsonl");
        let resume = run.join("last").exists();
        kills += usize::from(kill_when(train_cmd(&cfg, resume), "train", || {
            losses_opt(&metrics).is_some_and(|l| l.last().is_some_and(|p| p.0 >= *k))
        }));
    }
    // And at seeded write points (inside a checkpoint being published, a pointer, a run file).
    for _ in 0..3 {
        let n = r.random_range(1..12);
        let resume = run.join("last").exists();
        kills += usize::from(killed_at(train_cmd(&cfg, resume), n));
    }
    eprintln!("train: killed {kills} times (steps {at:?} and 3 write points)");
    let resume = run.join("last").exists();
    ok(train_cmd(&cfg, resume).output().unwrap());
    let got = steps_once(&run);
    assert_eq!(got, want, "the resumed run's losses are the clean run's, step for step");
    assert_eq!(check_run(&run), check_run(&clean));
}

fn losses_opt(metrics: &Path) -> Option<Vec<(u64, f64)>> {
    let t = std::fs::read_to_string(metrics).ok()?;
    Some(
        t.lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter_map(|v| Some((v["step"].as_u64()?, v.get("loss")?.as_f64()?)))
            .collect(),
    )
}

/// Every file of an export, and that it is the export of `ck`.
fn check_export(out: &Path, ck: &Path) {
    loads(out);
    assert_eq!(
        std::fs::read(out.join("model.safetensors")).unwrap(),
        std::fs::read(ck.join("model.safetensors")).unwrap()
    );
    for f in ["provenance.json", "README.md", "run_config.toml", "tokenizer.json", "action_stats.json"] {
        assert!(out.join(f).is_file(), "{} lacks {f}", out.display());
    }
    all_parse(out);
}

#[test]
fn export_killed_at_every_seeded_write_point_keeps_a_whole_export() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset(&root);
    let run = d.path().join("run");
    ok(train(&config(d.path(), &root, &run, ""), &[]));
    let (old_ck, new_ck) = (run.join("ckpt-00000012"), run.join("ckpt-00000016"));
    let out = d.path().join("models").join("tiny");
    let export = |ck: &Path| {
        let mut c = vla();
        c.args(["export", "--force", "--checkpoint"]).arg(ck).arg("--out").arg(&out);
        c
    };
    ok(export(&old_ck).output().unwrap());
    let mut r = rng();
    let mut points: Vec<usize> = (0..6).map(|_| r.random_range(1..16)).collect();
    points.sort();
    points.dedup();
    let mut kills = 0;
    for n in &points {
        // The old export is in place; a replacement is killed at write point n.
        if killed_at(export(&new_ck), *n) {
            kills += 1;
            // What the kill leaves: the old export whole at `out`, or aside when the kill fell
            // between the two renames (the next run puts it back).
            let aside = out.with_file_name(".tiny.old-export");
            if out.exists() {
                let prov = std::fs::read_to_string(out.join("provenance.json")).unwrap();
                check_export(&out, if prov.contains("ckpt-00000016") { &new_ck } else { &old_ck });
            } else {
                check_export(&aside, &old_ck);
            }
        }
        // The same command again completes the new export, and leaves no temporary behind.
        ok(export(&new_ck).output().unwrap());
        check_export(&out, &new_ck);
        let left: Vec<String> = std::fs::read_dir(out.parent().unwrap())
            .unwrap()
            .flatten()
            .filter_map(|e| e.file_name().to_str().map(String::from))
            .filter(|n| n != "tiny")
            .collect();
        assert!(left.is_empty(), "left behind after write point {n}: {left:?}");
        ok(export(&old_ck).output().unwrap());
    }
    eprintln!("export: write points {points:?}, {kills} of them hit");
    assert!(kills >= 3, "the seeded points should mostly fall inside an export ({kills} of {points:?})");
}

#[test]
fn one_writer_per_output_a_second_train_is_refused_naming_the_first() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset(&root);
    let run = d.path().join("run");
    let cfg = config(d.path(), &root, &run, "");
    let cfg_long = d.path().join("long.toml");
    std::fs::write(&cfg_long, std::fs::read_to_string(&cfg).unwrap().replace("steps = 16", "steps = 4000")).unwrap();
    let mut first = train_cmd(&cfg_long, false).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    // A second writer of the same run: `--resume` once the first has a checkpoint to resume.
    wait_for(&mut first, "the first run wrote a checkpoint", || run.join("last").is_file());
    let second = train_cmd(&cfg_long, true).output().unwrap();
    let msg = text(&second);
    assert!(!second.status.success(), "{msg}");
    assert!(msg.contains(&format!("{} is in use by pid {}", run.display(), first.id())), "{msg}");
    first.kill().unwrap();
    first.wait().unwrap();
    // The dead holder's lock file stays behind and blocks nothing: the run resumes.
    assert!(run.join(".vla-lock").is_file());
    if run.join("last").exists() {
        let o = train_cmd(&cfg, true).output().unwrap();
        assert!(o.status.success() || text(&o).contains("more than the 16"), "{}", text(&o));
    }
}

/// A tmpfs of `mb` MiB at `dir`, unmounted on drop; `None` (with the reason printed) where the
/// machine does not allow mounting.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(dir: &Path, mb: usize) -> Option<Self> {
        std::fs::create_dir_all(dir).unwrap();
        let o = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={mb}m"), "tmpfs"])
            .arg(dir)
            .output()
            .ok()?;
        if !o.status.success() {
            eprintln!(
                "SKIPPED: cannot mount a tmpfs here ({}); the full-disk and read-only cases did not run",
                text(&o).trim()
            );
            return None;
        }
        Some(Self(dir.to_path_buf()))
    }

    fn read_only(&self) {
        let o = Command::new("mount").args(["-o", "remount,ro"]).arg(&self.0).output().unwrap();
        assert!(o.status.success(), "{}", text(&o));
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        Command::new("umount").arg("-l").arg(&self.0).status().ok();
    }
}

#[test]
fn a_full_disk_and_a_read_only_output_fail_clearly_and_keep_what_was_there() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset(&root);
    let disk = d.path().join("disk");
    // A checkpoint of the tiny model is ~10.6 MB (weights, AdamW moments): room for one, not two.
    let Some(fs) = Tmpfs::mount(&disk, 16) else { return };
    let run = disk.join("run");
    let cfg = config(d.path(), &root, &run, "");
    let o = train_cmd(&cfg, false).output().unwrap();
    let msg = text(&o);
    assert!(!o.status.success(), "{msg}");
    assert!(msg.contains("No space left on device"), "{msg}");
    assert!(msg.contains(&run.display().to_string()), "the message names the file: {msg}");
    let cks = check_run(&run);
    assert!(!cks.is_empty(), "the first checkpoint fit and survives");
    let metrics_before = std::fs::read(run.join("metrics.jsonl")).unwrap();

    // An export onto the full disk: refused with the cause, nothing half-written left at --out.
    let out = disk.join("export");
    let o = vla().args(["export", "--checkpoint"]).arg(&run).arg("--out").arg(&out).output().unwrap();
    assert!(!o.status.success() && text(&o).contains("No space left on device"), "{}", text(&o));
    assert!(!out.exists(), "a failed export leaves no --out");

    // Read-only: the run refuses before any work, naming the directory and the cause.
    fs.read_only();
    let o = train_cmd(&cfg, true).output().unwrap();
    let msg = text(&o);
    assert!(!o.status.success() && msg.contains("Read-only file system"), "{msg}");
    assert!(msg.contains(&run.display().to_string()), "{msg}");
    assert_eq!(std::fs::read(run.join("metrics.jsonl")).unwrap(), metrics_before);
    assert_eq!(check_run(&run), cks);
}

// ---- the simulator programs ----

/// A tiny trained run on the synthetic dataset, for the evaluation cases (64 px, like its data).
fn tiny_run(d: &Path) -> PathBuf {
    let root = d.join("data");
    dataset(&root);
    let run = d.join("run");
    ok(train(&config(d, &root, &run, "[eval]\nfast_render = true\n"), &[]));
    run
}

fn records(p: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(p).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

fn keys(recs: &[serde_json::Value]) -> Vec<String> {
    let mut k: Vec<String> = recs.iter().map(|r| format!("{} {} {}", r["task"], r["seed"], r["episode"])).collect();
    k.sort();
    k
}

const EVAL: [&str; 10] = ["--tasks", "core:1", "--seeds", "0", "--episodes", "3", "--max-steps", "5", "--workers", "1"];

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn eval_killed_at_seeded_points_records_every_episode_once() {
    let _g = SIM.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let run = tiny_run(d.path());
    let eval = |out: &Path| {
        let mut c = vla();
        c.arg("eval").arg("--checkpoint").arg(&run).args(EVAL).arg("--out").arg(out);
        c
    };
    let clean = d.path().join("clean");
    ok(eval(&clean).output().unwrap());
    let want = keys(&records(&clean.join("episodes.jsonl")));
    assert_eq!(want.len(), 3);

    let out = d.path().join("faulted");
    let mut r = rng();
    let k = r.random_range(1..3);
    let log = out.join("episodes.jsonl");
    let hit =
        kill_when(eval(&out), "eval", || log.is_file() && std::fs::read_to_string(&log).unwrap().lines().count() >= k);
    // A write point inside the report (eval.json / eval.md / success.png) of the rerun.
    let n = r.random_range(1..4);
    let hit2 = killed_at(eval(&out), n);
    eprintln!("eval: killed after {k} episodes ({hit}), at write point {n} ({hit2})");
    ok(eval(&out).output().unwrap());
    assert_eq!(keys(&records(&log)), want, "every planned episode once");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("eval.json")).unwrap()).unwrap();
    assert_eq!((s["planned"].as_u64(), s["missing"].as_u64(), s["failed"].as_u64()), (Some(3), Some(0), Some(0)));
    all_parse(&out);

    // Two evaluations on one --out: the second is refused naming the first's pid.
    let again = d.path().join("two");
    let mut first = eval(&again).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let pid = first.id().to_string();
    let lock = again.join(".vla-lock");
    wait_for(&mut first, "the first evaluation took its output", || {
        std::fs::read_to_string(&lock).is_ok_and(|t| t.trim() == pid)
    });
    let o = eval(&again).output().unwrap();
    assert!(!o.status.success(), "{}", text(&o));
    assert!(text(&o).contains(&format!("is in use by pid {}", first.id())), "{}", text(&o));
    assert!(first.wait().unwrap().success());
    assert_eq!(keys(&records(&again.join("episodes.jsonl"))), want, "the refused one ran no episode");
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn select_killed_at_seeded_points_evaluates_every_checkpoint_once() {
    let _g = SIM.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let run = tiny_run(d.path());
    let select = || {
        let mut c = vla();
        c.arg("select").arg("--run").arg(&run);
        c.args(["--last", "2", "--episodes", "1", "--tasks", "core:1", "--max-steps", "5", "--workers", "1"]);
        c
    };
    let sel = run.join("selection");
    let mut r = rng();
    let k = r.random_range(1..3);
    let count = || walk(&sel).iter().filter(|p| p.ends_with("episodes.jsonl")).map(|p| records(p).len()).sum::<usize>();
    let hit = kill_when(select(), "select", || sel.is_dir() && count() >= k);
    let n = r.random_range(1..6);
    let hit2 = killed_at(select(), n);
    eprintln!("select: killed after {k} episodes ({hit}), at write point {n} ({hit2})");
    ok(select().output().unwrap());
    for ck in ["ckpt-00000012", "ckpt-00000016"] {
        assert_eq!(records(&sel.join(ck).join("episodes.jsonl")).len(), 1, "{ck}: one episode, once");
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("selection.json")).unwrap()).unwrap();
    assert_eq!(s["checkpoints"].as_array().map(Vec::len), Some(2), "{s}");
    let best = std::fs::read_to_string(run.join("best")).unwrap();
    loads(&run.join(best.trim()));
    all_parse(&run);
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn datagen_killed_at_seeded_points_makes_each_demo_once() {
    let _g = SIM.lock().unwrap_or_else(|e| e.into_inner());
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("data");
    let datagen = || {
        let mut c = vla();
        c.args(["datagen", "--tasks", "core:1", "--counts", "2", "--workers", "1", "--fast-render"]);
        c.args(["--image-size", "64", "--no-wrist", "--seed", "3", "--out"]).arg(&out);
        c
    };
    let task = "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate";
    let parts = out.join(".parts").join(task);
    let finished = || {
        std::fs::read_dir(&parts)
            .map(|d| d.flatten().filter(|e| e.path().extension().is_some_and(|x| x == "hdf5")).count())
            .unwrap_or(0)
    };
    let hit = kill_when(datagen(), "datagen", || finished() >= 1);
    // A write point of the rerun (the merge's records).
    let n = rng().random_range(1..3);
    let hit2 = killed_at(datagen(), n);
    eprintln!("datagen: killed after the first demo ({hit}), at write point {n} ({hit2})");
    ok(datagen().output().unwrap());
    let file = out.join(format!("{task}_demo.hdf5"));
    let r = data::format::DatasetReader::open(&file).unwrap();
    assert_eq!(r.num_demos(), 2, "two demos, once each");
    all_parse(&out);
}
