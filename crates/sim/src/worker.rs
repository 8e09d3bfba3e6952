//! Parallel environments through worker processes (`vla sim-worker`), one interpreter each.
//!
//! Frames on stdin/stdout: `[u32 LE length][JSON]` then `[u32 LE length][raw bytes]`, the raw part
//! carrying images so they do not go through JSON. Anything Python or MuJoCo prints goes to the
//! worker's stderr (fd 1 is moved aside before the interpreter starts). The parent keeps the tail
//! of each worker's stderr so a crash is reported with it, and a request that gets no answer within
//! the timeout (or before a job's deadline, [`RemoteEnv::set_deadline`]) kills the worker instead
//! of hanging; a killed worker says so ([`RemoteEnv::is_dead`]) so a pool can replace it.
use crate::env::{Env, LocalEnv};
use crate::error::{Result, SimError};
use crate::obs::{EnvOptions, Extent, Frames, Observation, Pose, Reset, SceneLayout, StepOutput, TaskInfo};
use serde::{Deserialize, Serialize};
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Debug, Serialize, Deserialize)]
enum Request {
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
enum Response {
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

fn write_frame(w: &mut impl Write, header: &[u8], raw: &[u8]) -> std::io::Result<()> {
    w.write_all(&(header.len() as u32).to_le_bytes())?;
    w.write_all(header)?;
    w.write_all(&(raw.len() as u32).to_le_bytes())?;
    w.write_all(raw)?;
    w.flush()
}

fn read_chunk(r: &mut impl Read) -> std::io::Result<Vec<u8>> {
    let mut len = [0u8; 4];
    r.read_exact(&mut len)?;
    let mut buf = vec![0u8; u32::from_le_bytes(len) as usize];
    r.read_exact(&mut buf)?;
    Ok(buf)
}

fn read_frame(r: &mut impl Read) -> std::io::Result<(Vec<u8>, Vec<u8>)> {
    let header = read_chunk(r)?;
    let raw = read_chunk(r)?;
    Ok((header, raw))
}

fn obs_raw(o: &Observation) -> Vec<u8> {
    let mut raw = o.agentview.clone();
    if let Some(w) = &o.wrist {
        raw.extend_from_slice(w);
    }
    raw
}

fn attach_raw(o: &mut Observation, raw: &[u8], wrist: bool) -> Result<()> {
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

/// A LIBERO scene in a worker subprocess; implements [`Env`] like [`LocalEnv`].
pub struct RemoteEnv {
    id: usize,
    child: Child,
    stdin: Option<BufWriter<ChildStdin>>,
    frames: Receiver<std::io::Result<(Vec<u8>, Vec<u8>)>>,
    stderr_tail: Arc<Mutex<Vec<u8>>>,
    timeout: Duration,
    /// No answer is awaited past this instant (a job's time limit, set by the pool).
    deadline: Option<Instant>,
    /// The process was killed or found gone; every further request fails.
    dead: bool,
    info: TaskInfo,
}

const STDERR_TAIL: usize = 16 * 1024;

impl RemoteEnv {
    /// Starts `program args...` (e.g. `vla sim-worker`) and opens a task in it.
    pub fn spawn(program: &Path, args: &[&str], id: usize, suite: &str, task: &str, opts: &EnvOptions) -> Result<Self> {
        let mut me = Self::launch(program, args, id)?;
        me.reopen(suite, task, opts)?;
        Ok(me)
    }

    /// Starts `program args...` without opening a task (`reopen` opens one).
    pub(crate) fn launch<S: AsRef<std::ffi::OsStr>>(program: &Path, args: &[S], id: usize) -> Result<Self> {
        let mut child = Command::new(program)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| SimError::Worker {
                worker: id,
                message: format!("cannot start {}: {e}", program.display()),
            })?;
        let (Some(stdin), Some(stdout), Some(stderr)) = (child.stdin.take(), child.stdout.take(), child.stderr.take())
        else {
            return Err(SimError::Worker { worker: id, message: "worker pipes missing".into() });
        };
        let tail = Arc::new(Mutex::new(Vec::new()));
        let t2 = Arc::clone(&tail);
        std::thread::spawn(move || {
            let mut r = BufReader::new(stderr);
            let mut buf = [0u8; 4096];
            while let Ok(n) = r.read(&mut buf) {
                if n == 0 {
                    break;
                }
                if let Ok(mut t) = t2.lock() {
                    t.extend_from_slice(&buf[..n]);
                    let excess = t.len().saturating_sub(STDERR_TAIL);
                    t.drain(..excess);
                }
            }
        });
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut r = BufReader::new(stdout);
            loop {
                let f = read_frame(&mut r);
                let stop = f.is_err();
                if tx.send(f).is_err() || stop {
                    break;
                }
            }
        });
        Ok(Self {
            id,
            child,
            stdin: Some(BufWriter::new(stdin)),
            frames: rx,
            stderr_tail: tail,
            timeout: Duration::from_secs(600),
            deadline: None,
            dead: false,
            info: TaskInfo::default(),
        })
    }

    /// Opens another task (or an edited scene, `opts.bddl_override`) in the same worker process,
    /// closing the current one; cheaper than a new worker (no interpreter start-up).
    pub fn reopen(&mut self, suite: &str, task: &str, opts: &EnvOptions) -> Result<()> {
        let req = Request::Open { suite: suite.into(), task: task.into(), opts: opts.clone() };
        match self.request(&req)? {
            (Response::Opened(info), _) => {
                self.info = info;
                Ok(())
            }
            (other, _) => Err(self.unexpected(other)),
        }
    }

    /// The BDDL text of a benchmark task, read by the worker's interpreter.
    pub fn task_bddl(&mut self, suite: &str, task: &str) -> Result<String> {
        match self.request(&Request::TaskBddl { suite: suite.into(), task: task.into() })? {
            (Response::Text(t), _) => Ok(t),
            (other, _) => Err(self.unexpected(other)),
        }
    }

    /// Longest wait for one answer before the worker is declared hung and killed (default 600 s).
    pub fn set_timeout(&mut self, t: Duration) {
        self.timeout = t;
    }

    /// No answer is awaited past `deadline` (`None`: only the timeout applies); a request still
    /// unanswered then kills the worker like a timeout.
    pub fn set_deadline(&mut self, deadline: Option<Instant>) {
        self.deadline = deadline;
    }

    /// Whether the process was killed (timeout, deadline) or found dead; it answers nothing more.
    pub fn is_dead(&self) -> bool {
        self.dead
    }

    fn died(&mut self, what: &str) -> SimError {
        self.dead = true;
        let _ = self.child.kill();
        let status = self.child.wait().map(|s| s.to_string()).unwrap_or_else(|e| e.to_string());
        std::thread::sleep(Duration::from_millis(50));
        let tail = self.stderr_tail.lock().map(|t| String::from_utf8_lossy(&t).into_owned()).unwrap_or_default();
        SimError::Worker { worker: self.id, message: format!("{what} ({status}); its stderr ends with:\n{tail}") }
    }

    fn unexpected(&mut self, r: Response) -> SimError {
        SimError::Protocol(format!("worker {} sent an unexpected answer: {r:?}", self.id))
    }

    fn request(&mut self, req: &Request) -> Result<(Response, Vec<u8>)> {
        let header = serde_json::to_vec(req).map_err(|e| SimError::Protocol(e.to_string()))?;
        let sent = match self.stdin.as_mut() {
            Some(w) => write_frame(w, &header, &[]).is_ok(),
            None => false,
        };
        if !sent {
            return Err(self.died("worker exited"));
        }
        let left = self.deadline.map(|d| d.saturating_duration_since(Instant::now()));
        let wait = left.map_or(self.timeout, |l| l.min(self.timeout));
        let (h, raw) = match self.frames.recv_timeout(wait) {
            Ok(Ok(f)) => f,
            Ok(Err(_)) | Err(RecvTimeoutError::Disconnected) => return Err(self.died("worker exited")),
            Err(RecvTimeoutError::Timeout) if wait < self.timeout => {
                return Err(self.died("the job's time limit ran out while waiting for an answer, killed"))
            }
            Err(RecvTimeoutError::Timeout) => {
                return Err(self.died(&format!("no answer within {:?}, killed", self.timeout)))
            }
        };
        let resp: Response = serde_json::from_slice(&h).map_err(|e| SimError::Protocol(e.to_string()))?;
        match resp {
            Response::Error { invalid: true, message } => Err(SimError::Invalid(message)),
            Response::Error { invalid: false, message } => Err(SimError::Worker { worker: self.id, message }),
            r => Ok((r, raw)),
        }
    }

    fn obs(&mut self, req: &Request) -> Result<Observation> {
        match self.request(req)? {
            (Response::Obs(mut o), raw) => {
                attach_raw(&mut o, &raw, self.info.wrist)?;
                Ok(o)
            }
            (r, _) => Err(self.unexpected(r)),
        }
    }
}

impl Env for RemoteEnv {
    fn info(&self) -> &TaskInfo {
        &self.info
    }
    fn reset(&mut self, how: &Reset) -> Result<Observation> {
        self.reset_with(how, Frames::Render)
    }
    fn step(&mut self, action: &[f32]) -> Result<StepOutput> {
        self.step_with(action, Frames::Render)
    }
    fn set_state(&mut self, state: &[f64]) -> Result<Observation> {
        self.set_state_with(state, Frames::Render)
    }
    fn reset_with(&mut self, how: &Reset, frames: Frames) -> Result<Observation> {
        self.obs(&Request::Reset(how.clone(), frames))
    }
    fn set_state_with(&mut self, state: &[f64], frames: Frames) -> Result<Observation> {
        self.obs(&Request::SetState(state.to_vec(), frames))
    }
    fn step_with(&mut self, action: &[f32], frames: Frames) -> Result<StepOutput> {
        crate::obs::validate_action(action)?;
        match self.request(&Request::Step(action.to_vec(), frames))? {
            (Response::Step(mut s), raw) => {
                attach_raw(&mut s.obs, &raw, self.info.wrist)?;
                Ok(s)
            }
            (r, _) => Err(self.unexpected(r)),
        }
    }
    fn check_success(&mut self) -> Result<bool> {
        match self.request(&Request::CheckSuccess)? {
            (Response::Bool(b), _) => Ok(b),
            (r, _) => Err(self.unexpected(r)),
        }
    }
    fn object_pose(&mut self, name: &str) -> Result<Pose> {
        match self.request(&Request::ObjectPose(name.into()))? {
            (Response::Pose(p), _) => Ok(p),
            (r, _) => Err(self.unexpected(r)),
        }
    }
    fn region_half_size(&mut self, name: &str) -> Result<[f64; 3]> {
        match self.request(&Request::RegionHalfSize(name.into()))? {
            (Response::Vec3(v), _) => Ok(v),
            (r, _) => Err(self.unexpected(r)),
        }
    }
    fn object_extent(&mut self, name: &str) -> Result<Extent> {
        match self.request(&Request::ObjectExtent(name.into()))? {
            (Response::Extent(x), _) => Ok(x),
            (r, _) => Err(self.unexpected(r)),
        }
    }
    fn get_state(&mut self) -> Result<Vec<f64>> {
        match self.request(&Request::GetState)? {
            (Response::State(s), _) => Ok(s),
            (r, _) => Err(self.unexpected(r)),
        }
    }
    fn init_states(&mut self) -> Result<Vec<Vec<f64>>> {
        match self.request(&Request::InitStates)? {
            (Response::States(s), _) => Ok(s),
            (r, _) => Err(self.unexpected(r)),
        }
    }
    fn model_xml(&mut self) -> Result<String> {
        match self.request(&Request::ModelXml)? {
            (Response::Text(s), _) => Ok(s),
            (r, _) => Err(self.unexpected(r)),
        }
    }
    fn scene_layout(&mut self) -> Result<SceneLayout> {
        match self.request(&Request::SceneLayout)? {
            (Response::Layout(l), _) => Ok(l),
            (r, _) => Err(self.unexpected(r)),
        }
    }
    fn body_poses(&mut self, bodies: &[String]) -> Result<Vec<Pose>> {
        match self.request(&Request::BodyPoses(bodies.to_vec()))? {
            (Response::Poses(p), _) => Ok(p),
            (r, _) => Err(self.unexpected(r)),
        }
    }
    fn set_body_poses(&mut self, poses: &[(String, Pose)]) -> Result<()> {
        match self.request(&Request::SetBodyPoses(poses.to_vec()))? {
            (Response::Done, _) => Ok(()),
            (r, _) => Err(self.unexpected(r)),
        }
    }
}

impl Drop for RemoteEnv {
    fn drop(&mut self) {
        // Closing stdin ends the worker's loop; give it a moment, then make sure it is gone.
        drop(self.stdin.take());
        for _ in 0..50 {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
