//! The worker protocol: the requests a parent sends, the responses a worker returns, and their
//! framing, `[u32 LE length][JSON]` then `[u32 LE length][raw bytes]`; the raw part carries an
//! observation's images (agentview, then wrist) so they do not go through JSON.
use crate::error::{Result, SimError};
use crate::obs::{EnvOptions, Extent, Frames, Observation, Pose, Reset, SceneLayout, StepOutput, TaskInfo};
use serde::{Deserialize, Serialize};
use std::io::{Read, Write};

#[derive(Debug, Serialize, Deserialize)]
pub(super) enum Request {
    Open {
        suite: String,
        task: String,
        opts: EnvOptions,
    },
    Reset(Reset, Frames),
    Step(Vec<f32>, Frames),
    CheckSuccess,
    ObjectPose(String),
    RegionHalfSize(String),
    ObjectExtent(String),
    GetState,
    SetState(Vec<f64>, Frames),
    InitStates,
    ModelXml,
    SceneLayout,
    BodyPoses(Vec<String>),
    SetBodyPoses(Vec<(String, Pose)>),
    /// A benchmark task's BDDL text; needs no opened scene.
    TaskBddl {
        suite: String,
        task: String,
    },
}

#[derive(Debug, Serialize, Deserialize)]
pub(super) enum Response {
    Opened(TaskInfo),
    Obs(Observation),
    Step(StepOutput),
    Bool(bool),
    Pose(Pose),
    Vec3([f64; 3]),
    Extent(Extent),
    State(Vec<f64>),
    States(Vec<Vec<f64>>),
    Text(String),
    Layout(SceneLayout),
    Poses(Vec<Pose>),
    Done,
    Error { invalid: bool, message: String },
}

pub(super) fn write_frame(w: &mut impl Write, header: &[u8], raw: &[u8]) -> std::io::Result<()> {
    w.write_all(&(header.len() as u32).to_le_bytes())?;
    w.write_all(header)?;
    w.write_all(&(raw.len() as u32).to_le_bytes())?;
    w.write_all(raw)?;
    w.flush()
}

pub(super) fn read_chunk(r: &mut impl Read) -> std::io::Result<Vec<u8>> {
    let mut len = [0u8; 4];
    r.read_exact(&mut len)?;
    let mut buf = vec![0u8; u32::from_le_bytes(len) as usize];
    r.read_exact(&mut buf)?;
    Ok(buf)
}

pub(super) fn read_frame(r: &mut impl Read) -> std::io::Result<(Vec<u8>, Vec<u8>)> {
    let header = read_chunk(r)?;
    let raw = read_chunk(r)?;
    Ok((header, raw))
}

pub(super) fn obs_raw(o: &Observation) -> Vec<u8> {
    let mut raw = o.agentview.clone();
    if let Some(w) = &o.wrist {
        raw.extend_from_slice(w);
    }
    raw
}

pub(super) fn attach_raw(o: &mut Observation, raw: &[u8], wrist: bool) -> Result<()> {
    let n = o.image_size * o.image_size * 3;
    let want = if o.frames_skipped {
        0
    } else if wrist {
        2 * n
    } else {
        n
    };
    if raw.len() != want {
        return Err(SimError::Protocol(format!("observation carries {} image bytes, expected {want}", raw.len())));
    }
    if o.frames_skipped {
        return Ok(());
    }
    o.agentview = raw[..n].to_vec();
    o.wrist = wrist.then(|| raw[n..].to_vec());
    Ok(())
}
