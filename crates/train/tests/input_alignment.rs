//! Input alignment between evaluation and training: the model input `vla eval` builds
//! from a simulator observation equals, bit for bit, the input training builds from the same frame
//! written by `vla datagen` and read back — agentview and wrist images (orientation, resize,
//! normalisation), proprio values and order, and the gripper sign of the recorded actions.
//!
//! How the "same frame" is obtained: `vla datagen --joint-noise 0` records one demo (with the
//! wrist camera, its default); a `vla sim-worker` (what `vla eval` steps) then repeats datagen's
//! calls from the demo's sampled layout (`Reset::Sampled(source_seed)`, `set_state(get_state())`,
//! 5 no-op steps) and executes the recorded actions, so every observation is rendered the way the
//! recorded one was. The simulator is deterministic under the same call sequence, so the frames
//! must agree exactly.
//!
//! The same replay then runs the way `vla eval` draws frames on demand (`sim::Frames::Skip` for
//! the observations a chunk-executing policy does not read): the frames it does draw must equal
//! the recorded ones, so evaluation frames and datagen frames of the same state are identical
//! whichever calls skip their cameras.
//!
//! Why not simply `Reset::State(states[t])`: robosuite renders after `sim.step()` without a
//! final `forward()`, so a frame recorded during a rollout shows the kinematics one physics
//! substep (2 ms) before the stored state, while a frame rendered after setting that state shows
//! the state itself. Rendering one set state twice gives identical pixels (checked below), but
//! against the recorded frame it differs while the arm moves (measured on T1 at 128 px with fast
//! render, frames 0 / 84 / 167 of a 168-frame demo: 0 / 171 / 597 of 16,384 agentview pixels,
//! 1 / 1,745 / 3,774 wrist pixels, end-effector 5e-8 / 3e-5 / 4e-4 m). That difference is
//! printed here, not asserted; it is the simulator's, and evaluation frames (rendered after a
//! step, like datagen's) do not have it.
mod common;
use common::venv;
use data::format::DatasetReader;
use model::{ActionStats, ActionTokenizer};
use sim::{Env, EnvOptions, Frames, Observation, RemoteEnv, Reset};
use std::path::PathBuf;
use train::eval::vla_policy::{prepare_frame, proprio_of};

const SUITE: &str = "libero_spatial";
const TASK: &str = "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate";
const RENDER: usize = 128;
const NOOP: [f32; 7] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];

fn vla_exe() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_vla"))
}

/// What the model is fed for one frame, as flat f32 values: agentview, wrist, proprio.
#[derive(Debug, PartialEq)]
struct Input {
    image: Vec<f32>,
    wrist: Vec<f32>,
    proprio: Vec<f32>,
}

fn flat(t: candle_core::Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

/// The evaluation's preparation (`vla_policy::VlaSource::predict_chunk`).
fn eval_input(obs: &Observation, n: usize) -> Input {
    let r = obs.image_size;
    let image = prepare_frame(&obs.agentview, r, n).unwrap();
    let wrist = prepare_frame(obs.wrist.as_ref().expect("the worker rendered no wrist frame"), r, n).unwrap();
    Input {
        image: flat(model::hwc_u8_to_tensor(&[&image], n, n).unwrap()),
        wrist: flat(model::hwc_u8_to_tensor(&[&wrist], n, n).unwrap()),
        proprio: proprio_of(obs).to_vec(),
    }
}

/// Training's preparation: the format reader's upright frames, `data::loader::resize`, the
/// tensor conversion of `trainer::to_batch`, and proprio as `training_set` assembles it
/// (`ee_states` then `gripper_states`).
fn train_input(r: &DatasetReader, t: usize, n: usize) -> Input {
    let image = data::loader::resize(&r.frame(0, t).unwrap(), n);
    let wrist = data::loader::resize(&r.wrist_frame(0, t).unwrap().expect("the demo has no wrist frames"), n);
    let p = r.proprio(0).unwrap();
    let (e, g) = (p.ee_states[t], p.gripper_states[t]);
    Input {
        image: flat(model::hwc_u8_to_tensor(&[&image], n, n).unwrap()),
        wrist: flat(model::hwc_u8_to_tensor(&[&wrist], n, n).unwrap()),
        proprio: vec![e[0], e[1], e[2], e[3], e[4], e[5], g[0], g[1]],
    }
}

fn differing_pixels(a: &[u8], b: &[u8]) -> usize {
    a.chunks_exact(3).zip(b.chunks_exact(3)).filter(|(x, y)| x != y).count()
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn eval_and_training_hand_the_model_the_same_input() {
    let d = tempfile::tempdir().unwrap();
    let out = venv::command(vla_exe())
        .args(["datagen", "--tasks", "core:1", "--counts", "1", "--workers", "1", "--fast-render"])
        // The replay below steps robosuite's own loop (`EnvOptions`' default) and must land on
        // the recorded states bit for bit, so the demo is recorded with that loop too.
        .args(["--sim-loop", "python"])
        .args(["--image-size", &RENDER.to_string(), "--joint-noise", "0", "--seed", "7", "--out"])
        .arg(d.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "datagen failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let r = DatasetReader::open(d.path().join(format!("{TASK}_demo.hdf5"))).unwrap();
    let seed = match r.demo_extra(0).unwrap().get("source_seed") {
        Some(data::format::AttrValue::Int(s)) => *s as u64,
        other => panic!("demo 0 has no integer source_seed: {other:?}"),
    };
    let actions = r.actions(0).unwrap();
    let states = r.states(0).unwrap();
    assert_eq!(r.image_size(0).unwrap(), (RENDER, RENDER));

    // The evaluation's environment: a worker process with the datagen run's render settings
    // (it finds the venv as datagen's did: $VLA_VENV, else next to the executable).
    let opts = EnvOptions { image_size: RENDER, wrist: true, fast_render: true, ..Default::default() };
    let mut env = RemoteEnv::spawn(&vla_exe(), &["sim-worker"], 0, SUITE, TASK, &opts).unwrap();
    env.reset(&Reset::Sampled(seed)).unwrap();
    let s = env.get_state().unwrap();
    env.set_state(&s).unwrap();
    let mut obs = env.step(&NOOP).unwrap().obs;
    for _ in 0..4 {
        obs = env.step(&NOOP).unwrap().obs;
    }
    assert_eq!(env.get_state().unwrap(), r.init_state(0).unwrap(), "the replay does not start where the demo did");

    let tok = ActionTokenizer::new(ActionStats { q01: [-1.0; 7], q99: [1.0; 7] }).unwrap();
    let mut checked = 0;
    for (t, a) in actions.iter().enumerate() {
        let wrist_raw = r.wrist_frame(0, t).unwrap().unwrap();
        let raw = r.frame(0, t).unwrap();
        assert_eq!(
            (
                differing_pixels(&obs.agentview, &raw.data),
                differing_pixels(obs.wrist.as_ref().unwrap(), &wrist_raw.data)
            ),
            (0, 0),
            "frame {t}: the worker's observation and the recorded frame differ (agentview, wrist pixels)"
        );
        for n in [64, RENDER] {
            let (e, tr) = (eval_input(&obs, n), train_input(&r, t, n));
            assert!(e.image == tr.image, "frame {t}, {n} px: agentview input differs");
            assert!(e.wrist == tr.wrist, "frame {t}, {n} px: wrist input differs");
            assert_eq!(e.proprio, tr.proprio, "frame {t}: proprio differs");
        }
        // The gripper command is exactly ±1 and survives the action tokenizer with its sign.
        assert!(a[6] == 1.0 || a[6] == -1.0, "frame {t}: gripper command {}", a[6]);
        assert_eq!(tok.decode(&tok.encode(a))[6], a[6], "frame {t}: the tokenizer flips the gripper");
        checked += 1;
        obs = env.step(a).unwrap().obs;
    }
    assert!(checked > 20, "the demo has only {checked} frames");

    // +1 closes: the finger opening shrinks after the first closing command.
    let g = r.proprio(0).unwrap().gripper_states;
    let close = actions.iter().position(|a| a[6] > 0.0).expect("the demo never closes the gripper");
    let width = |t: usize| g[t.min(g.len() - 1)][0] - g[t.min(g.len() - 1)][1];
    assert!(
        width(close + 10) < width(close) - 0.005,
        "gripper +1 did not close: {} -> {}",
        width(close),
        width(close + 10)
    );
    // -1 is open at the start: the opening is near its maximum (2 x 0.04 m).
    assert!(width(0) > 0.07, "the gripper is not open at the start: {}", width(0));

    // Frames on demand: the evaluation draws the cameras only for the observations the
    // policy reads. The same replay with the prefix skipped and one frame drawn per 8 steps (a
    // chunk of 8 executed open loop) must give exactly the recorded pixels at every drawn frame.
    env.reset_with(&Reset::Sampled(seed), Frames::Skip).unwrap();
    let s = env.get_state().unwrap();
    env.set_state_with(&s, Frames::Skip).unwrap();
    for _ in 0..4 {
        assert!(env.step_with(&NOOP, Frames::Skip).unwrap().obs.frames_skipped);
    }
    let mut obs = env.step(&NOOP).unwrap().obs;
    let mut drawn = 0;
    for (t, a) in actions.iter().enumerate() {
        if t % 8 == 0 {
            let (raw, wrist_raw) = (r.frame(0, t).unwrap(), r.wrist_frame(0, t).unwrap().unwrap());
            assert_eq!(
                (differing_pixels(&obs.agentview, &raw.data), differing_pixels(obs.wrist.as_ref().unwrap(), &wrist_raw.data)),
                (0, 0),
                "frame {t}: drawn on demand after skipped frames, it differs from the recorded one (agentview, wrist pixels)"
            );
            drawn += 1;
        } else {
            assert!(obs.frames_skipped && obs.agentview.is_empty(), "frame {t} should have been skipped");
        }
        obs = env.step_with(a, Frames::when((t + 1) % 8 == 0)).unwrap().obs;
    }
    assert!(drawn >= 3, "only {drawn} frames drawn on demand");

    // Rendering a set state: deterministic, and how far it is from the recorded frame.
    for t in [0, states.len() / 2, states.len() - 1] {
        let a = env.set_state(&states[t]).unwrap();
        let b = env.set_state(&states[t]).unwrap();
        assert_eq!(a.agentview, b.agentview, "frame {t}: the same state rendered twice differs");
        assert_eq!(a.wrist, b.wrist, "frame {t}: the same state rendered twice differs (wrist)");
        let raw = r.frame(0, t).unwrap();
        let wrist_raw = r.wrist_frame(0, t).unwrap().unwrap();
        let dp =
            (0..3).map(|i| (a.ee_pos[i] - f64::from(r.proprio(0).unwrap().ee_states[t][i])).abs()).fold(0.0, f64::max);
        eprintln!(
            "set_state(states[{t}]) vs recorded frame {t}: {} / {} agentview pixels, {} wrist pixels differ, ee_pos {dp:.2e} m",
            differing_pixels(&a.agentview, &raw.data),
            RENDER * RENDER,
            differing_pixels(a.wrist.as_ref().unwrap(), &wrist_raw.data),
        );
    }
}
