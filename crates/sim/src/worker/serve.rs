//! The worker's side of the protocol (`vla sim-worker`): one LIBERO scene in this process,
//! requests read from stdin and answered on the original stdout, which is moved off fd 1 first so
//! that anything Python or MuJoCo prints goes to stderr.
use super::protocol::{obs_raw, read_frame, write_frame, Request, Response};
use crate::env::{Env, LocalEnv};
use crate::error::{Result, SimError};
use std::io::{BufReader, BufWriter};

/// Moves the protocol off fd 1 so that prints from Python or C land on stderr.
fn protocol_stdout() -> std::io::Result<std::fs::File> {
    use std::os::fd::FromRawFd;
    // SAFETY: plain POSIX fd juggling on our own process's descriptors before other threads exist.
    unsafe {
        let fd = libc::dup(1);
        if fd < 0 || libc::dup2(2, 1) < 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(std::fs::File::from_raw_fd(fd))
    }
}

/// The worker's main loop: serves requests on stdin until it closes.
pub fn serve_stdio() -> Result<()> {
    let mut out = BufWriter::new(protocol_stdout()?);
    let mut input = BufReader::new(std::io::stdin().lock());
    let mut env: Option<LocalEnv> = None;
    loop {
        let (header, _) = match read_frame(&mut input) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(()),
            Err(e) => return Err(e.into()),
        };
        let req: Request = serde_json::from_slice(&header).map_err(|e| SimError::Protocol(e.to_string()))?;
        let resp = handle(&mut env, req)
            .unwrap_or_else(|e| Response::Error { invalid: matches!(e, SimError::Invalid(_)), message: e.to_string() });
        let raw = match &resp {
            Response::Obs(o) => obs_raw(o),
            Response::Step(s) => obs_raw(&s.obs),
            _ => Vec::new(),
        };
        let header = serde_json::to_vec(&resp).map_err(|e| SimError::Protocol(e.to_string()))?;
        write_frame(&mut out, &header, &raw)?;
    }
}

fn handle(env: &mut Option<LocalEnv>, req: Request) -> Result<Response> {
    if let Request::Open { suite, task, opts } = &req {
        *env = None; // close the previous scene first
        let e = LocalEnv::open(suite, task, opts)?;
        let info = e.info().clone();
        *env = Some(e);
        return Ok(Response::Opened(info));
    }
    if let Request::TaskBddl { suite, task } = &req {
        return Ok(Response::Text(crate::env::task_bddl(suite, task)?));
    }
    let e = env.as_mut().ok_or_else(|| SimError::Invalid("no task opened in this worker".into()))?;
    Ok(match req {
        Request::Open { .. } | Request::TaskBddl { .. } => unreachable!("handled above"),
        Request::Reset(r, f) => Response::Obs(e.reset_with(&r, f)?),
        Request::Step(a, f) => Response::Step(e.step_with(&a, f)?),
        Request::CheckSuccess => Response::Bool(e.check_success()?),
        Request::ObjectPose(n) => Response::Pose(e.object_pose(&n)?),
        Request::RegionHalfSize(n) => Response::Vec3(e.region_half_size(&n)?),
        Request::ObjectExtent(n) => Response::Extent(e.object_extent(&n)?),
        Request::GetState => Response::State(e.get_state()?),
        Request::SetState(s, f) => Response::Obs(e.set_state_with(&s, f)?),
        Request::InitStates => Response::States(e.init_states()?),
        Request::ModelXml => Response::Text(e.model_xml()?),
        Request::SceneLayout => Response::Layout(e.scene_layout()?),
        Request::BodyPoses(b) => Response::Poses(e.body_poses(&b)?),
        Request::SetBodyPoses(p) => {
            e.set_body_poses(&p)?;
            Response::Done
        }
    })
}
