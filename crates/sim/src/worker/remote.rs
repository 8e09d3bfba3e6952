//! The parent's handle on one worker process: spawns it, keeps the tail of its stderr so a crash
//! is reported with it, and kills it when a request gets no answer within the timeout (or before a
//! job's deadline) instead of hanging; a killed worker says so ([`RemoteEnv::is_dead`]) so a pool
//! can replace it.
use super::protocol::{attach_raw, read_frame, write_frame, Request, Response};
use crate::env::Env;
use crate::error::{Result, SimError};
use crate::obs::{EnvOptions, Extent, Frames, Observation, Pose, Reset, SceneLayout, StepOutput, TaskInfo};
use std::io::{BufReader, BufWriter, Read};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A LIBERO scene in a worker subprocess; implements [`Env`] like [`LocalEnv`](crate::env::LocalEnv).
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
