//! `Reset::Widened` in the real LIBERO scenes: LIBERO places each movable object inside a BDDL
//! region about a centimetre wide, so its sampled layouts all look alike; a widened reset grows
//! every movable object's region by the margin on each side. Checked: the ketchup of T4 spreads
//! over more than 8 cm under a 10 cm margin and stays within 2 cm without one; a seed gives the
//! same layout twice; and the widening is undone after the reset, so an official init state
//! shows the same pixels before and after widened resets (fast render keeps the samplers across
//! resets, the case where a leftover widening would show).

use sim::{Env, EnvOptions, Frames, LocalEnv, Reset};

use test_support::venv;

const T4: (&str, &str) = ("libero_object", "pick_up_the_ketchup_and_place_it_in_the_basket");
const T8: (&str, &str) = ("libero_goal", "put_the_cream_cheese_in_the_bowl");

fn open((suite, task): (&str, &str)) -> LocalEnv {
    let opts = EnvOptions { image_size: 64, fast_render: true, settle_steps: 0, ..Default::default() };
    LocalEnv::open(suite, task, &opts).unwrap_or_else(|e| panic!("{suite}/{task}: {e:#}"))
}

/// The x and y extent (max − min) of the ketchup over `seeds` sampled resets.
fn spread(env: &mut LocalEnv, seeds: std::ops::Range<u64>, margin_m: f64) -> (f64, f64) {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for seed in seeds {
        env.reset_with(&Reset::sampled(seed, margin_m), Frames::Skip).unwrap();
        let p = env.object_pose("ketchup_1").unwrap().pos;
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (hi[0] - lo[0], hi[1] - lo[1])
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn a_widened_reset_spreads_the_objects_reproducibly_and_leaves_official_states_alone() {
    venv::require();
    let mut env = open(T4);
    let (x, y) = spread(&mut env, 0..8, 0.0);
    assert!(x < 0.02 && y < 0.02, "LIBERO's own regions: the ketchup spread ({x:.3}, {y:.3}) m");
    let (x, y) = spread(&mut env, 0..8, 0.10);
    assert!(x.max(y) > 0.08, "a 10 cm margin: the ketchup spread only ({x:.3}, {y:.3}) m");
    assert!(x < 0.2 + 0.02 && y < 0.2 + 0.02, "a 10 cm margin: spread ({x:.3}, {y:.3}) m exceeds the widened region");
    env.reset_with(&Reset::sampled(3, 0.10), Frames::Skip).unwrap();
    let first = env.get_state().unwrap();
    env.reset_with(&Reset::sampled(3, 0.0), Frames::Skip).unwrap();
    env.reset_with(&Reset::sampled(3, 0.10), Frames::Skip).unwrap();
    assert_eq!(env.get_state().unwrap(), first, "the same seed and margin gave another layout");
    let Err(e) = env.reset(&Reset::Widened { seed: 3, margin_m: 0.5 }) else { panic!("a 50 cm margin was accepted") };
    assert!(format!("{e:#}").contains("0.5"), "{e:#}");

    let mut env = open(T8);
    let before = env.reset(&Reset::Init(5)).unwrap();
    for seed in 0..3 {
        env.reset_with(&Reset::sampled(seed, 0.15), Frames::Skip).unwrap();
    }
    let after = env.reset(&Reset::Init(5)).unwrap();
    assert_eq!(before.agentview, after.agentview, "an official init state looks different after widened resets");
}
