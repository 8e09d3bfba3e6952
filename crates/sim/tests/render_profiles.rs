//! Render profiles in the real simulator. Every mode keeps its scene and render context across
//! resets, and fast render leaves out of each camera's scene the geoms outside its view; these are
//! speed-ups only if the states and pixels stay exactly those of the reference path
//! (`EnvOptions::reference_render`: LIBERO's hard reset, recompiling the scene and making a new
//! render context at every reset, and every geom drawn), which the first test checks in both
//! modes over two official init states of a plain scene and of one with fixtures (the cabinet,
//! stove and rack LIBERO re-places at every reset), each followed by steps that move the arm and
//! close the gripper. The lean profile (`EnvOptions::lean_render`) may change the look, and only
//! the look: the second test checks the simulation is untouched and measures how far its frames
//! are from fast render's (docs/evalspeed.md has the figures).
use sim::{Env, EnvOptions, LocalEnv, Observation, Reset};
use test_support::venv;

const T1: (&str, &str) = ("libero_spatial", "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate");
const T10: (&str, &str) = ("libero_goal", "put_the_wine_bottle_on_the_rack");
const STEPS: usize = 4;

fn action(t: usize) -> [f32; 7] {
    [0.3, -0.2, -0.4, 0.0, 0.0, 0.1, if t < STEPS / 2 { -1.0 } else { 1.0 }]
}

fn opts(f: impl FnOnce(&mut EnvOptions)) -> EnvOptions {
    let mut o = EnvOptions { image_size: 128, wrist: true, ..Default::default() };
    f(&mut o);
    o
}

/// The observations (reset, then each step) and final state of one episode from init state `i`.
fn episode(env: &mut LocalEnv, i: usize) -> (Vec<Observation>, Vec<f64>) {
    let mut obs = vec![env.reset(&Reset::Init(i)).unwrap()];
    for t in 0..STEPS {
        obs.push(env.step(&action(t)).unwrap().obs);
    }
    (obs, env.get_state().unwrap())
}

/// Largest and mean absolute difference and PSNR (dB) of two frames.
fn difference(a: &[u8], b: &[u8]) -> (u8, f64, f64) {
    let d: Vec<u8> = a.iter().zip(b).map(|(x, y)| x.abs_diff(*y)).collect();
    let mean = d.iter().map(|&v| f64::from(v)).sum::<f64>() / d.len() as f64;
    let mse = d.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>() / d.len() as f64;
    (d.iter().copied().max().unwrap_or(0), mean, 10.0 * (255.0f64.powi(2) / mse).log10())
}

/// Scenes in one process share numpy's global RNG, which resets draw from (the bridge seeds it
/// just before each reset), so two tests resetting side by side would perturb each other's
/// fixtures: each test holds this for its whole run. One test covers both scenes for the same
/// reason.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn the_speed_ups_keep_the_reference_paths_states_and_pixels() {
    venv::require();
    let _alone = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    for fast_render in [false, true] {
        let mode = if fast_render { "fast render" } else { "default render" };
        for (suite, task) in [T1, T10] {
            let mut kept = LocalEnv::open(suite, task, &opts(|o| o.fast_render = fast_render)).unwrap();
            let reference = opts(|o| {
                o.fast_render = fast_render;
                o.reference_render = true;
            });
            let mut reference = LocalEnv::open(suite, task, &reference).unwrap();
            for i in [0, 7] {
                let (a, sa) = episode(&mut reference, i);
                let (b, sb) = episode(&mut kept, i);
                assert_eq!(sa, sb, "{mode}, {task}, init {i}: the speed-ups changed the simulation");
                for (t, (x, y)) in a.iter().zip(&b).enumerate() {
                    assert!(x.agentview == y.agentview, "{mode}, {task}, init {i}, call {t}: agentview pixels differ");
                    assert!(x.wrist == y.wrist, "{mode}, {task}, init {i}, call {t}: wrist pixels differ");
                    assert_eq!(x.joint_pos, y.joint_pos, "{mode}, {task}, init {i}, call {t}: proprio differs");
                }
                assert!(a[0].agentview != a[STEPS].agentview, "{task}: the arm did not move in view");
            }
        }
    }
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn lean_render_changes_only_the_look_and_little_of_it() {
    venv::require();
    let _alone = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let (suite, task) = T1;
    let mut fast = LocalEnv::open(suite, task, &opts(|o| o.fast_render = true)).unwrap();
    let mut lean = LocalEnv::open(suite, task, &opts(|o| o.lean_render = true)).unwrap();
    let (a, sa) = episode(&mut fast, 0);
    let (b, sb) = episode(&mut lean, 0);
    assert_eq!(sa, sb, "the lean profile changed the simulation");
    let mut changed = false;
    for (t, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(x.joint_pos, y.joint_pos, "call {t}: proprio differs");
        for (cam, p, q) in
            [("agentview", &x.agentview, &y.agentview), ("wrist", x.wrist.as_ref().unwrap(), y.wrist.as_ref().unwrap())]
        {
            let (max, mean, psnr) = difference(p, q);
            println!("call {t} {cam}: lean vs fast max {max}, mean abs {mean:.4}, PSNR {psnr:.1} dB");
            changed |= max > 0;
            assert!(psnr > 30.0, "call {t} {cam}: the lean look is far from fast render's (PSNR {psnr:.1} dB)");
        }
    }
    assert!(changed, "the lean profile drew exactly fast render's frames: it is not in effect");
}
