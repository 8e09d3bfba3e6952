//! The `vla` and `train` programs as a user first meets them, without the venv or the simulator:
//! the help lists every subcommand, and mistakes are refused with a message that names what is
//! wrong, before anything is written (a config key that does not exist, a data directory that
//! does not, a demo count of 0, an evaluation directory without its report, a LeRobot feature
//! mapping given for an HDF5 source).
#[path = "support/programs.rs"]
mod programs;

use std::path::Path;
use std::process::{Command, Output};

fn run(program: &Path, args: &[&str]) -> Output {
    Command::new(program).args(args).output().unwrap_or_else(|e| panic!("running {}: {e}", program.display()))
}

fn text(o: &Output) -> String {
    format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// The error line a refused command ends with (`error: ...` on stderr).
fn refused(o: &Output) -> String {
    assert!(!o.status.success(), "accepted:\n{}", text(o));
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    err.lines().find(|l| l.starts_with("error")).unwrap_or_else(|| panic!("no error line:\n{}", text(o))).to_string()
}

/// A small config with the quickstart's sections (configs/quickstart.toml), `extra` appended.
fn config(dir: &Path, data: &Path, out: &Path, extra: &str) -> std::path::PathBuf {
    let p = dir.join("tiny.toml");
    std::fs::write(
        &p,
        format!(
            "[model]\npreset = \"tiny\"\n\n[data]\nroot = \"{}\"\ntasks = \"core:8\"\ncounts = \"2\"\n\n[optim]\nlr = 5e-4\nwarmup_steps = 2\n\n[train]\nout = \"{}\"\nsteps = 4\nbatch_size = 4\n{extra}",
            data.display(),
            out.display()
        ),
    )
    .unwrap();
    p
}

#[test]
fn help_lists_every_subcommand() {
    let o = run(&programs::vla(), &["--help"]);
    assert!(o.status.success(), "{}", text(&o));
    let help = String::from_utf8_lossy(&o.stdout);
    for sub in [
        "sim-check",
        "datagen",
        "augment",
        "inspect",
        "expert-check",
        "train",
        "eval",
        "select",
        "compare",
        "export",
        "plot",
        "report",
        "bench-loader",
        "campaign",
    ] {
        assert!(help.lines().any(|l| l.trim_start().starts_with(&format!("{sub} "))), "{sub} missing:\n{help}");
    }
    assert!(!help.contains("sim-worker"), "the worker subcommand is not for people:\n{help}");
    let o = run(&programs::vla(), &["--version"]);
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), format!("vla {}", env!("CARGO_PKG_VERSION")));
    // `train` is `vla train`: the same options.
    let (a, b) = (run(&programs::train(), &["--help"]), run(&programs::vla(), &["train", "--help"]));
    assert!(a.status.success() && b.status.success(), "{}\n{}", text(&a), text(&b));
    for opt in ["--config", "--set", "--resume"] {
        assert!(String::from_utf8_lossy(&a.stdout).contains(opt), "{}", text(&a));
        assert!(String::from_utf8_lossy(&b.stdout).contains(opt), "{}", text(&b));
    }
    // A subcommand that does not exist is refused with clap's usage error (exit code 2).
    let o = run(&programs::vla(), &["trian"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("trian"), "{}", text(&o));
}

#[test]
fn a_config_key_that_does_not_exist_is_refused_naming_the_key_and_the_file() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("data");
    std::fs::create_dir(&data).unwrap();
    let out = d.path().join("run");
    for (extra, key) in [("chekpoint_every = 2\n", "chekpoint_every"), ("[evall]\nepisodes = 1\n", "evall")] {
        let cfg = config(d.path(), &data, &out, extra);
        for o in [
            run(&programs::train(), &["--config", &cfg.display().to_string()]),
            run(&programs::vla(), &["train", "--config", &cfg.display().to_string()]),
        ] {
            let e = refused(&o);
            assert!(e.contains(key) && e.contains(&cfg.display().to_string()), "{e}");
        }
        assert!(!out.exists(), "a run directory was created");
    }
    // The same for a key given with --set.
    let cfg = config(d.path(), &data, &out, "");
    let e = refused(&run(&programs::train(), &["--config", &cfg.display().to_string(), "--set", "train.stepz=3"]));
    assert!(e.contains("stepz"), "{e}");
    assert!(!out.exists(), "a run directory was created");
}

#[test]
fn training_on_data_that_is_not_there_fails_before_writing_anything() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("run");
    // The data directory does not exist (datagen not run yet).
    let missing = d.path().join("no_data_yet");
    let cfg = config(d.path(), &missing, &out, "");
    let e = refused(&run(&programs::train(), &["--config", &cfg.display().to_string()]));
    assert!(e.contains(&missing.display().to_string()), "{e}");
    assert!(!out.exists(), "a run directory was created");
    // It exists but holds no file of the configured task.
    let empty = d.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let cfg = config(d.path(), &empty, &out, "");
    let e = refused(&run(&programs::train(), &["--config", &cfg.display().to_string()]));
    assert!(e.contains("put_the_cream_cheese_in_the_bowl"), "the missing task is named: {e}");
    assert!(!out.exists(), "a run directory was created");
}

/// `--counts` with a 0 is refused before the output directory is created: a task given no demos
/// belongs out of `--tasks`.
#[test]
fn datagen_refuses_a_count_of_zero_before_writing_anything() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("data");
    for counts in ["0", "2,0", "0,1"] {
        let o = run(
            &programs::vla(),
            &["datagen", "--tasks", "core:1,4", "--counts", counts, "--out", &out.display().to_string()],
        );
        let e = refused(&o);
        assert!(e.contains("count of 0") && e.contains(counts), "--counts {counts}: {e}");
        assert!(!out.exists(), "--counts {counts}: the output directory was created");
    }
}

#[test]
fn inspect_and_compare_name_the_directory_they_cannot_use() {
    let d = tempfile::tempdir().unwrap();
    let empty = d.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let e = refused(&run(&programs::vla(), &["inspect", &empty.display().to_string()]));
    assert!(e.contains(&empty.display().to_string()) && e.contains("no .hdf5"), "{e}");
    let e = refused(&run(
        &programs::vla(),
        &["compare", "--exposed", &empty.display().to_string(), "--reference", &empty.display().to_string()],
    ));
    assert!(e.contains(&empty.display().to_string()), "{e}");
    assert_eq!(std::fs::read_dir(&empty).unwrap().count(), 0, "compare wrote into a directory it refused");
}

#[test]
fn convert_refuses_feature_flags_without_a_lerobot_source_before_writing_anything() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let e = refused(&run(
        &programs::vla(),
        &[
            "convert",
            "--from",
            "libero-hdf5",
            &d.path().display().to_string(),
            "--to",
            "lerobot",
            &out.display().to_string(),
            "--wrist",
            "",
        ],
    ));
    assert!(e.contains("--from lerobot"), "{e}");
    assert!(!out.exists(), "convert wrote {} after refusing", out.display());
}
