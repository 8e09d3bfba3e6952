//! What a [`Pool`](super::Pool) needs of its workers: a way to start one on a scene
//! ([`Spawn`]) and, of a started one, to reopen it on another scene in place, to bound a job's
//! waits by a deadline and to tell whether it died ([`Worker`]). [`Processes`] starts
//! `vla sim-worker` processes ([`RemoteEnv`]); [`InProcess`] opens scenes in this process's
//! interpreter ([`LocalEnv`], one scene at a time, for `--workers 0`).
use super::Scene;
use crate::env::LocalEnv;
use crate::error::Result;
use crate::worker::RemoteEnv;
use std::path::PathBuf;
use std::time::Instant;

/// A simulator worker a pool thread holds.
pub trait Worker: Sized {
    /// Opens `scene` in this worker, closing the current one (on failure the worker is dropped
    /// and the pool starts a fresh one).
    fn reopen(self, scene: &Scene) -> Result<Self>;
    /// No answer is awaited past `deadline` (`None`: no job time limit).
    fn set_deadline(&mut self, _deadline: Option<Instant>) {}
    /// Whether the worker died (crashed, killed after a timeout); a dead worker is replaced.
    fn is_dead(&self) -> bool {
        false
    }
}

/// Starts workers; shared by the pool's threads.
pub trait Spawn: Sync {
    type Worker: Worker;
    /// Starts worker `id` with `scene` open, giving up at `deadline`.
    fn spawn(&self, id: usize, scene: &Scene, deadline: Option<Instant>) -> Result<Self::Worker>;
}

/// Worker processes: `program args...`, speaking the protocol of [`crate::worker`].
#[derive(Debug, Clone)]
pub struct Processes {
    pub program: PathBuf,
    pub args: Vec<String>,
}

impl Processes {
    /// `vla sim-worker` of the `vla` binary at `program`.
    pub fn vla(program: impl Into<PathBuf>) -> Self {
        Self { program: program.into(), args: vec!["sim-worker".into()] }
    }
}

impl Spawn for Processes {
    type Worker = RemoteEnv;
    fn spawn(&self, id: usize, scene: &Scene, deadline: Option<Instant>) -> Result<RemoteEnv> {
        let mut env = RemoteEnv::launch(&self.program, &self.args, id)?;
        env.set_deadline(deadline);
        RemoteEnv::reopen(&mut env, &scene.suite, &scene.task, &scene.opts)?;
        Ok(env)
    }
}

impl Worker for RemoteEnv {
    fn reopen(mut self, scene: &Scene) -> Result<Self> {
        RemoteEnv::reopen(&mut self, &scene.suite, &scene.task, &scene.opts)?;
        Ok(self)
    }
    fn set_deadline(&mut self, deadline: Option<Instant>) {
        RemoteEnv::set_deadline(self, deadline);
    }
    fn is_dead(&self) -> bool {
        RemoteEnv::is_dead(self)
    }
}

/// Scenes in this process's embedded interpreter; use with one worker (the interpreter runs one
/// scene at a time). Job deadlines do not apply: nothing can stop a call into it.
#[derive(Debug, Clone, Copy, Default)]
pub struct InProcess;

impl Spawn for InProcess {
    type Worker = LocalEnv;
    fn spawn(&self, _id: usize, scene: &Scene, _deadline: Option<Instant>) -> Result<LocalEnv> {
        LocalEnv::open(&scene.suite, &scene.task, &scene.opts)
    }
}

impl Worker for LocalEnv {
    fn reopen(self, scene: &Scene) -> Result<Self> {
        drop(self); // close the current scene before opening the next
        LocalEnv::open(&scene.suite, &scene.task, &scene.opts)
    }
}
