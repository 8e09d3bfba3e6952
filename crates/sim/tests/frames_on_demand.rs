//! Frames on demand (`sim::Frames::Skip`) in the real simulator: skipping the cameras of some
//! calls must leave the simulation, and every frame that IS rendered, bit for bit as the
//! render-everything path produces them. The same scene runs the same call sequence three times
//! from one seeded sampled layout: everything rendered (twice, so the baseline's own determinism
//! is checked), and with frames skipped on the reset, on a set state and on most steps (the
//! pattern of a policy executing chunks of 4, plus datagen's skipped prefix).
//!
//! Why a sampled layout: a sampled reset seeds numpy, which also places the fixtures (a reset to
//! a state seeds it from the state, see `sim_bridge::an_official_init_state_looks_the_same_after_any_history`).
//! Both modes compare pixels, because the default mode (hard reset) can draw black or striped
//! frames after a hard reset when robosuite frees the replaced render context whenever the garbage
//! collector gets to it, deleting GL objects by id in the new scene's context (the bridge frees it
//! first, `Bridge._release_render_context`).
use sim::{Env, EnvOptions, Frames, LocalEnv, Observation, Reset};

use test_support::venv;

const SUITE: &str = "libero_spatial";
const TASK: &str = "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate";
const STEPS: usize = 14;

/// A short arm motion with the gripper closing half-way, so the frames change.
fn action(t: usize) -> [f32; 7] {
    let g = if t < STEPS / 2 { -1.0 } else { 1.0 };
    [0.3, -0.2, -0.4, 0.0, 0.0, 0.1, g]
}

/// Frames and final state of one run; `render(t)` says whether step t's observation is drawn
/// (t = 0 is the reset, t = 1 the set state, then the steps).
fn run(env: &mut LocalEnv, render: &dyn Fn(usize) -> bool) -> (Vec<Option<Observation>>, Vec<f64>) {
    let keep = |o: Observation, r: bool| {
        assert_eq!(o.frames_skipped, !r, "frames_skipped must say whether the call drew the cameras");
        if r {
            assert_eq!(o.agentview.len(), o.image_size * o.image_size * 3);
            assert!(o.wrist.is_some(), "the wrist camera was asked for");
            Some(o)
        } else {
            assert!(o.agentview.is_empty() && o.wrist.is_none(), "a skipped call carries no pixels");
            None
        }
    };
    let mut frames = Vec::new();
    frames.push(keep(env.reset_with(&Reset::Sampled(7), Frames::when(render(0))).unwrap(), render(0)));
    let s = env.get_state().unwrap();
    frames.push(keep(env.set_state_with(&s, Frames::when(render(1))).unwrap(), render(1)));
    for t in 0..STEPS {
        let o = env.step_with(&action(t), Frames::when(render(t + 2))).unwrap().obs;
        frames.push(keep(o, render(t + 2)));
    }
    (frames, env.get_state().unwrap())
}

fn check_mode(fast_render: bool) {
    venv::require();
    let opts = EnvOptions { image_size: 128, wrist: true, fast_render, ..Default::default() };
    let mut env = LocalEnv::open(SUITE, TASK, &opts).unwrap();
    let all = |_: usize| true;
    let sparse = |t: usize| t >= 2 && (t - 2).is_multiple_of(4) || t == STEPS + 1;
    let (a, sa) = run(&mut env, &all);
    let (b, sb) = run(&mut env, &sparse);
    let (c, sc) = run(&mut env, &all);
    let mode = if fast_render { "fast render" } else { "default render" };
    assert_eq!(sa, sc, "{mode}: the render-everything baseline is not deterministic across resets");
    assert_eq!(sa, sb, "{mode}: skipping frames changed the simulation");
    let mut compared = 0;
    for (t, (x, y)) in a.iter().zip(&b).enumerate() {
        let (x, z) = (x.as_ref().unwrap(), c[t].as_ref().unwrap());
        assert!(
            x.agentview == z.agentview && x.wrist == z.wrist,
            "{mode}, call {t}: the baseline frames differ between runs"
        );
        if let Some(y) = y {
            assert!(x.agentview == y.agentview, "{mode}, call {t}: agentview pixels differ after skipped frames");
            assert!(x.wrist == y.wrist, "{mode}, call {t}: wrist pixels differ after skipped frames");
            assert_eq!(x.ee_pos, y.ee_pos, "{mode}, call {t}: proprio differs");
            compared += 1;
        }
    }
    assert!(compared >= 4, "{mode}: only {compared} rendered calls compared");
    assert!(
        a[2].as_ref().unwrap().agentview != a[STEPS + 1].as_ref().unwrap().agentview,
        "{mode}: the arm did not move in view"
    );
}

/// One test for both modes: scenes in one process share numpy's global RNG, which resets draw
/// from, so two tests running side by side would perturb each other's layouts.
#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn skipping_frames_leaves_the_simulation_and_rendered_pixels_unchanged() {
    check_mode(true);
    check_mode(false);
}
