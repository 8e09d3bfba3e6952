//! APA (paper §IV) end to end in the real simulator, on expert demos made by `vla datagen` here:
//! Step 1 segments end at the object; `vla augment` grafts a tail object into a head scene, the
//! grafted frames really show it (and only it changed), the fixtures and the arm path are the
//! source demo's, a rerun is a no-op, and the trainer reads the output with both instruction
//! rules; a DART head demo's graft replays its executed actions on the recorded path. Small on
//! purpose: 64x64, fast render, one graft per run. Needs scripts/setup.sh.
mod common;
use common::{datagen_args, kill_when, venv};
use data::analysis::phases::ApproachRule;
use data::apa::{approach_end, CutRule};
use data::format::{AttrValue, DatasetReader, Image};
use data::task_set::DemoCount;
use data::training_set::{SetSpec, TrainingSet};
use sim::graft::body_pose_in_mjcf;
use sim::{Env, EnvOptions, LocalEnv, Reset};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use train::eval::rollout::object_box;

const BOWL_TASK: &str = "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate";
const CHEESE_TASK: &str = "put_the_cream_cheese_in_the_bowl";

fn vla() -> Command {
    venv::command(env!("CARGO_BIN_EXE_vla"))
}

/// Two bowl demos (head task, Core 1) and one cream-cheese demo (tail task, Core 8), made afresh
/// once per test run under Cargo's target tmp directory.
fn dataset() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("apa_pipeline_data");
        let _ = std::fs::remove_dir_all(&dir);
        let st = vla()
            .args(datagen_args("core:1,8", "2,1"))
            .args(["--seed", "5", "--out"])
            .arg(&dir)
            .output()
            .expect("run vla datagen");
        assert!(
            st.status.success(),
            "datagen failed (run scripts/setup.sh if the venv is missing):\n{}",
            String::from_utf8_lossy(&st.stderr)
        );
        dir
    })
}

fn opts() -> EnvOptions {
    EnvOptions { image_size: 64, fast_render: true, settle_steps: 0, ..Default::default() }
}

fn dist_xy(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn step1_segments_of_expert_demos_end_at_the_object() {
    let root = dataset();
    for (suite, task, object) in
        [("libero_spatial", BOWL_TASK, "akita_black_bowl_1"), ("libero_goal", CHEESE_TASK, "cream_cheese_1")]
    {
        let r = DatasetReader::open(root.join(format!("{task}_demo.hdf5"))).unwrap();
        let mut env = LocalEnv::open(suite, task, &opts()).unwrap();
        for i in 0..r.num_demos() {
            let actions = r.actions(i).unwrap();
            let grip = r.proprio(i).unwrap().gripper_states;
            let end = approach_end("demo", &actions, &grip, CutRule::GripperAction).unwrap();
            let end_q = approach_end("demo", &actions, &grip, CutRule::GripperQpos { min_drop: 5e-3 }).unwrap();
            assert!(
                end_q >= end && end_q <= end + 2,
                "{task} demo {i}: gripper command closes at {end}, fingers at {end_q}"
            );
            let states = r.states(i).unwrap();
            let start = env.set_state(&states[0]).unwrap().ee_pos;
            let obs = env.set_state(&states[end]).unwrap();
            let obj = env.object_pose(object).unwrap().pos;
            let (dxy, dz) = (dist_xy(obs.ee_pos, obj), obs.ee_pos[2] - obj[2]);
            println!(
                "{task} demo {i}: approach {end} of {} steps ends {dxy:.3} m beside, {dz:+.3} m above {object}",
                actions.len()
            );
            let bx = object_box(env.object_extent(object).unwrap());
            assert!(
                ApproachRule::default().near(obs.ee_pos, obj, &bx),
                "{task} demo {i}: the cut at {end} is {dxy:.3} m / {dz:+.3} m from {object}"
            );
            assert!(dxy < 0.07 && (-0.05..0.2).contains(&dz));
            assert!(
                dist_xy(start, obj) > 0.1 || start[2] - obj[2] > 0.15,
                "{task} demo {i}: the segment starts at the object already"
            );
            assert!(
                obs.gripper_qpos[0] - obs.gripper_qpos[1] > 0.06,
                "{task} demo {i}: the gripper is not open at the cut"
            );
        }
    }
}

fn changed_pixels(a: &Image, b: &Image, threshold: u8) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for y in 0..a.h {
        for x in 0..a.w {
            let (p, q) = (a.pixel(y, x), b.pixel(y, x));
            if p.iter().zip(q.iter()).any(|(u, v)| u.abs_diff(*v) > threshold) {
                out.push((y, x));
            }
        }
    }
    out
}

fn text(r: &DatasetReader, key: &str) -> String {
    match r.demo_extra(0).unwrap().get(key) {
        Some(AttrValue::Text(t)) => t.clone(),
        other => panic!("{key}: {other:?}"),
    }
}

fn write_config(dir: &Path, root: &Path) -> PathBuf {
    write_config_counts(dir, root, "2,1")
}

fn write_config_counts(dir: &Path, root: &Path, counts: &str) -> PathBuf {
    write_config_full(dir, root, counts, 1)
}

fn write_config_full(dir: &Path, root: &Path, counts: &str, n_aug: usize) -> PathBuf {
    let cfg = format!(
        "[data]\nroot = \"{}\"\ntasks = \"core:1,8\"\ncounts = \"{counts}\"\naugmented = \"{}\"\nformat_instructions = true\n\
         [train]\nsteps = 1\n[apa]\nn_aug = {n_aug}\nimage_size = 64\nfast_render = true\nworkers = 1\n",
        root.display(),
        dir.join("aug").display()
    );
    let path = dir.join("apa.toml");
    std::fs::write(&path, cfg).unwrap();
    path
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn augment_grafts_the_tail_object_into_the_head_scene() {
    let root = dataset();
    let work = tempfile::tempdir().unwrap();
    let cfg = write_config(work.path(), root);
    let st = vla().args(["augment", "--config"]).arg(&cfg).output().unwrap();
    let stdout = String::from_utf8_lossy(&st.stdout).to_string();
    assert!(st.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&st.stderr));
    println!("{stdout}");
    let out = work.path().join("aug");
    let file = out.join(format!("{CHEESE_TASK}_apa.hdf5"));
    let r = DatasetReader::open(&file).unwrap();
    assert_eq!(r.num_demos(), 1);
    assert_eq!(r.header().language_instruction(), Some("approach the cream cheese"));
    assert_eq!(text(&r, "apa_tail_task"), format!("libero_goal/{CHEESE_TASK}"));
    assert_eq!(text(&r, "apa_tail_object"), "cream_cheese_1");
    assert_eq!(text(&r, "apa_head_task"), format!("libero_spatial/{BOWL_TASK}"));
    let graft = r.read_demo(0).unwrap();
    let h = DatasetReader::open(text(&r, "apa_head_file")).unwrap();
    let hi = h.demo_names().iter().position(|n| *n == text(&r, "apa_head_demo")).unwrap();
    let src = h.read_demo(hi).unwrap();
    let n = graft.len();
    assert!(n >= 10 && n <= src.len(), "graft of {n} steps from a {}-step demo", src.len());
    assert_eq!(graft.actions[..], src.actions[..n], "the head segment's actions");

    // The frames really show the tail object and nothing else changed: every changed pixel of the
    // first frame lies in one small box (the bowl's place, now the cream cheese's).
    let changed = changed_pixels(&graft.agentview[0], &src.agentview[0], 40);
    let (ys, xs): (Vec<usize>, Vec<usize>) = changed.iter().copied().unzip();
    let span = |v: &[usize]| v.iter().max().unwrap_or(&0) - v.iter().min().unwrap_or(&0) + 1;
    println!("first frame: {} pixels changed in a {}x{} box", changed.len(), span(&ys), span(&xs));
    assert!(changed.len() >= 12, "the grafted object is not visible ({} pixels changed)", changed.len());
    assert!(
        span(&ys) <= 20 && span(&xs) <= 20,
        "changes spread over {}x{} pixels: the scene around the object differs",
        span(&ys),
        span(&xs)
    );

    // Fixtures are where the source episode had them; the arm follows the source path.
    for body in ["wooden_cabinet_1_main", "flat_stove_1_main"] {
        let (a, b) =
            (body_pose_in_mjcf(&graft.model_file, body).unwrap(), body_pose_in_mjcf(&src.model_file, body).unwrap());
        assert!(a.pos.iter().zip(b.pos).all(|(x, y)| (x - y).abs() < 1e-5), "{body}: {:?} vs {:?}", a.pos, b.pos);
    }
    for t in 0..n {
        let d = dist_xy(graft.ee_states[t][..3].try_into().unwrap(), src.ee_states[t][..3].try_into().unwrap());
        assert!(d < 1e-3, "step {t}: end effector {d:.4} m off the source path");
    }

    // The grafted scene holds the object with its pose observation, at the head object's x, y.
    let bddl = out.join("bddl").join(format!("{BOWL_TASK}+{CHEESE_TASK}.bddl"));
    let o = EnvOptions { bddl_override: Some(bddl.display().to_string()), ..opts() };
    let mut env = LocalEnv::open("libero_spatial", BOWL_TASK, &o).unwrap();
    assert!(env.info().movable_objects.iter().any(|m| m == "cream_cheese_1"));
    assert!(!env.info().movable_objects.iter().any(|m| m == "akita_black_bowl_1"));
    assert_eq!(env.info().primary_object(), Some("cream_cheese_1"));
    env.reset(&Reset::State(graft.init_state.clone())).unwrap();
    let cheese = env.object_pose("cream_cheese_1").unwrap().pos;
    let mut head = LocalEnv::open("libero_spatial", BOWL_TASK, &opts()).unwrap();
    head.reset(&Reset::State(src.init_state.clone())).unwrap();
    let bowl = head.object_pose("akita_black_bowl_1").unwrap().pos;
    assert!(dist_xy(cheese, bowl) < 1e-6, "cheese at {cheese:?}, the source's bowl at {bowl:?}");
    let last = graft.ee_states[n - 1];
    let bx = object_box(env.object_extent("cream_cheese_1").unwrap());
    assert!(
        ApproachRule::default().near([last[0], last[1], last[2]], cheese, &bx),
        "the grafted demo does not end near the cheese"
    );

    // A rerun is a no-op; the sheet is there.
    let mtime = std::fs::metadata(&file).unwrap().modified().unwrap();
    let st = vla().args(["augment", "--config"]).arg(&cfg).output().unwrap();
    let again = String::from_utf8_lossy(&st.stdout);
    assert!(st.status.success() && again.contains("up to date"), "{again}");
    assert_eq!(std::fs::metadata(&file).unwrap().modified().unwrap(), mtime);
    let sheet = image::open(out.join("contact_sheet.png")).unwrap();
    assert_eq!(
        (sheet.width(), sheet.height()),
        (2 + 6 * (192 + 2) + 10, 2 + 192 + 2),
        "one tail row of six 64-pixel frames scaled 3x"
    );

    // The trainer takes it: "approach the X" with formatting on, the tail's own instruction off.
    let tasks = data::task_set::parse_task_set("core:1,8").unwrap();
    let counts = [DemoCount::Exactly(2), DemoCount::Exactly(1)];
    for (format, want) in [(true, "approach the cream cheese"), (false, "put the cream cheese in the bowl")] {
        let spec =
            SetSpec { augmented_dir: Some(&out), format_instructions: format, ..SetSpec::new(root, &tasks, &counts) };
        let set = TrainingSet::build(&spec).unwrap();
        let aug: Vec<_> = set.demos.iter().filter(|d| d.augmented).collect();
        assert!(!aug.is_empty());
        let cheese_aug = aug.iter().find(|d| set.task_ids[d.task].ends_with(CHEESE_TASK)).expect("cream cheese graft");
        assert_eq!(set.instructions[cheese_aug.instruction], want);
        assert_eq!(cheese_aug.actions.len(), n);
    }
}

/// A DART head demo (`vla datagen --dart`) records clean labels while the simulator executed
/// label + noise. `vla augment` re-derives the executed actions once in the head task's own
/// scene (kept under `executed/`), so the graft replays the recorded path: no deflection before
/// the grafted object is touched, ~0 deviation (the labels leave the path at step 1). The
/// augmented demo still records the clean labels, and a resumed run reuses the executed actions.
/// One bowl demo (head), no tail demo needed.
#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn augment_replays_a_dart_head_demo_on_its_recorded_path() {
    let work = tempfile::tempdir().unwrap();
    let root = work.path().join("dart");
    let st = vla()
        .args(datagen_args("core:1", "1"))
        .args(["--seed", "5", "--dart", "0.25", "--out"])
        .arg(&root)
        .output()
        .unwrap();
    assert!(st.status.success(), "datagen --dart failed:\n{}", String::from_utf8_lossy(&st.stderr));
    let cfg = write_config_counts(work.path(), &root, "1,1");
    let st = vla().args(["augment", "--config"]).arg(&cfg).output().unwrap();
    let stdout = String::from_utf8_lossy(&st.stdout).to_string();
    assert!(st.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&st.stderr));
    println!("{stdout}");
    let out = work.path().join("aug");
    assert!(out.join("executed").join(BOWL_TASK).join("demo_0.json").exists(), "executed actions kept");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("apa-manifest.json")).unwrap()).unwrap();
    let rec = &m["records"][0];
    println!("record: {rec}");
    let (touched, deflected) = (rec["touched_at"].as_u64(), rec["deflected_at"].as_u64());
    assert!(
        deflected.is_none() || touched.is_some_and(|t| t <= deflected.unwrap_or(0)),
        "the arm left the source path (at {deflected:?}) before the object was touched (at {touched:?})"
    );
    if touched.is_none() {
        assert!(rec["max_path_deviation_m"].as_f64().unwrap() < 1e-4, "{rec}");
    }
    // The kept demo: on the source path until its end (the cut before any touch), clean labels.
    let r = DatasetReader::open(out.join(format!("{CHEESE_TASK}_apa.hdf5"))).unwrap();
    let graft = r.read_demo(0).unwrap();
    let src = DatasetReader::open(root.join(format!("{BOWL_TASK}_demo.hdf5"))).unwrap().read_demo(0).unwrap();
    let n = graft.len();
    assert!(n >= 10, "graft of {n} steps");
    assert_eq!(graft.actions[..], src.actions[..n], "the augmented demo records the clean labels");
    let dev = (0..n)
        .map(|t| (0..3).map(|i| (graft.ee_states[t][i] - src.ee_states[t][i]).powi(2)).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    println!("{n} steps kept, max end-effector deviation from the source path {dev:.2e} m");
    assert!(dev < 1e-4, "the grafted replay leaves the DART demo's path by {dev} m");

    // A run that stops before the merge resumes without re-deriving: the attempt is redone from
    // the stored executed actions, with the same outcome.
    let executed = out.join("executed").join(BOWL_TASK).join("demo_0.json");
    let mtime = std::fs::metadata(&executed).unwrap().modified().unwrap();
    std::fs::remove_file(out.join(format!("{CHEESE_TASK}_apa.hdf5"))).unwrap();
    let st = vla().args(["augment", "--config"]).arg(&cfg).output().unwrap();
    let stderr = String::from_utf8_lossy(&st.stderr).to_string();
    assert!(st.status.success() && stderr.contains("0 DART head segments"), "{stderr}");
    assert_eq!(std::fs::metadata(&executed).unwrap().modified().unwrap(), mtime);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("apa-manifest.json")).unwrap()).unwrap();
    for key in ["touched_at", "deflected_at", "max_path_deviation_m", "verdict"] {
        assert_eq!(m["records"][0][key], rec[key], "{key} after the resume");
    }
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn states_map_by_joint_name_and_fixture_poses_travel_between_real_scenes() {
    let mut head = LocalEnv::open("libero_spatial", BOWL_TASK, &opts()).unwrap();
    head.reset(&Reset::Sampled(3)).unwrap();
    let hs = head.get_state().unwrap();
    // MuJoCo saves the model loaded last in the process, so read it before opening another scene.
    let xml = head.model_xml().unwrap();
    let bddl = head.info().bddl_content.clone();
    let g = sim::graft::graft_bddl(&bddl, "akita_black_bowl_1", "ketchup", None, "approach the ketchup").unwrap();
    let path = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(path.path(), &g.text).unwrap();
    let o = EnvOptions { bddl_override: Some(path.path().display().to_string()), ..opts() };
    let mut graft = LocalEnv::open("libero_spatial", BOWL_TASK, &o).unwrap();
    let (hl, gl) = (head.scene_layout().unwrap(), graft.scene_layout().unwrap());
    assert_eq!(hl.state_len(), gl.state_len(), "a swapped object keeps the state length");
    assert_ne!(
        hl.joints.iter().map(|j| &j.name).collect::<Vec<_>>(),
        gl.joints.iter().map(|j| &j.name).collect::<Vec<_>>()
    );

    graft.reset(&Reset::Sampled(4)).unwrap();
    let gs = graft.get_state().unwrap();
    let others = ["akita_black_bowl_2", "cookies_1", "glazed_rim_porcelain_ramekin_1", "plate_1"];
    let mapped =
        sim::graft::map_state_by_joint_name(&hl, &hs, &gl, &gs, &["ketchup_1_joint0"], &["akita_black_bowl_1_joint0"])
            .unwrap();
    let obs = graft.set_state(&mapped).unwrap();
    let hobs = head.set_state(&hs).unwrap();
    assert_eq!(obs.joint_pos, hobs.joint_pos);
    for o in others {
        let (a, b) = (graft.object_pose(o).unwrap().pos, head.object_pose(o).unwrap().pos);
        assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9), "{o}: {a:?} vs {b:?}");
    }
    // Copying the vector as is is accepted and scrambles the scene.
    graft.set_state(&hs).unwrap();
    let moved = others
        .iter()
        .map(|o| dist_xy(graft.object_pose(o).unwrap().pos, head.object_pose(o).unwrap().pos))
        .fold(0.0, f64::max);
    assert!(moved > 0.01, "the naive copy moved no object by more than {moved:.4} m");

    // Fixture poses: the stored MJCF holds the sampled ones; copying them by body moves the
    // grafted scene's cabinet and stove onto the head scene's.
    let bodies: Vec<String> = hl.fixtures.iter().map(|f| f.root_body.clone()).collect();
    assert!(bodies.iter().any(|b| b.starts_with("wooden_cabinet_1")), "{bodies:?}");
    let live = head.body_poses(&bodies).unwrap();
    let mut copied = Vec::new();
    for (b, p) in bodies.iter().zip(&live) {
        let saved = body_pose_in_mjcf(&xml, b).unwrap();
        assert!(
            saved
                .pos
                .iter()
                .zip(p.pos)
                .chain(saved.quat_wxyz.iter().zip(p.quat_wxyz))
                .all(|(x, y)| (x - y).abs() < 1e-5),
            "{b}: {saved:?} vs {p:?}"
        );
        copied.push((b.clone(), saved));
    }
    let before = graft.object_pose("wooden_cabinet_1").unwrap().pos;
    let target = head.object_pose("wooden_cabinet_1").unwrap().pos;
    assert!(dist_xy(before, target) > 1e-4, "the two sampled layouts put the cabinet at the same place");
    graft.set_body_poses(&copied).unwrap();
    let after = graft.object_pose("wooden_cabinet_1").unwrap().pos;
    assert!(dist_xy(after, target) < 1e-5, "cabinet at {after:?}, head scene's at {target:?}");
}

/// Each kept graft of an augmented file: (head demo, number of steps), in file order.
fn grafts(out: &Path) -> Vec<(String, usize)> {
    let r = DatasetReader::open(out.join(format!("{CHEESE_TASK}_apa.hdf5"))).unwrap();
    (0..r.num_demos())
        .map(|i| {
            let head = match r.demo_extra(i).unwrap().get("apa_head_demo") {
                Some(AttrValue::Text(t)) => t.clone(),
                other => panic!("demo {i}: apa_head_demo {other:?}"),
            };
            (head, r.read_demo(i).unwrap().len())
        })
        .collect()
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn augment_killed_after_a_seeded_number_of_attempts_keeps_every_graft_once() {
    use rand::{Rng, SeedableRng};
    let root = dataset();
    let clean = tempfile::tempdir().unwrap();
    let run = |dir: &Path| {
        let mut c = vla();
        c.args(["augment", "--config"]).arg(write_config_full(dir, root, "2,1", 2));
        c
    };
    let o = run(clean.path()).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let want = grafts(&clean.path().join("aug"));
    assert_eq!(want.len(), 2, "two head demos, two grafts: {want:?}");

    let faulted = tempfile::tempdir().unwrap();
    let parts = faulted.path().join("aug").join(".parts").join(CHEESE_TASK);
    let attempts = || {
        std::fs::read_dir(&parts)
            .map(|d| d.flatten().filter(|e| e.file_name().to_string_lossy().starts_with("attempt_")).count())
            .unwrap_or(0)
    };
    let k = rand_chacha::ChaCha8Rng::seed_from_u64(43).random_range(1..=2);
    let hit = kill_when(run(faulted.path()), "augment", || attempts() >= k);
    println!("augment: killed after {k} attempt record(s): {hit}");
    let o = run(faulted.path()).output().unwrap();
    assert!(o.status.success(), "the rerun: {}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(grafts(&faulted.path().join("aug")), want, "the same grafts, each once");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(faulted.path().join("aug").join("apa-manifest.json")).unwrap())
            .unwrap();
    let c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(clean.path().join("aug").join("apa-manifest.json")).unwrap())
            .unwrap();
    let count = |v: &serde_json::Value| v["records"].as_array().map(Vec::len);
    assert!(count(&c).is_some_and(|n| n >= 2), "{c}");
    assert_eq!(count(&m), count(&c), "every attempt recorded once");
    assert_eq!(m["complete"], serde_json::Value::Bool(true));
}
