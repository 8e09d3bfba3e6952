//! The user pipeline end to end on a tiny set, through the real programs in the real LIBERO, as
//! the README runs it: `vla datagen` (Core task 8, two demos at 64 px) → `vla inspect` → `train`
//! (the tiny preset for 20 steps, a config with the quickstart's sections) → `vla eval` of the
//! checkpoint (one episode, every setting from the checkpoint's `[eval]` section and its
//! training data, KV-cached decoding) → the same with `--ensemble`, and the scripted experts
//! through the same harness → `vla compare` of the policy against the experts, and of its
//! ensembled evaluation against its plain one. Every step's files are checked, and the figures
//! it prints against the files it wrote. About 45 s on 2 cores (datagen is half of it); each
//! step's time goes to stderr (`--nocapture`).
//!
//! (This was crates/train/tests/eval_checkpoint.rs, datagen → train → eval; it moved here and
//! grew the inspect, compare and printed-figure steps rather than being duplicated.)
#[path = "support/programs.rs"]
mod programs;
use test_support::venv;

use data::format::DatasetReader;
use serde_json::Value;
use std::path::Path;
use std::process::Output;

const TASK: &str = "libero_goal/put_the_cream_cheese_in_the_bowl";
const FILE: &str = "put_the_cream_cheese_in_the_bowl_demo.hdf5";
/// The language of the task's BDDL file, which the demo file records (LIBERO's wording).
const FILE_LANGUAGE: &str = "put the cream cheese on the bowl";
/// The task's instruction, which the policy trains and is evaluated with.
const INSTRUCTION: &str = "put the cream cheese in the bowl";
/// The policy's step limit (its `[eval] max_steps`): a short episode is enough to exercise it.
const MAX_STEPS: u64 = 12;
/// The experts' step limit: they need about 105 steps on this task.
const EXPERT_STEPS: &str = "200";

fn vla(args: &[&str]) -> Output {
    venv::command(programs::vla()).args(args).output().expect("running vla")
}

fn text(o: &Output) -> String {
    format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// The command's stdout; panics with all it printed unless it succeeded.
fn ok(o: Output) -> String {
    assert!(o.status.success(), "{}", text(&o));
    String::from_utf8_lossy(&o.stdout).to_string()
}

/// Logs how long a step took (for the run time in the test's output; nothing waits on it).
fn took(step: &str, since: &mut std::time::Instant) {
    eprintln!("[pipeline] {step}: {:.1} s", since.elapsed().as_secs_f64());
    *since = std::time::Instant::now();
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The cells of the markdown table row whose first cells are `first` (e.g. `["tail", "T8"]`).
fn row(md: &str, first: &[&str]) -> Vec<String> {
    md.lines()
        .map(|l| l.trim().trim_matches('|').split('|').map(|c| c.trim().to_string()).collect::<Vec<_>>())
        .find(|cells| cells.len() > first.len() && cells.iter().zip(first).all(|(c, f)| c == f))
        .unwrap_or_else(|| panic!("no row {first:?} in:\n{md}"))
}

/// The value of column `name` in a row of the table `md` (found by its header line).
fn cell<'a>(md: &str, r: &'a [String], name: &str) -> &'a str {
    let header: Vec<&str> = md
        .lines()
        .find(|l| l.starts_with("| ") && l.contains(name))
        .unwrap_or_else(|| panic!("no header with {name}:\n{md}"))
        .trim()
        .trim_matches('|')
        .split('|')
        .map(str::trim)
        .collect();
    let i = header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name} in {header:?}"));
    &r[i]
}

fn pct(v: &Value) -> String {
    v.as_f64().map(|x| format!("{:.1}", 100.0 * x)).unwrap_or_else(|| "-".into())
}

fn prob(v: &Value) -> String {
    v.as_f64().map(|x| format!("{x:.3}")).unwrap_or_else(|| "-".into())
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn datagen_inspect_train_eval_compare_on_a_tiny_set() {
    venv::require();
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("data");
    let run = d.path().join("run");
    let mut clock = std::time::Instant::now();

    // 1. Demonstrations from the scripted expert, wrist camera on by default.
    let datagen = [
        "datagen",
        "--tasks",
        "core:8",
        "--counts",
        "2",
        "--image-size",
        "64",
        "--fast-render",
        "--workers",
        "2",
        "--seed",
        "5",
        "--out",
        &s(&data),
    ];
    let out = ok(vla(&datagen));
    let r: Vec<&str> = out
        .lines()
        .find(|l| l.starts_with(TASK))
        .unwrap_or_else(|| panic!("no row for {TASK}:\n{out}"))
        .split_whitespace()
        .collect();
    let (demos, attempts, frames): (usize, usize, usize) =
        (r[1].parse().unwrap(), r[2].parse().unwrap(), r[5].parse().unwrap());
    assert_eq!(demos, 2, "{out}");
    assert!(attempts >= 2 && frames > 0, "{out}");
    assert!(out.contains("2 new demos in "), "{out}");
    let file = data.join(FILE);
    let reader = DatasetReader::open(&file).unwrap();
    assert_eq!(reader.num_demos(), 2);
    assert_eq!(reader.wrist_size(0).unwrap(), Some((64, 64)));
    let lens: usize = (0..2).map(|i| reader.read_demo(i).unwrap().len()).sum();
    assert_eq!(lens, frames, "the printed frames are the file's");
    let last_run = json(&data.join("datagen-last-run.json"));
    assert_eq!(last_run["new_demos"], 2);
    assert_eq!(last_run["tasks"][0]["frames"], frames);
    assert!(!data.join(".parts").exists(), "part files left behind");
    // A rerun finds every task's file and has nothing to do.
    let again = ok(vla(&datagen));
    assert!(again.contains("0 new demos in "), "{again}");
    assert_eq!(DatasetReader::open(&file).unwrap().num_demos(), 2);
    took("datagen", &mut clock);

    // 2. The files validate, and inspect counts what datagen printed.
    let out = ok(vla(&["inspect", &s(&data)]));
    assert!(out.contains(&format!("1 file(s): 1 valid, 0 invalid; 2 demos, {frames} frames")), "{out}");
    let line = out.lines().find(|l| l.starts_with("ok ")).unwrap_or_else(|| panic!("{out}"));
    assert!(line.contains(&format!("\"{FILE_LANGUAGE}\"")) && line.contains("64x64 (+wrist 64x64)"), "{out}");
    took("inspect", &mut clock);

    // 3. Training: a config with the quickstart's sections, written next to the data.
    let cfg = d.path().join("tiny.toml");
    std::fs::write(
        &cfg,
        format!(
            "[model]\npreset = \"tiny\"\n\n[data]\nroot = \"{}\"\ntasks = \"core:8\"\ncounts = \"2\"\nstream = \"natural\"\n\n[optim]\nlr = 5e-4\nmin_lr = 5e-5\nschedule = \"cosine\"\nwarmup_steps = 5\n\n[train]\nout = \"{}\"\nsteps = 20\nbatch_size = 16\nseed = 0\nlog_every = 5\ncheckpoint_every = 10\n\n[eval]\ntasks = \"core:8\"\nepisodes = 1\nseeds = [4]\nmax_steps = {MAX_STEPS}\nworkers = 1\nfast_render = true\n",
            s(&data),
            s(&run)
        ),
    )
    .unwrap();
    let o = venv::command(programs::train()).arg("--config").arg(&cfg).env("RAYON_NUM_THREADS", "2").output().unwrap();
    let out = ok(o);
    let metrics: Vec<Value> = std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .filter(|v: &Value| v.get("loss").is_some())
        .collect();
    let steps: Vec<u64> = metrics.iter().map(|m| m["step"].as_u64().unwrap()).collect();
    assert_eq!(steps, [5, 10, 15, 20]);
    assert!(metrics.iter().all(|m| m["loss"].as_f64().unwrap().is_finite()));
    let last_loss = metrics[3]["loss"].as_f64().unwrap();
    assert!(
        out.contains(&format!("trained {}: 20 steps, last loss {last_loss:.4}, ", s(&run))),
        "the printed loss is the last logged one ({last_loss:.4}):\n{out}"
    );
    assert!(out.trim_end().ends_with(&s(&run.join("ckpt-00000020"))), "{out}");
    assert_eq!(std::fs::read_to_string(run.join("last")).unwrap().trim(), "ckpt-00000020");
    for f in [
        "config.toml",
        "dataset_spec.json",
        "norm_stats.json",
        "tokenizer.json",
        "ckpt-00000010",
        "ckpt-00000020/model.safetensors",
    ] {
        assert!(run.join(f).exists(), "{f} missing from the run directory");
    }
    let spec = json(&run.join("dataset_spec.json"));
    assert_eq!(spec["tasks"][0]["task"], TASK);
    assert_eq!(spec["tasks"][0]["demos"].as_array().map(Vec::len), Some(2));

    took("train", &mut clock);

    // 4. Closed-loop evaluation: every setting from the checkpoint's [eval] section and its data.
    let eval = d.path().join("eval");
    let ckpt = s(&run.join("last"));
    let out = ok(vla(&["eval", "--checkpoint", &ckpt, "--out", &s(&eval)]));
    let rec: Value =
        serde_json::from_str(std::fs::read_to_string(eval.join("episodes.jsonl")).unwrap().trim()).unwrap();
    assert!(rec["error"].is_null(), "{rec}");
    assert_eq!(rec["seed"], 4);
    assert_eq!(rec["max_steps"], MAX_STEPS);
    assert!(rec["steps"].as_u64().unwrap() >= 1);
    assert!(rec["policy_s"].as_f64().unwrap() > 0.0, "the model ran");
    let summary = json(&eval.join("eval.json"));
    assert_eq!(
        (summary["planned"].as_u64(), summary["ran"].as_u64(), summary["failed"].as_u64()),
        (Some(1), Some(1), Some(0))
    );
    let m = &summary["manifest"];
    assert_eq!(
        (m["policy"].as_str(), m["render_size"].as_u64(), m["fast_render"].as_bool()),
        (Some("vla"), Some(64), Some(true)),
        "{m}"
    );
    assert_eq!(m["instructions"], "original");
    assert!(m["checkpoint"].as_str().unwrap().contains("ckpt-00000020"), "{m}");
    let t = &summary["tasks"][0];
    assert_eq!(t["instruction"], INSTRUCTION);
    assert_eq!(t["train_demos"], 2);
    assert_eq!(t["group"], "tail", "a trained Core task is grouped by the LIBERO-Core-LT counts");
    assert!(summary["timing"]["policy_ms_per_step"].as_f64().unwrap() > 0.0);
    assert!(out.contains("policy inference"), "{out}");
    // The printed table is eval.md, and its T8 row holds eval.json's figures.
    let md = std::fs::read_to_string(eval.join("eval.md")).unwrap();
    assert!(out.contains(md.trim()), "the printed table differs from eval.md:\n{out}\n---\n{md}");
    let r = row(&md, &["T8"]);
    assert_eq!(cell(&md, &r, "group"), "tail");
    assert_eq!(cell(&md, &r, "demos"), "2");
    assert_eq!(cell(&md, &r, "n"), "1");
    assert_eq!(cell(&md, &r, "success %"), pct(&t["success_rate"]));
    for k in ["n_appr", "n_exec", "n_succ"] {
        assert_eq!(cell(&md, &r, k), t["counts"][k].to_string(), "{k}");
    }
    assert_eq!(cell(&md, &r, "p_appr"), prob(&t["p_appr"]));
    assert!(eval.join("success.png").exists());

    took("eval", &mut clock);

    // Chunk execution: this K = 1 checkpoint executes one action per query (H = K = 1), and the
    // manifest says so.
    assert_eq!(m["action_execution"], serde_json::json!({"chunk": 1, "action_horizon": 1, "ensemble_decay": null}));
    assert_eq!(rec["queries"], rec["steps"], "one forward pass per step");
    assert!(summary["timing"]["policy_ms_per_query"].as_f64().unwrap() > 0.0);
    // Another execution on the same --out is refused, naming the setting.
    let o = vla(&["eval", "--checkpoint", &ckpt, "--out", &s(&eval), "--ensemble"]);
    assert!(!o.status.success() && text(&o).contains("action_execution"), "{}", text(&o));
    // H outside 1..=K is refused with the range.
    let o = vla(&["eval", "--checkpoint", &ckpt, "--out", &s(&d.path().join("h2")), "--action-horizon", "2"]);
    let t = text(&o);
    assert!(!o.status.success() && t.contains("--action-horizon 2") && t.contains("1..=1"), "{t}");
    // Ensembling with K = 1 averages one prediction per step: the same episode as H = 1.
    let ens = d.path().join("eval-ensemble");
    ok(vla(&["eval", "--checkpoint", &ckpt, "--out", &s(&ens), "--ensemble"]));
    let e: Value = serde_json::from_str(std::fs::read_to_string(ens.join("episodes.jsonl")).unwrap().trim()).unwrap();
    assert_eq!(
        (&e["steps"], &e["success"], &e["approach_step"]),
        (&rec["steps"], &rec["success"], &rec["approach_step"])
    );
    assert_eq!(e["queries"], e["steps"]);
    assert_eq!(json(&ens.join("eval.json"))["manifest"]["action_execution"]["ensemble_decay"], 0.01);

    took("eval --ensemble and refusals", &mut clock);

    // 5. The scripted experts through the same harness, as the reference, with the step limit
    // they need.
    let expert = d.path().join("eval-expert");
    let out = ok(vla(&[
        "eval",
        "--policy",
        "expert",
        "--tasks",
        "core:8",
        "--episodes",
        "1",
        "--seeds",
        "4",
        "--max-steps",
        EXPERT_STEPS,
        "--workers",
        "1",
        "--fast-render",
        "--image-size",
        "64",
        "--out",
        &s(&expert),
    ]));
    let x = json(&expert.join("eval.json"));
    assert_eq!(x["tasks"][0]["success_rate"], 1.0, "the expert solves the task:\n{out}");

    took("eval --policy expert", &mut clock);

    // 6. vla compare: the policy against the experts (Fig. 1's degradation), and its ensembled
    // evaluation against its plain one (the same episode: every relative risk 100 %).
    let cmp = d.path().join("compare-expert");
    let out = ok(vla(&["compare", "--exposed", &s(&eval), "--reference", &s(&expert), "--out", &s(&cmp)]));
    let md = std::fs::read_to_string(cmp.join("compare.md")).unwrap();
    assert!(out.contains(md.trim()), "the printed table differs from compare.md:\n{out}\n---\n{md}");
    let warning = md.lines().find(|l| l.contains("different protocols")).unwrap_or_else(|| panic!("{md}"));
    assert!(
        warning.ends_with(&format!(
            "protocols: step_limit: {MAX_STEPS} vs {EXPERT_STEPS}; action_execution: chunk 1, horizon 1 vs -"
        )),
        "the step limit and the chunk execution differ, render, seeds and episodes do not:\n{md}"
    );
    let c = json(&cmp.join("compare.json"));
    let row0 = &c["rows"][0];
    assert_eq!(row0["task"], TASK);
    assert_eq!(row0["group"], "tail");
    let exposed_t = &summary["tasks"][0];
    assert_eq!(row0["exposed"]["counts"], exposed_t["counts"]);
    assert_eq!(row0["reference"]["counts"], x["tasks"][0]["counts"]);
    let r = row(&md, &["tail", "T8"]);
    // Success: mean ± std over seeds (one seed here).
    assert_eq!(cell(&md, &r, "ref success %"), "100.0 ± 0.0");
    assert_eq!(cell(&md, &r, "exp success %"), format!("{} ± 0.0", pct(&exposed_t["success_rate"])));
    assert_eq!(cell(&md, &r, "exp p_appr"), prob(&exposed_t["p_appr"]));
    assert_eq!(cell(&md, &r, "ref p_appr"), "0.000", "the expert approaches");
    let degradation = 1.0 - exposed_t["success_rate"].as_f64().unwrap();
    assert_eq!(row0["degradation"].as_f64(), Some(degradation));
    assert_eq!(cell(&md, &r, "degradation %"), format!("{:.1}", 100.0 * degradation));
    let rr = &row0["rr_appr"];
    let shown = format!("{:.1}{}", 100.0 * rr["rr"].as_f64().unwrap(), if rr["corrected"] == true { "*" } else { "" });
    assert_eq!(cell(&md, &r, "RR_appr %"), shown);
    assert!(md.contains(&format!("({} of 1 for RR_appr,", c["rr_appr_tasks"])), "{md}");
    let png = std::fs::read(cmp.join("degradation.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "degradation.png is a PNG");
    assert!(out.contains(&format!("wrote {}", s(&cmp.join("compare.json")))), "{out}");

    let cmp = d.path().join("compare-ensemble");
    let out = ok(vla(&["compare", "--exposed", &s(&ens), "--reference", &s(&eval), "--out", &s(&cmp)]));
    let c = json(&cmp.join("compare.json"));
    assert_eq!(c["rows"][0]["exposed"], c["rows"][0]["reference"], "the same episode");
    let r = row(&out, &["tail", "T8"]);
    let rr = cell(&out, &r, "RR_appr %");
    assert!(rr == "100.0" || rr == "100.0*", "{out}");
    // The two evaluations differ in their chunk execution only, and the report says so.
    let warning = out.lines().find(|l| l.contains("different protocols")).unwrap_or_else(|| panic!("{out}"));
    assert!(
        warning.ends_with("protocols: action_execution: chunk 1, temporal ensemble m = 0.01 vs chunk 1, horizon 1"),
        "{out}"
    );
    assert_eq!(c["rows"][0]["degradation"], Value::Null, "no reference success: undefined");
    assert!(!cmp.join("degradation.png").exists(), "no chart without a reference success");
    took("compare", &mut clock);
}
