//! Scripted experts in the real LIBERO simulator (they need scripts/setup.sh): a few Core tasks
//! are solved from official init state 0, so is a pretraining task of the goal kitchen (the
//! stove knob), and the seeds really change the demonstrations.
use sim::expert::{expert_for, run_episode, tasks_in, TaskSet};
use sim::{Env, EnvOptions, LocalEnv, Reset};

use test_support::venv;

/// 64 px, fast render; checks first that the venv is there.
fn fast() -> EnvOptions {
    venv::require();
    EnvOptions { image_size: 64, fast_render: true, ..Default::default() }
}

fn open(suite: &str, task: &str) -> LocalEnv {
    LocalEnv::open(suite, task, &fast()).unwrap_or_else(|e| panic!("opening {suite}/{task}: {e}"))
}

/// One task per skill family: a rim-grasped bowl, a grocery item into the basket, a small box
/// into a bowl.
const SAMPLE: [(&str, &str); 3] = [
    ("libero_spatial", "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate"),
    ("libero_object", "pick_up_the_ketchup_and_place_it_in_the_basket"),
    ("libero_goal", "put_the_cream_cheese_in_the_bowl"),
];

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn sim_expert_solves_core_tasks_from_official_init_state_0() {
    for (suite, task) in SAMPLE {
        assert!(tasks_in(TaskSet::Core).contains(&(suite, task)), "{task} is not a core task");
        let mut env = open(suite, task);
        let mut expert = expert_for(suite, task, 11).unwrap();
        let ep = run_episode(&mut env, expert.as_mut(), &Reset::Init(0), 600, true).unwrap();
        assert!(ep.finished, "{task}: expert did not finish in 600 steps (phases {:?})", ep.phases);
        assert!(ep.success, "{task}: expert failed from init state 0 (phases {:?})", ep.phases);
        assert_eq!(ep.actions.len(), ep.steps);
        assert_eq!(ep.observations.len(), ep.steps);
        assert_eq!(ep.states.len(), ep.steps);
        assert_eq!(ep.init_state.len(), env.get_state().unwrap().len());
        let g = ep.grasp_step.unwrap_or_else(|| panic!("{task}: the gripper never closed"));
        assert!(g > 0 && g < ep.steps, "{task}: grasp at step {g} of {}", ep.steps);
        for a in &ep.actions {
            assert!(a.iter().all(|v| v.is_finite() && (-1.0..=1.0).contains(v)), "{task}: action {a:?} out of range");
        }
        // The success predicate is judged after the settle steps: the final state, not a momentary one.
        assert!(env.check_success().unwrap(), "{task}: success did not hold after the episode");
    }
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn sim_expert_seeds_give_different_demonstrations_and_a_seed_repeats() {
    let (suite, task) = SAMPLE[0];
    let mut env = open(suite, task);
    let mut rollout = |seed: u64| -> Vec<[f32; 7]> {
        let mut expert = expert_for(suite, task, seed).unwrap();
        run_episode(&mut env, expert.as_mut(), &Reset::Init(0), 40, false).unwrap().actions
    };
    let (a1, a2, a1_again) = (rollout(1), rollout(2), rollout(1));
    assert_eq!(a1.len(), 40);
    assert_ne!(a1, a2, "seeds 1 and 2 gave the same 40 actions");
    let max_diff =
        a1.iter().zip(&a2).flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs())).fold(0.0f32, f32::max);
    assert!(max_diff > 0.01, "seeds differ only by {max_diff}");
    assert_eq!(a1, a1_again, "the same seed from the same init state gave a different rollout");
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn sim_expert_turns_on_the_stove_from_official_init_state_0() {
    let (suite, task) = ("libero_goal", "turn_on_the_stove");
    assert!(tasks_in(TaskSet::Pretrain).contains(&(suite, task)));
    let mut env = open(suite, task);
    let mut expert = expert_for(suite, task, 5).unwrap();
    let ep = run_episode(&mut env, expert.as_mut(), &Reset::Init(0), 300, false).unwrap();
    assert!(ep.finished && ep.success, "{task}: phases {:?}", ep.phases);
    assert!(ep.phases.iter().any(|(p, _)| *p == "turn"), "{:?}", ep.phases);
    assert!(env.check_success().unwrap());
    // A drawer task's primary object is a region site: its extent is the site's box.
    let x = env.object_extent("wooden_cabinet_1_middle_region").unwrap();
    let half: Vec<f64> = (0..3).map(|i| 0.5 * (x.hi[i] - x.lo[i])).collect();
    assert!(
        (half[0] - 0.102).abs() < 0.002 && (half[1] - 0.076).abs() < 0.002 && (half[2] - 0.030).abs() < 0.002,
        "{x:?}"
    );
}
