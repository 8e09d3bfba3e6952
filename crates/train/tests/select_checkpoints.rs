//! Checkpoint selection end to end: `vla datagen` writes two fast-rendered demos of
//! Core task 1, `vla train` fits the tiny preset for 20 steps with a checkpoint every 10, and
//! `vla select` rolls both checkpoints out for one sampled-layout episode each in the real
//! simulator. Checks `selection.json`, the `best` pointer, that the episodes never started from
//! an official init state, that a rerun skips the recorded episodes, and that `vla eval
//! --checkpoint RUN/best` works with the render mode taken from the training data (the run
//! config does not set `[eval] fast_render`).
mod common;
use common::{datagen_args, venv};
use std::path::Path;
use std::process::Output;

fn vla(args: &[&str]) -> Output {
    venv::command(env!("CARGO_BIN_EXE_vla")).args(args).output().expect("running vla")
}

fn ok(o: Output) -> String {
    let t = format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "{t}");
    t
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn select_picks_a_best_checkpoint_from_sampled_layouts_and_resumes() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("data");
    let run = d.path().join("run");
    let s = |p: &Path| p.display().to_string();
    ok(vla(&[&datagen_args("core:1", "2")[..], &["--out", &s(&data)]].concat()));
    let cfg = d.path().join("tiny.toml");
    std::fs::write(
        &cfg,
        format!(
            "[model]\npreset = \"tiny\"\n[data]\nroot = \"{}\"\ntasks = \"core:1\"\ncounts = \"2\"\n[train]\nout = \"{}\"\nsteps = 20\nbatch_size = 16\nlog_every = 5\ncheckpoint_every = 10\n[optim]\nwarmup_steps = 5\n[eval]\ntasks = \"core:1\"\nepisodes = 1\nseeds = [4]\nmax_steps = 12\nworkers = 1\n",
            s(&data),
            s(&run)
        ),
    )
    .unwrap();
    ok(vla(&["train", "--config", &s(&cfg)]));
    let select =
        ["select", "--run", &s(&run), "--episodes", "1", "--tasks", "core:1", "--max-steps", "20", "--workers", "1"];
    let text = ok(vla(&select));
    assert!(text.contains("| step |") && text.contains("**best**"), "{text}");

    let sel = json(&run.join("selection.json"));
    let rows = sel["checkpoints"].as_array().unwrap();
    assert_eq!(rows.iter().map(|r| r["step"].as_u64().unwrap()).collect::<Vec<_>>(), vec![10, 20], "{sel}");
    let mut seeds = Vec::new();
    for r in rows {
        let t = &r["tasks"][0];
        assert_eq!((t["n"].as_u64(), r["failed"].as_u64(), r["missing"].as_u64()), (Some(1), Some(0), Some(0)), "{r}");
        assert!(t["successes"].as_u64().unwrap() <= 1);
        assert!(r["mean_success"].is_number());
        seeds.push(t["layout_seeds"].clone());
    }
    assert_eq!(seeds[0], seeds[1], "every checkpoint sees the same layouts");
    assert_eq!(seeds[0].as_array().map(|a| a.len()), Some(1));
    let best = sel["best"].as_u64().unwrap() as usize;
    // The rule on these rows: the highest mean success; among equals, the latest step.
    let top = rows.iter().map(|r| r["mean_success"].as_f64().unwrap()).fold(f64::NEG_INFINITY, f64::max);
    let rule = rows.iter().filter(|r| r["mean_success"].as_f64() == Some(top)).filter_map(|r| r["step"].as_u64()).max();
    assert_eq!(Some(best as u64), rule, "best does not follow the rule on {rows:?}");
    let pointer = std::fs::read_to_string(run.join("best")).unwrap();
    assert_eq!(pointer, format!("ckpt-{best:08}"), "same format as last");
    assert!(std::fs::read_to_string(run.join("selection.md")).unwrap().contains("ties go to the later checkpoint"));

    // The episodes started from sampled layouts, never from an official init state, under the
    // training data's render mode.
    let ep_log = run.join("selection").join("ckpt-00000010").join("episodes.jsonl");
    let before = std::fs::read_to_string(&ep_log).unwrap();
    let rec: serde_json::Value = serde_json::from_str(before.trim()).unwrap();
    assert!(rec["error"].is_null() && rec["init"].is_null(), "{rec}");
    assert_eq!(rec["layout_seed"], seeds[0][0]);
    assert_eq!(rec["max_steps"], 20);
    let m = json(&run.join("selection").join("ckpt-00000010").join("eval_config.json"));
    assert_eq!((m["fast_render"].as_bool(), m["render_size"].as_u64()), (Some(true), Some(64)), "{m}");
    assert!(m["starts"].as_str().unwrap().starts_with("sampled"), "{m}");

    // A rerun runs nothing new and writes the same selection.
    let again = ok(vla(&select));
    assert!(again.contains("step 10: 0 new episodes, 1 already recorded"), "{again}");
    assert!(again.contains("step 20: 0 new episodes, 1 already recorded"), "{again}");
    assert_eq!(std::fs::read_to_string(&ep_log).unwrap(), before);
    assert_eq!(json(&run.join("selection.json"))["best"], sel["best"]);

    // `vla eval --checkpoint RUN/best` with no other flag: the best checkpoint, fast-rendered
    // because the training data was.
    let out = d.path().join("eval");
    ok(vla(&["eval", "--checkpoint", &s(&run.join("best")), "--out", &s(&out)]));
    let e = json(&out.join("eval.json"));
    assert!(e["manifest"]["checkpoint"].as_str().unwrap().ends_with(pointer.as_str()), "{e}");
    assert_eq!(e["manifest"]["fast_render"], true);
    assert!(e["manifest"].get("starts").is_none(), "the reported evaluation uses official init states");
    let r: serde_json::Value =
        serde_json::from_str(std::fs::read_to_string(out.join("episodes.jsonl")).unwrap().lines().next().unwrap())
            .unwrap();
    assert!(r["init"].is_u64() && r.get("layout_seed").is_none(), "{r}");
    // --no-fast-render forces the other mode (and so needs another --out).
    let o = vla(&["eval", "--checkpoint", &s(&run.join("best")), "--out", &s(&out), "--no-fast-render"]);
    let t = format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(!o.status.success() && t.contains("fast_render"), "{t}");
}
