//! The three ways to run a shipped policy load the same thing: `vla eval`'s `VlaSource` (with the
//! chunk execution `load_policy` resolves from the checkpoint's `[eval]`), and the sim-free
//! `policy::Session` that `vla serve` and the Python package use, given the same observation
//! (raw LIBERO frames flipped, quaternion turned into the bridge's axis-angle), predict
//! bit-identical chunks and execute them identically. No simulator, no venv.
use policy::observation::{quat_xyzw_to_axis_angle, ImageIn};
use policy::{LiberoObservation, Orientation, Session};
use std::path::PathBuf;
use train::cmd::eval::defaults::{load_policy, ExecutionArgs};
use train::eval::policy::PolicySource;
use train::eval::vla_policy::VlaSource;

fn shipped() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/core-full")
}

#[test]
fn vla_eval_and_the_session_predict_the_same_chunks() {
    let dir = shipped();
    let task = &data::tasks::CORE_TASKS[6].task;
    let section = VlaSource::load(&dir, &[task]).unwrap().run_config().eval.clone();
    let (src, exec) = load_policy(&dir, &[task], &section, &ExecutionArgs::default()).unwrap();
    let mut session = Session::load(&dir).unwrap();
    assert_eq!(session.execution(), exec, "the session resolves the checkpoint's [eval] as vla eval does");
    assert!(exec.median_decoding, "models/core-full evaluates with median decoding");
    let prompt = src.prompt(&task.id()).unwrap().clone();
    let n = 128;
    let mut eval_episode = src.episode(task, 0, 0).unwrap();
    for i in 0..10 {
        // Raw frames as LIBERO renders them; the bridge hands `vla eval` them flipped.
        let raw: Vec<u8> = (0..n * n * 3).map(|j| ((i * 31 + j * 7) % 256) as u8).collect();
        let wrist_raw: Vec<u8> = raw.iter().map(|v| 255 - v).collect();
        let flip = |f: &[u8]| f.chunks_exact(3).rev().flatten().copied().collect::<Vec<u8>>();
        let quat = [0.99, 0.05 * i as f64, -0.02, 0.1];
        let (pos, grip) = ([-0.1 + 0.01 * i as f64, 0.02, 1.05], [0.039, -0.039]);
        let obs = sim::Observation {
            image_size: n,
            agentview: flip(&raw),
            wrist: Some(flip(&wrist_raw)),
            ee_pos: pos,
            ee_quat: quat,
            ee_axis_angle: quat_xyzw_to_axis_angle(quat),
            gripper_qpos: grip,
            ..Default::default()
        };
        let shape = [n, n, 3];
        let lib = LiberoObservation::new(
            ImageIn { shape: &shape, data: &raw },
            Some(ImageIn { shape: &shape, data: &wrist_raw }),
            &pos,
            &quat,
            &grip,
            Orientation::Raw,
            true,
        )
        .unwrap();
        let a = src.predict_chunk(&prompt, &obs).unwrap();
        let b = session.predict(&lib, task.instruction).unwrap();
        assert_eq!(a, b, "observation {i}: the chunks differ");
        let mut env = NoEnv;
        assert_eq!(eval_episode.act(&mut env, &obs).unwrap(), session.act(&lib, task.instruction).unwrap(), "step {i}");
    }
    assert_eq!(eval_episode.queries(), Some(session.queries()));
}

/// `VlaEpisode::act` never touches its environment.
struct NoEnv;
impl sim::Env for NoEnv {
    fn info(&self) -> &sim::TaskInfo {
        unimplemented!("not called by the VLA policy")
    }
    fn reset_with(&mut self, _: &sim::Reset, _: sim::Frames) -> sim::Result<sim::Observation> {
        unimplemented!()
    }
    fn step_with(&mut self, _: &[f32], _: sim::Frames) -> sim::Result<sim::StepOutput> {
        unimplemented!()
    }
    fn check_success(&mut self) -> sim::Result<bool> {
        unimplemented!()
    }
    fn object_pose(&mut self, _: &str) -> sim::Result<sim::Pose> {
        unimplemented!()
    }
    fn region_half_size(&mut self, _: &str) -> sim::Result<[f64; 3]> {
        unimplemented!()
    }
    fn object_extent(&mut self, _: &str) -> sim::Result<sim::Extent> {
        unimplemented!()
    }
    fn get_state(&mut self) -> sim::Result<Vec<f64>> {
        unimplemented!()
    }
    fn set_state_with(&mut self, _: &[f64], _: sim::Frames) -> sim::Result<sim::Observation> {
        unimplemented!()
    }
    fn init_states(&mut self) -> sim::Result<Vec<Vec<f64>>> {
        unimplemented!()
    }
    fn model_xml(&mut self) -> sim::Result<String> {
        unimplemented!()
    }
    fn scene_layout(&mut self) -> sim::Result<sim::SceneLayout> {
        unimplemented!()
    }
    fn body_poses(&mut self, _: &[String]) -> sim::Result<Vec<sim::Pose>> {
        unimplemented!()
    }
    fn set_body_poses(&mut self, _: &[(String, sim::Pose)]) -> sim::Result<()> {
        unimplemented!()
    }
}
