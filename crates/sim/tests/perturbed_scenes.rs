//! The bridge opens perturbed suite folders of the installed LIBERO package, including the
//! position sweeps the benchmark registry has no name for, with their own official init states:
//! `libero_object_temp_x0.1`'s ketchup stands about 7 cm further along x than in the clean
//! libero_object scene from the same init-state index (its BDDL shifts the ketchup's region from
//! x -0.145..-0.095 to -0.075..-0.025). A folder that does not exist is refused by name.

use sim::{Env, EnvOptions, LocalEnv, Reset};

use test_support::venv;

const TASK: &str = "pick_up_the_ketchup_and_place_it_in_the_basket";

fn ketchup_at(suite: &str, init: usize) -> ([f64; 3], usize) {
    let opts = EnvOptions { image_size: 64, fast_render: true, ..Default::default() };
    let mut env = LocalEnv::open(suite, TASK, &opts).unwrap_or_else(|e| panic!("{suite}: {e:#}"));
    env.reset(&Reset::Init(init)).unwrap();
    let n = env.info().num_init_states;
    (env.object_pose("ketchup_1").unwrap().pos, n)
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn a_position_sweep_opens_from_its_folder_with_its_own_init_states() {
    venv::require();
    for init in [0, 7] {
        let (clean, n_clean) = ketchup_at("libero_object", init);
        let (moved, n_moved) = ketchup_at("libero_object_temp_x0.1", init);
        assert_eq!((n_clean, n_moved), (50, 50));
        let (dx, dy) = (moved[0] - clean[0], moved[1] - clean[1]);
        assert!((dx - 0.07).abs() < 0.03 && dy.abs() < 0.03, "init {init}: ketchup moved by ({dx:.3}, {dy:.3}) m");
    }
    let err = LocalEnv::open("libero_object_temp_x9.9", TASK, &EnvOptions::default()).err().expect("no such folder");
    assert!(format!("{err:#}").contains("libero_object_temp_x9.9"), "{err:#}");
}
