//! The Rust control loop (`SimLoop::Rust`) against robosuite's own `env.step` (`SimLoop::Python`)
//! in the real LIBERO simulator (they need scripts/setup.sh). From the same state and action,
//! one control step of each must end in the same qpos / qvel within 1e-9, on several Core scenes
//! and at steps of a scripted expert's episode that move freely, close the gripper and push or
//! hold an object; a Python step after a Rust one must continue from what the Rust step left.
//! Some contact steps are discontinuous in robosuite itself: a 1e-14 nudge of its start (or a
//! `set_state` round trip) moves its own result by 1e-6..1e-2. There the Rust step must stay
//! within 10x of that own sensitivity, which the test measures and prints.
//! Over whole episodes the divergence is measured and printed (contacts amplify round-off) and the
//! expert's success must not change. `SIM_LOOP_SCENE=ketchup` reruns one scene.
use sim::expert::{expert_for, run_episode};
use sim::{Env, EnvOptions, Frames, LocalEnv, Observation, Reset, SimLoop};

use test_support::venv;

/// One scene per skill family: rim-grasped bowl, a grocery item, a pushed plate, the wine rack.
const SCENES: [(&str, &str); 4] = [
    ("libero_spatial", "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate"),
    ("libero_object", "pick_up_the_ketchup_and_place_it_in_the_basket"),
    ("libero_goal", "push_the_plate_to_the_front_of_the_stove"),
    ("libero_goal", "put_the_wine_bottle_on_the_rack"),
];

const TOLERANCE: f64 = 1e-9;

/// [`SCENES`], or those whose task name contains `$SIM_LOOP_SCENE` (to rerun one).
fn scenes() -> Vec<(&'static str, &'static str)> {
    let only = std::env::var("SIM_LOOP_SCENE").unwrap_or_default();
    SCENES.iter().copied().filter(|(_, t)| t.contains(only.as_str())).collect()
}

fn open(suite: &str, task: &str, sim_loop: SimLoop) -> LocalEnv {
    venv::require();
    let opts = EnvOptions { image_size: 64, fast_render: true, sim_loop, ..Default::default() };
    LocalEnv::open(suite, task, &opts).unwrap_or_else(|e| panic!("opening {suite}/{task}: {e}"))
}

/// The largest |a - b| over the flattened states (time, qpos, qvel).
fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "states of different lengths");
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

fn obs_diff(a: &Observation, b: &Observation) -> f64 {
    let v = |o: &Observation| -> Vec<f64> {
        o.ee_pos.iter().chain(&o.ee_quat).chain(&o.gripper_qpos).chain(&o.joint_pos).copied().collect()
    };
    max_diff(&v(a), &v(b))
}

/// An expert episode in robosuite's loop without frames: actions, the state before each action
/// and the observation after it.
struct Recorded {
    actions: Vec<[f32; 7]>,
    states: Vec<Vec<f64>>,
    obs: Vec<Observation>,
    grasp_step: Option<usize>,
}

fn record(env: &mut LocalEnv, suite: &str, task: &str, max_steps: usize) -> Recorded {
    let mut expert = expert_for(suite, task, 11).unwrap();
    let mut obs = env.reset_with(&Reset::Init(0), Frames::Skip).unwrap();
    let mut r = Recorded { actions: Vec::new(), states: Vec::new(), obs: Vec::new(), grasp_step: None };
    while r.actions.len() < max_steps {
        let a = expert.act(env, &obs).unwrap();
        if expert.finished() {
            break;
        }
        r.states.push(env.get_state().unwrap());
        r.actions.push(a);
        obs = env.step_with(&a, Frames::Skip).unwrap().obs;
        r.obs.push(obs.clone());
    }
    r.states.push(env.get_state().unwrap());
    r.grasp_step = expert.grasp_started();
    r
}

/// Steps worth checking: the first, the gripper's first closing command and a few steps into the
/// grasp (fingers meeting the object), contact while carrying or pushing, and near the end.
fn checkpoints(r: &Recorded) -> Vec<usize> {
    let n = r.actions.len();
    let close = r.actions.iter().position(|a| a[6] > 0.0).unwrap_or(n / 2);
    let grasp = r.grasp_step.unwrap_or(close);
    let mut ks = vec![0, close, close + 6, grasp + 10, (grasp + n) / 2, n.saturating_sub(2)];
    ks.retain(|&k| k + 1 < n);
    ks.sort_unstable();
    ks.dedup();
    ks
}

/// Resets and replays the recorded actions before step `k` in robosuite's loop.
fn replay(env: &mut LocalEnv, rec: &Recorded, k: usize) {
    env.set_sim_loop(SimLoop::Python);
    env.reset_with(&Reset::Init(0), Frames::Skip).unwrap();
    for a in &rec.actions[..k] {
        env.step_with(a, Frames::Skip).unwrap();
    }
    // robosuite is deterministic: the replay reaches the recorded state bit for bit.
    assert_eq!(env.get_state().unwrap(), rec.states[k], "the Python replay to step {k} differs");
}

/// How far robosuite's own step `k` moves from the recorded one when its start is disturbed at
/// round-off level: the state written back unchanged (`set_state`: one more `mj_forward`, which
/// also refreshes the solver's warm start), or one coordinate 1e-14 off (the first arm joint,
/// the first finger, the last object coordinate).
fn sensitivity(env: &mut LocalEnv, rec: &Recorded, k: usize) -> f64 {
    let layout = env.scene_layout().unwrap();
    let finger = layout.joints.iter().find(|j| j.name.contains("finger")).map_or(1, |j| 1 + j.qpos_addr);
    let mut worst: f64 = 0.0;
    for (at, eps) in [(1, 0.0), (1, 1e-14), (finger, 1e-14), (layout.nq, 1e-14)] {
        replay(env, rec, k);
        let mut s = rec.states[k].clone();
        s[at] += eps;
        env.set_state_with(&s, Frames::Skip).unwrap();
        env.step_with(&rec.actions[k], Frames::Skip).unwrap();
        let d = max_diff(&env.get_state().unwrap(), &rec.states[k + 1]);
        println!("    robosuite's step {k} after state[{at}] += {eps:e}: {d:.3e}");
        worst = worst.max(d);
    }
    worst
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn one_rust_control_step_ends_within_1e9_of_robosuites_where_robosuite_is_continuous() {
    for (suite, task) in scenes() {
        let mut env = open(suite, task, SimLoop::Python);
        let rec = record(&mut env, suite, task, 400);
        assert!(rec.actions.iter().any(|a| a[6] > 0.0), "{task}: the expert never closed the gripper");
        let mut worst: f64 = 0.0;
        for k in checkpoints(&rec) {
            replay(&mut env, &rec, k);
            env.set_sim_loop(SimLoop::Rust);
            let out = env.step_with(&rec.actions[k], Frames::Skip).unwrap();
            let d = max_diff(&env.get_state().unwrap(), &rec.states[k + 1]);
            let od = obs_diff(&out.obs, &rec.obs[k]);
            println!("{task}: step {k} (action {:?}): max |state diff| {d:.3e}, observation {od:.3e}", rec.actions[k]);
            if d > TOLERANCE {
                // Only where robosuite itself is discontinuous: its own step from the same state,
                // after a set_state round trip or a 1e-14 nudge, moves as far.
                let own = sensitivity(&mut env, &rec, k);
                println!("{task}: step {k}: robosuite's own step after a round-off perturbation moves {own:.3e}");
                assert!(
                    own > TOLERANCE && d <= 10.0 * own,
                    "{task}: after the Rust step {k} the state is {d:e} off robosuite's (robosuite's own sensitivity {own:e})"
                );
                continue;
            }
            assert!(od <= TOLERANCE, "{task}: after the Rust step {k} the observation is {od:e} off robosuite's");
            // Then robosuite's own step continues from what the Rust step left behind.
            env.set_sim_loop(SimLoop::Python);
            env.step_with(&rec.actions[k + 1], Frames::Skip).unwrap();
            if let Some(next) = rec.states.get(k + 2) {
                let d2 = max_diff(&env.get_state().unwrap(), next);
                println!("{task}: then a Python step {}: {d2:.3e}", k + 1);
                assert!(d2 <= 10.0 * TOLERANCE, "{task}: a Python step after a Rust one is {d2:e} off");
            }
            worst = worst.max(d);
        }
        println!("{task}: worst one-step difference where robosuite is continuous {worst:.3e}");
    }
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn rust_loop_frames_and_settle_match_robosuites() {
    // Both loops in one process: the reset with its 10 settle steps and a few rendered steps.
    let (suite, task) = SCENES[0];
    let mut py = open(suite, task, SimLoop::Python);
    let mut rs = open(suite, task, SimLoop::Rust);
    let a = py.reset(&Reset::Init(3)).unwrap();
    let b = rs.reset(&Reset::Init(3)).unwrap();
    let d = max_diff(&py.get_state().unwrap(), &rs.get_state().unwrap());
    println!("after reset and settle: max |state diff| {d:.3e}");
    assert!(d <= TOLERANCE, "settle steps: {d:e}");
    assert_eq!(a.agentview, b.agentview, "the settled frame differs");
    let actions: [[f32; 7]; 4] = [
        [0.5, -0.3, -0.6, 0.0, 0.0, 0.2, -1.0],
        [0.0, 0.0, -1.0, 0.1, 0.0, 0.0, 1.0],
        [0.0; 7],
        [1.0, 1.0, 1.0, -1.0, 1.0, -1.0, 1.0],
    ];
    for (i, act) in actions.iter().enumerate() {
        let (x, y) = (py.step(act).unwrap(), rs.step(act).unwrap());
        let d = max_diff(&py.get_state().unwrap(), &rs.get_state().unwrap());
        let differing = x.obs.agentview.iter().zip(&y.obs.agentview).filter(|(p, q)| p != q).count();
        println!(
            "rendered step {i}: max |state diff| {d:.3e}, {differing} of {} frame bytes differ",
            x.obs.agentview.len()
        );
        assert!(d <= TOLERANCE, "step {i}: {d:e}");
        assert_eq!(x.obs.agentview, y.obs.agentview, "step {i}: agentview frames differ");
        assert_eq!((x.reward, x.done), (y.reward, y.done));
    }
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn whole_expert_episodes_diverge_only_by_round_off_and_succeed_alike() {
    let mut successes = 0;
    for (suite, task) in scenes() {
        let mut env = open(suite, task, SimLoop::Python);
        let rec = record(&mut env, suite, task, 400);
        // Open loop: robosuite's actions replayed with the Rust loop.
        env.set_sim_loop(SimLoop::Rust);
        env.reset_with(&Reset::Init(0), Frames::Skip).unwrap();
        let mut curve = Vec::new();
        for (k, a) in rec.actions.iter().enumerate() {
            env.step_with(a, Frames::Skip).unwrap();
            curve.push((k, max_diff(&env.get_state().unwrap(), &rec.states[k + 1])));
        }
        let worst = curve.iter().map(|c| c.1).fold(0.0, f64::max);
        let at = |f: f64| curve.iter().position(|c| c.1 > f).map_or("never".into(), |k| k.to_string());
        let marks: Vec<String> = [0.25, 0.5, 0.75, 1.0]
            .iter()
            .map(|f| {
                let k = ((rec.actions.len() as f64 * f) as usize).clamp(1, curve.len()) - 1;
                format!("step {k}: {:.1e}", curve[k].1)
            })
            .collect();
        println!(
            "{task}: open-loop replay of {} steps, max |state diff| {worst:.2e}; first above 1e-9 at step {}, above 1e-6 at {}; {}",
            rec.actions.len(),
            at(1e-9),
            at(1e-6),
            marks.join(", ")
        );
        // Closed loop: the expert in each loop from the same init state.
        let mut verdict = Vec::new();
        for l in [SimLoop::Python, SimLoop::Rust] {
            env.set_sim_loop(l);
            let mut expert = expert_for(suite, task, 11).unwrap();
            let ep = run_episode(&mut env, expert.as_mut(), &Reset::Init(0), 600, false).unwrap();
            verdict.push((ep.success, ep.steps));
        }
        println!("{task}: expert (success, steps) python {:?}, rust {:?}", verdict[0], verdict[1]);
        assert_eq!(verdict[0].0, verdict[1].0, "{task}: success differs between the loops");
        successes += usize::from(verdict[0].0);
    }
    // Not a comparison of two failures: the experts solve these scenes (the rack's from init
    // state 0 fails in both loops, by ~3 mm).
    assert!(successes + 1 >= scenes().len(), "only {successes} of {} expert episodes succeeded", scenes().len());
}
