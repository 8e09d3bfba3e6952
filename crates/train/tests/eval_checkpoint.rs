//! A tiny trained policy evaluated end to end: `vla datagen` writes two demos of Core task 1 at
//! 64 px, `vla train` fits the tiny preset for 20 steps, and `vla eval` rolls the checkpoint out
//! for one short episode in the real simulator with KV-cached decoding, taking the render size
//! from the training data and the prompt from the run config.
mod common;
use common::venv;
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

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn a_tiny_trained_checkpoint_runs_closed_loop() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("data");
    let run = d.path().join("run");
    let out = d.path().join("eval");
    let s = |p: &Path| p.display().to_string();
    ok(vla(&[
        "datagen",
        "--tasks",
        "core:1",
        "--counts",
        "2",
        "--image-size",
        "64",
        "--fast-render",
        "--workers",
        "1",
        "--out",
        &s(&data),
    ]));
    let cfg = d.path().join("tiny.toml");
    std::fs::write(
        &cfg,
        format!(
            "[model]\npreset = \"tiny\"\n[data]\nroot = \"{}\"\ntasks = \"core:1\"\ncounts = \"2\"\n[train]\nout = \"{}\"\nsteps = 20\nbatch_size = 16\nlog_every = 5\ncheckpoint_every = 10\n[optim]\nwarmup_steps = 5\n[eval]\ntasks = \"core:1\"\nepisodes = 1\nseeds = [4]\nmax_steps = 12\nworkers = 1\nfast_render = true\n",
            s(&data),
            s(&run)
        ),
    )
    .unwrap();
    ok(vla(&["train", "--config", &s(&cfg)]));
    // Every evaluation setting comes from the checkpoint's [eval] section and its training data.
    let text = ok(vla(&["eval", "--checkpoint", &s(&run.join("last")), "--out", &s(&out)]));
    assert!(text.contains("policy inference"), "{text}");
    let rec: serde_json::Value =
        serde_json::from_str(std::fs::read_to_string(out.join("episodes.jsonl")).unwrap().trim()).unwrap();
    assert!(rec["error"].is_null(), "{rec}");
    assert_eq!(rec["seed"], 4);
    assert_eq!(rec["max_steps"], 12);
    assert!(rec["steps"].as_u64().unwrap() >= 1);
    assert!(rec["policy_s"].as_f64().unwrap() > 0.0, "the model ran");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("eval.json")).unwrap()).unwrap();
    assert_eq!((s["planned"].as_u64(), s["ran"].as_u64(), s["failed"].as_u64()), (Some(1), Some(1), Some(0)));
    let m = &s["manifest"];
    assert_eq!(
        (m["policy"].as_str(), m["render_size"].as_u64(), m["fast_render"].as_bool()),
        (Some("vla"), Some(64), Some(true)),
        "{m}"
    );
    assert_eq!(m["instructions"], "original");
    assert!(m["checkpoint"].as_str().unwrap().contains("ckpt-"), "{m}");
    let t = &s["tasks"][0];
    assert_eq!(t["instruction"], "pick up the black bowl next to the plate and place it on the plate");
    assert_eq!(t["train_demos"], 2);
    assert_eq!(t["group"], "head", "a single trained task is all head");
    assert!(s["timing"]["policy_ms_per_step"].as_f64().unwrap() > 0.0);

    // Chunk execution: this K = 1 checkpoint executes one action per query (H = K = 1), and
    // the manifest says so.
    assert_eq!(m["action_execution"], serde_json::json!({"chunk": 1, "action_horizon": 1, "ensemble_decay": null}));
    assert_eq!(rec["queries"], rec["steps"], "one forward pass per step");
    assert!(s["timing"]["policy_ms_per_query"].as_f64().unwrap() > 0.0);
    let ckpt = s_(&run.join("last"));
    // Another execution on the same --out is refused, naming the setting.
    let o = vla(&["eval", "--checkpoint", &ckpt, "--out", &s_(&out), "--ensemble"]);
    let t = format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(!o.status.success() && t.contains("action_execution"), "{t}");
    // H outside 1..=K is refused with the range.
    let o = vla(&["eval", "--checkpoint", &ckpt, "--out", &s_(&d.path().join("h2")), "--action-horizon", "2"]);
    let t = format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(!o.status.success() && t.contains("--action-horizon 2") && t.contains("1..=1"), "{t}");
    // Ensembling with K = 1 averages one prediction per step: the same episode as H = 1.
    let ens = d.path().join("eval-ensemble");
    ok(vla(&["eval", "--checkpoint", &ckpt, "--out", &s_(&ens), "--ensemble"]));
    let e: serde_json::Value =
        serde_json::from_str(std::fs::read_to_string(ens.join("episodes.jsonl")).unwrap().trim()).unwrap();
    assert_eq!(
        (&e["steps"], &e["success"], &e["approach_step"]),
        (&rec["steps"], &rec["success"], &rec["approach_step"])
    );
    assert_eq!(e["queries"], e["steps"]);
    let es: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(ens.join("eval.json")).unwrap()).unwrap();
    assert_eq!(es["manifest"]["action_execution"]["ensemble_decay"], 0.01);
}

fn s_(p: &Path) -> String {
    p.display().to_string()
}
