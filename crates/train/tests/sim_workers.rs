//! Worker processes (`vla sim-worker`) running the real LIBERO: two at once, errors crossing the
//! protocol, and a worker that dies being reported with its stderr rather than hung on.
mod common;
use common::venv;
use sim::{Env, EnvOptions, RemoteEnv, Reset, SimError};
use std::path::Path;

const SUITE: &str = "libero_spatial";
const TASK: &str = "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate";

fn opts() -> EnvOptions {
    EnvOptions { image_size: 64, fast_render: true, ..Default::default() }
}

/// The `vla` binary; checks first that the venv its workers load is there.
fn vla() -> &'static Path {
    venv::require();
    Path::new(env!("CARGO_BIN_EXE_vla"))
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn two_workers_step_at_once() {
    let results: Vec<sim::Result<(usize, [f64; 3])>> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..2)
            .map(|i| {
                s.spawn(move || {
                    let mut env = RemoteEnv::spawn(vla(), &["sim-worker"], i, SUITE, TASK, &opts())?;
                    env.reset(&Reset::Init(i))?;
                    let mut out = None;
                    for _ in 0..5 {
                        out = Some(env.step(&[0.5, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])?);
                    }
                    let o = out.map(|o| o.obs).unwrap_or_default();
                    Ok((o.agentview.len(), o.ee_pos))
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().expect("thread")).collect()
    });
    for r in results {
        let (n, _) = r.expect("worker run");
        assert_eq!(n, 64 * 64 * 3);
    }
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn errors_cross_the_protocol_and_the_worker_lives_on() {
    let mut env = RemoteEnv::spawn(vla(), &["sim-worker"], 0, SUITE, TASK, &opts()).expect("spawn");
    let e = env.reset(&Reset::Init(50)).unwrap_err();
    assert!(matches!(e, SimError::Invalid(_)), "{e}");
    let e = env.step(&[0.0; 6]).unwrap_err();
    assert!(e.to_string().contains("6 values"), "{e}");
    env.reset(&Reset::Init(0)).expect("reset after errors");
    let e = RemoteEnv::spawn(vla(), &["sim-worker"], 1, SUITE, "no_such_task", &opts()).err().expect("unknown task");
    assert!(e.to_string().contains("no_such_task"), "{e}");
}

#[test]
fn a_dying_worker_is_reported_with_its_stderr() {
    let e = RemoteEnv::spawn(Path::new("sh"), &["-c", "echo boom-from-worker >&2; exit 3"], 7, SUITE, TASK, &opts())
        .err()
        .expect("a worker that exits must fail");
    let msg = e.to_string();
    assert!(matches!(e, SimError::Worker { worker: 7, .. }), "{msg}");
    assert!(msg.contains("boom-from-worker"), "{msg}");
}
