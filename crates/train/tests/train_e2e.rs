//! The trainer end to end through the `train` binary: determinism, exact resume after a kill
//! (with `train.keep_checkpoints` changed on resume) and after a stop by SIGTERM,
//! fine-tuning from a checkpoint with new instructions, bad configs, a NaN stop, the wrist camera
//! refused on data without it, wrist + chunks + augmentation deterministic and resumable, and
//! the validation loss over held-out demos (`data.val_demos`) deterministic and resumable.
mod common;
use common::*;
use std::path::{Path, PathBuf};

#[test]
fn same_config_and_seed_give_identical_losses() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset(&root);
    let (a, b) = (d.path().join("a"), d.path().join("b"));
    for out in [&a, &b] {
        let o = train(&config(d.path(), &root, out, ""), &[]);
        assert!(o.status.success(), "{}", text(&o));
    }
    let (la, lb) = (losses(&a), losses(&b));
    assert_eq!(la.len(), 16);
    assert_eq!(la, lb);
    assert!(la.iter().all(|(_, l)| l.is_finite()));
    for f in [
        "config.toml",
        "tokenizer.json",
        "norm_stats.json",
        "dataset_spec.json",
        "last",
        "ckpt-00000016/model.safetensors",
        "ckpt-00000016/optimizer.safetensors",
        "ckpt-00000016/state.json",
    ] {
        assert!(a.join(f).exists(), "{f} missing");
    }
    // An existing run is never overwritten without --resume.
    let o = train(&config(d.path(), &root, &a, ""), &[]);
    assert!(!o.status.success() && text(&o).contains("--resume"), "{}", text(&o));
}

#[test]
fn a_killed_run_resumes_exactly() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset(&root);
    let extra = "";
    let (full, killed) = (d.path().join("full"), d.path().join("killed"));
    let steps = ["--set", "train.steps=240", "--set", "train.checkpoint_every=40", "--set", "train.log_every=1"];
    let o = train(&config(d.path(), &root, &full, extra), &steps);
    assert!(o.status.success(), "{}", text(&o));
    let cfg = config(d.path(), &root, &killed, extra);
    let mut child =
        std::process::Command::new(env!("CARGO_BIN_EXE_train")).arg("--config").arg(&cfg).args(steps).spawn().unwrap();
    // Killed as soon as the first checkpoint is published (the event), with 200 steps to go.
    wait_for(&mut child, "the first checkpoint", || killed.join("last").exists());
    child.kill().unwrap();
    child.wait().unwrap();
    let last = std::fs::read_to_string(killed.join("last")).unwrap();
    assert_ne!(last.trim(), "ckpt-00000240", "the run finished before it was killed");
    // train.keep_checkpoints may change on resume; it does not change the losses.
    let o = train(&cfg, &[&steps[..], &["--resume", "--set", "train.keep_checkpoints=2"]].concat());
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(losses(&killed), losses(&full), "resumed losses differ from the uninterrupted run");
    assert_eq!(checkpoints(&full), ["ckpt-00000160", "ckpt-00000200", "ckpt-00000240"], "default keep_checkpoints = 3");
    assert_eq!(checkpoints(&killed), ["ckpt-00000200", "ckpt-00000240"]);
}

#[test]
fn a_stopped_run_checkpoints_where_it_stopped_and_resumes_exactly() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset(&root);
    let (full, stopped) = (d.path().join("full"), d.path().join("stopped"));
    // Every checkpoint kept, so a stop's left behind would show.
    let steps =
        sets(&["train.steps=240", "train.checkpoint_every=40", "train.log_every=1", "train.keep_checkpoints=10"]);
    let o = train(&config(d.path(), &root, &full, ""), &steps);
    assert!(o.status.success(), "{}", text(&o));
    let cfg = config(d.path(), &root, &stopped, "");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_train"))
        .arg("--config")
        .arg(&cfg)
        .args(&steps)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut child = child;
    // SIGTERM once a step past the first checkpoint is logged (the event), off the 40-step grid.
    let logged =
        |n: usize| std::fs::read_to_string(stopped.join("metrics.jsonl")).is_ok_and(|t| t.lines().count() >= n);
    wait_for(&mut child, "step 45's metrics line", || logged(45));
    let st = std::process::Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(st.success());
    let o = child.wait_with_output().unwrap();
    assert!(!o.status.success(), "a stopped run reports failure: {}", text(&o));
    let last = std::fs::read_to_string(stopped.join("last")).unwrap();
    let at: usize = last.trim().trim_start_matches("ckpt-").parse().unwrap();
    assert!(at < 240, "the run finished before the signal arrived");
    assert!(text(&o).contains(&format!("stopped by a signal after step {at} of 240")), "{}", text(&o));
    assert!(text(&o).contains("--resume"), "{}", text(&o));
    let state = std::fs::read_to_string(stopped.join(last.trim()).join("state.json")).unwrap();
    let stop_mark = serde_json::from_str::<serde_json::Value>(&state).unwrap()["stopped"] == serde_json::json!(true);
    assert_eq!(stop_mark, !at.is_multiple_of(40), "{state}");
    // Resumed from the stop's step: the same losses as the uninterrupted run, and the same
    // checkpoints kept (the stop's is retired by the next regular one).
    let o = train(&cfg, &[&steps[..], &["--resume"]].concat());
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains(&format!("resuming {} at step {at}", stopped.display())), "{}", text(&o));
    assert_eq!(losses(&stopped), losses(&full), "resumed losses differ from the uninterrupted run");
    assert_eq!(checkpoints(&stopped), checkpoints(&full));
    assert_eq!(checkpoints(&full).len(), 6);
}

fn checkpoints(run: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(run)
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with("ckpt-"))
        .collect();
    v.sort();
    v
}

#[test]
fn fine_tuning_from_a_checkpoint_with_new_instructions() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset(&root);
    let pre = d.path().join("pre");
    let o = train(&config(d.path(), &root, &pre, ""), &["--set", "data.tasks=core:4", "--set", "data.counts=3"]);
    assert!(o.status.success(), "{}", text(&o));
    // Fine-tune on another task, with APA-formatted instructions the pretraining set never had.
    let ft = d.path().join("ft");
    let extra = format!("init_from = \"{}\"\n", pre.join("last").display());
    let cfg = config(d.path(), &root, &ft, "");
    let text_cfg = std::fs::read_to_string(&cfg).unwrap().replace("seed = 5\n", &format!("seed = 5\n{extra}"));
    std::fs::write(&cfg, text_cfg).unwrap();
    let o = train(
        &cfg,
        &sets(&[
            "data.tasks=core:1",
            "data.counts=4",
            "data.format_instructions=true",
            "optim.schedule=constant",
            "optim.lr=1e-4",
        ]),
    );
    assert!(o.status.success(), "{}", text(&o));
    let out = text(&o);
    assert!(!out.contains("[UNK]"), "fine-tuning instructions hit unknown words: {out}");
    let st: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ft.join("ckpt-00000016/state.json")).unwrap()).unwrap();
    assert_eq!(st["optimizer_t"], 16, "fine-tuning must start with a fresh optimizer");
    assert_eq!(
        std::fs::read_to_string(ft.join("tokenizer.json")).unwrap(),
        std::fs::read_to_string(pre.join("tokenizer.json")).unwrap()
    );
    // Starting from pretrained weights: the first fine-tuning loss is below a fresh model's.
    let fresh = d.path().join("fresh");
    let o = train(
        &config(d.path(), &root, &fresh, ""),
        &["--set", "data.tasks=core:1", "--set", "data.counts=4", "--set", "data.format_instructions=true"],
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(losses(&ft)[0].1 < losses(&fresh)[0].1, "{:?} vs {:?}", losses(&ft)[0], losses(&fresh)[0]);
}

#[test]
fn bad_configs_fail_before_any_work() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset(&root);
    let out = d.path().join("bad");
    let cfg = config(d.path(), &root, &out, "");
    for (args, needle) in [
        (vec!["--set", "data.sampler=3"], "sampler"),
        (vec!["--set", "data.q=1.5"], "data.q"),
        (vec!["--set", "data.root=/no/such/dataset"], "/no/such/dataset"),
        (vec!["--set", "train.batch_size=0"], "batch_size"),
        (vec!["--set", "model.preset=huge"], "huge"),
    ] {
        let o = train(&cfg, &args);
        assert!(!o.status.success(), "{args:?} was accepted");
        assert!(text(&o).contains(needle), "{args:?}: {}", text(&o));
        assert!(!out.exists(), "{args:?}: a run directory was created");
    }
    let o = train(&d.path().join("missing.toml"), &[]);
    assert!(!o.status.success() && text(&o).contains("missing.toml"));
}

#[test]
fn a_diverging_loss_stops_the_run_and_keeps_the_last_checkpoint() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset(&root);
    let out = d.path().join("nan");
    let o = train(
        &config(d.path(), &root, &out, ""),
        &sets(&[
            "optim.lr=1e30",
            "optim.min_lr=0",
            "optim.grad_clip=0",
            "optim.warmup_steps=0",
            "optim.schedule=constant",
            "train.checkpoint_every=1",
        ]),
    );
    let t = text(&o);
    assert!(!o.status.success(), "a diverging run succeeded: {t}");
    assert!(t.contains("loss became"), "{t}");
    assert!(out.join("last").exists(), "the last good checkpoint is gone");
}

#[test]
fn use_wrist_on_data_without_wrist_fails_before_training_naming_the_file() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset(&root);
    let out = d.path().join("wrist");
    let o = train(&config(d.path(), &root, &out, ""), &["--set", "model.use_wrist=true"]);
    let t = text(&o);
    assert!(!o.status.success(), "use_wrist on wrist-less data was accepted: {t}");
    assert!(t.contains(&root.display().to_string()) && t.contains("_demo.hdf5"), "no file named: {t}");
    assert!(t.contains("data/demo_") && t.contains("/obs/eye_in_hand_rgb"), "no dataset named: {t}");
    assert!(!out.exists(), "a run directory was created");
}

/// Trains `on` (the config of `common::config` plus these overrides) into `<dir>/a` and `<dir>/b`,
/// and into `<dir>/r` stopped after the first checkpoint (step 4) and resumed with `--resume`;
/// asserts that b and r log a's training and validation losses. Returns a. `on` must set a
/// constant schedule after warm-up, so that the stopped run has the same schedule.
fn train_twice_and_resumed(dir: &Path, root: &Path, on: &[&str]) -> PathBuf {
    let (a, b, r) = (dir.join("a"), dir.join("b"), dir.join("r"));
    for out in [&a, &b] {
        let o = train(&config(dir, root, out, ""), on);
        assert!(o.status.success(), "{}", text(&o));
    }
    let lines = |run: &Path| (losses(run), metric(run, "val_loss"));
    assert_eq!(lines(&a), lines(&b), "same seed, different losses");
    let rc = config(dir, root, &r, "");
    let o = train(&rc, &[on, &["--set", "train.steps=4"]].concat());
    assert!(o.status.success(), "{}", text(&o));
    let o = train(&rc, &[on, &["--resume"]].concat());
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(lines(&r), lines(&a), "resumed losses differ from the uninterrupted run");
    a
}

#[test]
fn wrist_chunks_and_augmentation_train_deterministically_and_resume_exactly() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset_with_wrist(&root);
    let on = sets(&[
        "model.use_wrist=true",
        "model.use_proprio=true",
        "model.chunk=4",
        "data.augment_shift_px=4",
        "data.augment_color_jitter=0.2",
        "train.steps=8",
        // Constant after warm-up, so a run stopped at step 4 and resumed to 8 has the same schedule.
        "optim.schedule=constant",
    ]);
    let a = train_twice_and_resumed(d.path(), &root, &on);
    assert_eq!(losses(&a).len(), 8);
    let cfg = std::fs::read_to_string(a.join("config.toml")).unwrap();
    assert!(cfg.contains("augment_shift_px = 4") && cfg.contains("augment_color_jitter = 0.2"), "{cfg}");
    // Another seed draws other augmentations (and another initialisation): other losses.
    let c = d.path().join("c");
    let o = train(&config(d.path(), &root, &c, ""), &[&on[..], &["--set", "train.seed=6"]].concat());
    assert!(o.status.success(), "{}", text(&o));
    assert_ne!(losses(&c), losses(&a));
}

#[test]
fn validation_loss_on_held_out_demos_is_deterministic_and_resumes_exactly() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset_with_wrist(&root);
    // Wrist, chunks and training augmentation on: validation frames must be decoded the same
    // way without augmentation, and must not disturb the training stream.
    let on = sets(&[
        "model.use_wrist=true",
        "model.chunk=4",
        "data.augment_shift_px=4",
        "data.val_demos=1",
        "data.val_max_frames=20",
        "train.steps=8",
        "optim.schedule=constant",
    ]);
    let a = train_twice_and_resumed(d.path(), &root, &on);
    let b = d.path().join("b");
    // Validation at every checkpoint (checkpoint_every = 4) and the last step, on its own lines.
    let val = metric(&a, "val_loss");
    assert_eq!(val.iter().map(|v| v.0).collect::<Vec<_>>(), [4, 8], "{val:?}");
    assert!(val.iter().all(|v| v.1.is_finite() && v.1 > 0.0));
    // 24 + 20 held-out frames, at most 20: every 3rd frame, 8 + 7.
    assert_eq!(metric(&a, "val_samples"), [(4, 15.0), (8, 15.0)]);
    assert_eq!(metric(&a, "val_action_token_accuracy").len(), 2);
    assert_eq!(losses(&a).len(), 8);
    // One demo per task held out, recorded in the spec, the same in both runs.
    let spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("dataset_spec.json")).unwrap()).unwrap();
    for (t, kept) in spec["tasks"].as_array().unwrap().iter().zip([3, 2]) {
        assert_eq!(t["demos"].as_array().unwrap().len(), kept, "{t}");
        let held = t["val_demos"].as_array().unwrap();
        assert_eq!(held.len(), 1, "{t}");
        assert!(!t["demos"].as_array().unwrap().contains(&held[0]), "{t}");
    }
    assert_eq!(
        std::fs::read_to_string(a.join("dataset_spec.json")).unwrap(),
        std::fs::read_to_string(b.join("dataset_spec.json")).unwrap()
    );
    // `vla plot` draws the run (default RUN_DIR/training.png).
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_vla")).arg("plot").arg(&a).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert!(image::open(a.join("training.png")).is_ok(), "{}", text(&o));
    // A task with fewer than val_demos + 1 demos fails before any work: explicit counts in the
    // config check, `all` once the files are read.
    let bad = d.path().join("bad");
    for counts in ["data.counts=4,3", "data.counts=all"] {
        let o = train(&config(d.path(), &root, &bad, ""), &["--set", "data.val_demos=3", "--set", counts]);
        let t = text(&o);
        assert!(!o.status.success(), "{counts}: accepted: {t}");
        assert!(t.contains("data.val_demos") && t.contains("at least 4"), "{counts}: {t}");
        assert!(!bad.exists(), "{counts}: a run directory was created");
    }
}
