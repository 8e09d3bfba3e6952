//! `vla datagen` end to end in the real simulator: a small set of two Core tasks, killed midway and
//! resumed; the files validate and hold the wrist camera; a stored demo replayed from its stored
//! init state succeeds again; a finished task grows by more demos (only under its own --seed);
//! `--dart` records clean labels from perturbed states; a task whose expert keeps failing is given
//! up without losing the others. That given-up run is made once ([`give_up_run`]): its cream
//! cheese demo is also the clean demo the DART one is compared with.
use data::format::DatasetReader;
use sim::{Env, EnvOptions, LocalEnv, Reset};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

mod common;
use common::{datagen_args, venv, wait_for};

fn vla() -> Command {
    venv::command(env!("CARGO_BIN_EXE_vla"))
}

fn finished_parts(dir: &Path) -> usize {
    std::fs::read_dir(dir)
        .map(|d| d.filter_map(|e| e.ok()).filter(|e| e.path().extension().is_some_and(|x| x == "hdf5")).count())
        .unwrap_or(0)
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn datagen_small_set_resumes_after_a_kill_and_replays() {
    let out = tempfile::tempdir().unwrap();
    let args = [&datagen_args("core:1,4", "2,1")[..], &["--seed", "3"]].concat();
    // Start, wait for the first finished demo part, kill.
    let mut child = vla().args(&args).arg("--out").arg(out.path()).spawn().unwrap();
    let parts = out.path().join(".parts").join("pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate");
    wait_for(&mut child, "the first demo part was written", || finished_parts(&parts) >= 1);
    child.kill().unwrap();
    child.wait().unwrap();
    // Rerun: continues where it stopped.
    let st = vla().args(&args).arg("--out").arg(out.path()).output().unwrap();
    let stdout = String::from_utf8_lossy(&st.stdout);
    assert!(st.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&st.stderr));
    let bowl = out.path().join("pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate_demo.hdf5");
    let ketchup = out.path().join("pick_up_the_ketchup_and_place_it_in_the_basket_demo.hdf5");
    let st = vla().arg("inspect").arg(&bowl).arg(&ketchup).output().unwrap();
    let text = String::from_utf8_lossy(&st.stdout);
    assert!(st.status.success(), "{text}");
    assert!(text.contains("2 valid, 0 invalid; 3 demos"), "{text}");
    let r = DatasetReader::open(&bowl).unwrap();
    assert_eq!(r.num_demos(), 2);
    // The wrist camera is recorded by default, at the agentview's size.
    assert_eq!(r.wrist_size(0).unwrap(), Some((64, 64)));
    assert!(r.wrist_frame(0, 0).unwrap().is_some_and(|w| w != r.frame(0, 0).unwrap()));
    assert!(!out.path().join(".parts").exists(), "parts left behind");

    // Replay demo 0 from its init state, without the settle steps (the state is already settled).
    let d = r.read_demo(0).unwrap();
    let opts = EnvOptions { image_size: 64, fast_render: true, settle_steps: 0, ..Default::default() };
    let mut env =
        LocalEnv::open("libero_spatial", "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate", &opts)
            .unwrap();
    env.reset(&Reset::State(d.init_state.clone())).unwrap();
    for a in &d.actions {
        let a: Vec<f32> = a.iter().map(|&v| v as f32).collect();
        env.step(&a).unwrap();
    }
    for _ in 0..10 {
        env.step(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]).unwrap();
    }
    assert!(env.check_success().unwrap(), "replayed demo did not succeed");
    // The layout is not one of the official init states.
    let official = env.init_states().unwrap();
    let nearest = official
        .iter()
        .map(|o| o.iter().zip(&d.init_state).skip(10).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max))
        .fold(f64::INFINITY, f64::min);
    assert!(nearest > 1e-3);
    drop(env);

    // Growing: asking for more demos of a finished task makes only the missing slots; the stored
    // demo stays demo 0, and the other task's file is not touched.
    let ketchup_demo0 = DatasetReader::open(&ketchup).unwrap().read_demo(0).unwrap();
    let bowl_bytes = std::fs::read(&bowl).unwrap();
    let mut grow = args;
    grow[4] = "2,2";
    let st = vla().args(&grow).arg("--out").arg(out.path()).output().unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let stdout = String::from_utf8_lossy(&st.stdout);
    assert!(stdout.contains("1 new demos"), "only the second ketchup demo is new: {stdout}");
    let r = DatasetReader::open(&ketchup).unwrap();
    assert_eq!(r.num_demos(), 2);
    assert_eq!(r.read_demo(0).unwrap(), ketchup_demo0, "the stored demo stays demo 0, unchanged");
    assert_ne!(r.read_demo(1).unwrap().init_state, ketchup_demo0.init_state);
    assert_eq!(std::fs::read(&bowl).unwrap(), bowl_bytes, "a task with enough demos is left alone");
    assert!(!out.path().join(".parts").exists(), "parts left behind after growing");
    // A file recorded with another --seed is not grown (it would mix two datagens), and stays.
    let mut other = grow;
    other[4] = "2,3";
    other[11] = "4";
    let st = vla().args(other).arg("--out").arg(out.path()).output().unwrap();
    let err = String::from_utf8_lossy(&st.stderr);
    assert!(!st.status.success() && err.contains("--seed 4") && err.contains("source_seed"), "{err}");
    assert_eq!(DatasetReader::open(&ketchup).unwrap().num_demos(), 2);
}

/// The run of [`datagen_gives_up_on_a_failing_task_and_still_merges_the_others`]: T6 and T8
/// (cream cheese) under `--seed 5`, `--max-steps 180`, `--max-attempts 2`, made once into Cargo's
/// target tmp directory. Its T8 demo is also the clean demo the DART test compares with: a
/// demo's rollout seed depends on `--seed`, the task and the slot only (`attempt_seed`), and the
/// cream cheese task finishes under the 180-step limit, so it is `core:8`'s first demo under
/// `--seed 5` without `--dart`.
fn give_up_run() -> &'static (PathBuf, Output) {
    static RUN: OnceLock<(PathBuf, Output)> = OnceLock::new();
    RUN.get_or_init(|| {
        let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("datagen_e2e_give_up");
        let _ = std::fs::remove_dir_all(&out);
        let st = vla()
            .args(datagen_args("core:6,8", "2,1"))
            .args(["--seed", "5", "--max-steps", "180", "--max-attempts", "2"])
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        (out, st)
    })
}

/// `--dart`: the same seed gives the same layout and the same first label as a clean demo (the
/// expert sees the same state; the clean one is [`give_up_run`]'s T8 demo), then the executed
/// noise moves the arm off the clean path, so the recorded states differ; a DART demo carries
/// its `dart_sigma`; a sigma outside [0, 1] is refused before anything runs.
#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn datagen_dart_records_clean_labels_from_perturbed_states() {
    let out = tempfile::tempdir().unwrap();
    let run = |dir: &str, dart: &str| {
        let st = vla()
            .args(datagen_args("core:8", "1"))
            .args(["--seed", "5", "--dart", dart])
            .arg("--out")
            .arg(out.path().join(dir))
            .output()
            .unwrap();
        (st.status.success(), String::from_utf8_lossy(&st.stderr).to_string())
    };
    let (ok, err) = run("dart", "0.25");
    assert!(ok, "{err}");
    let file = |dir: &Path| DatasetReader::open(dir.join("put_the_cream_cheese_in_the_bowl_demo.hdf5")).unwrap();
    let (clean, dart) =
        (file(&give_up_run().0).read_demo(0).unwrap(), file(&out.path().join("dart")).read_demo(0).unwrap());
    assert_eq!(clean.init_state, dart.init_state, "same seed, same layout");
    assert_eq!(clean.actions[0], dart.actions[0], "same state, same expert label");
    let ee = |d: &data::format::Demo, t: usize| d.ee_states[t];
    let t = 10.min(clean.len() - 1).min(dart.len() - 1);
    let gap = (0..3).map(|i| (ee(&clean, t)[i] - ee(&dart, t)[i]).powi(2)).sum::<f64>().sqrt();
    assert!(gap > 1e-3, "the executed noise should move the arm off the clean path (gap {gap} m at step {t})");
    assert_eq!(dart.extra.get("dart_sigma"), Some(&data::format::AttrValue::Float(0.25)));
    assert!(!clean.extra.contains_key("dart_sigma"));
    executed_actions_re_derive_and_replay_the_recorded_path(&dart);
    let (ok, err) = run("other", "1.5");
    assert!(!ok && err.contains("--dart 1.5"), "{err}");
}

/// What `vla augment` relies on (`datagen::dart_replay`): the executed actions of a DART demo
/// re-derive from its stored seed; replayed from its stored start they follow the recorded path
/// while its clean labels leave it; a tampered label is reported at its step.
fn executed_actions_re_derive_and_replay_the_recorded_path(dart: &data::format::Demo) {
    use train::cmd::datagen::dart_replay::{executed_actions, RolloutSeed};
    let task = &data::tasks::core_by_index(8).unwrap().task;
    let rs = RolloutSeed::of(&dart.extra).expect("a datagen DART demo names its seed");
    let opts = EnvOptions { image_size: 64, fast_render: true, ..Default::default() };
    let mut env = LocalEnv::open(task.suite.as_str(), task.name, &opts).unwrap();
    let n = 40.min(dart.len());
    let labels: Vec<[f32; 7]> = dart.actions[..n].iter().map(|a| a.map(|v| v as f32)).collect();
    let executed = executed_actions(&mut env, task, rs, &labels, "demo_0").unwrap().expect("re-derives");
    assert_eq!(executed.len(), n);
    assert!(executed.iter().zip(&labels).any(|(e, l)| e != l), "DART noise was executed");
    let mut deviation = |actions: &[[f32; 7]]| {
        env.set_state(&dart.init_state).unwrap();
        let mut worst = 0.0f64;
        for (t, a) in actions.iter().enumerate().take(n - 1) {
            let ee = env.step(a).unwrap().obs.ee_pos;
            let rec = dart.ee_states[t + 1];
            worst = worst.max((0..3).map(|i| (ee[i] - rec[i]).powi(2)).sum::<f64>().sqrt());
        }
        worst
    };
    let (with_executed, with_labels) = (deviation(&executed), deviation(&labels));
    assert!(with_executed < 1e-3, "executed actions leave the recorded path by {with_executed} m");
    assert!(with_labels > 3.0 * with_executed.max(1e-3), "labels {with_labels} m vs executed {with_executed} m");
    let mut tampered = labels.clone();
    tampered[5][0] += 0.1;
    let miss = executed_actions(&mut env, task, rs, &tampered, "demo_0").unwrap().unwrap_err();
    assert_eq!(miss.step, 5, "{miss:?}");
    assert!((miss.diff - 0.1).abs() < 1e-3, "{miss:?}");
    eprintln!("replayed path off the recorded one by {with_executed:.2e} m (executed) vs {with_labels:.2e} m (labels)");
}

/// A task whose expert cannot finish within the step limit (push the plate, 240+ steps, against
/// `--max-steps 180`) is given up after `--max-attempts` without stopping the others: the cream
/// cheese task (under 160 steps) is still recorded and merged, the command fails naming the given-up
/// task and its kept part directory, and `datagen-last-run.json` says where it gave up.
#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn datagen_gives_up_on_a_failing_task_and_still_merges_the_others() {
    let (out, st) = give_up_run();
    let err = String::from_utf8_lossy(&st.stderr);
    assert!(!st.status.success(), "{err}");
    let given_up = err.lines().find(|l| l.contains("were given up")).unwrap_or_else(|| panic!("no error line: {err}"));
    assert!(
        given_up.contains("push_the_plate_to_the_front_of_the_stove (demo 0") && given_up.contains(".parts"),
        "{err}"
    );
    assert!(!given_up.contains("cream_cheese"), "{err}");
    let cheese = DatasetReader::open(out.join("put_the_cream_cheese_in_the_bowl_demo.hdf5")).unwrap();
    assert_eq!(cheese.num_demos(), 1);
    assert!(!out.join("push_the_plate_to_the_front_of_the_stove_demo.hdf5").exists());
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("datagen-last-run.json")).unwrap()).unwrap();
    let push = &report["tasks"][0];
    assert_eq!(push["gave_up_at_demo"], 0, "{report}");
    assert_eq!(push["attempts"], 2, "the task's second demo is not tried: {report}");
    assert!(report["tasks"][1].get("gave_up_at_demo").is_none(), "{report}");
}

/// T3's DART demos (the bowl on the cookie box) re-derive in another process after another
/// history. Before the bridge restored the fixtures' poses on a soft reset, a sampled layout
/// depended on the reset before it, and `vla augment` could not re-run 21 of 45 such demos in one
/// process (another subset in another). Here datagen makes three demos one after another in one
/// worker; this process, after resets of its own, rebuilds each demo's first state from its seed
/// (it must equal the stored one to 1e-9) and re-derives its first labels.
#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn t3_dart_demos_re_derive_after_another_history() {
    use rand::SeedableRng;
    use train::cmd::datagen::dart_replay::{executed_actions, RolloutSeed};
    use train::cmd::datagen::perturb_and_settle;
    let out = tempfile::tempdir().unwrap();
    let st = vla()
        .args(datagen_args("core:3", "3"))
        .args(["--no-wrist", "--seed", "11", "--dart", "0.25", "--out"])
        .arg(out.path())
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let task = &data::tasks::core_by_index(3).unwrap().task;
    let reader = DatasetReader::open(out.path().join(format!("{}_demo.hdf5", task.name))).unwrap();
    let opts = EnvOptions { image_size: 64, fast_render: true, ..Default::default() };
    let mut env = LocalEnv::open(task.suite.as_str(), task.name, &opts).unwrap();
    for (i, history) in [(2usize, 77u64), (0, 5), (1, 123)] {
        let demo = reader.read_demo(i).unwrap();
        let rs = RolloutSeed::of(&demo.extra).expect("a datagen DART demo names its seed");
        env.reset(&Reset::Sampled(history)).unwrap();
        env.reset(&Reset::Sampled(rs.seed)).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(rs.seed);
        perturb_and_settle(&mut env, rs.joint_noise, &mut rng, sim::Frames::Skip).unwrap();
        let start = env.get_state().unwrap();
        let apart = start.iter().zip(&demo.init_state).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        // Measured: 2.3e-3 apart with the old bridge, 2.4e-15 with the fix (the solver's rounding).
        assert!(
            apart < 1e-9,
            "demo_{i} (seed {}): first state {apart:.3e} apart after a reset to seed {history}",
            rs.seed
        );
        let n = 30.min(demo.len());
        let labels: Vec<[f32; 7]> = demo.actions[..n].iter().map(|a| a.map(|v| v as f32)).collect();
        let what = format!("demo_{i}");
        let got = executed_actions(&mut env, task, rs, &labels, &what).unwrap();
        assert!(got.is_ok(), "{what} (seed {}) did not re-derive after a reset to seed {history}: {got:?}", rs.seed);
    }
}
