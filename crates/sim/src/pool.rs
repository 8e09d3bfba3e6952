//! One pool of simulator workers for every command that runs many jobs in LIBERO scenes
//! (`vla eval`, `datagen`, `augment`, `expert-check`, `sim-check`), so that spawning, task
//! affinity, time limits and replacing dead workers are written once.
//!
//! [`Pool::run`] serves a list of jobs, each with the [`Scene`] it runs in, on N threads. Each
//! thread holds one worker ([`Spawn`], [`Worker`]; a `vla sim-worker` process with
//! [`Processes`]), prefers jobs of the scene it has open (opening a scene costs seconds, a reset a
//! fraction of one) and otherwise reopens its worker in place ([`Seat`]). A worker that died —
//! crashed, or killed when a job ran past its time limit ([`Pool::with_job_timeout`]) — is
//! replaced for the next job; the job that saw it die gets the error, which carries the dead
//! worker's stderr tail. The caller's closure does the job's own work; the pool returns the
//! results in job order and reports each as it finishes ([`Finished`], in completion order, on
//! the calling thread), for progress bars and for writing results as they come (resumable runs).
//! A job's error stops the run: no new jobs start, the running ones finish, the error returns.
mod seat;
mod spawn;
#[cfg(test)]
mod tests;

pub use seat::Seat;
pub use spawn::{InProcess, Processes, Spawn, Worker};

use crate::error::SimError;
use crate::obs::EnvOptions;
use seat::Open;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{mpsc, Mutex};
use std::time::{Duration, Instant};

/// The scene a job runs in: a task of a suite opened with options (an edited scene through
/// `opts.bddl_override`). Jobs with equal scenes share an open worker.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub suite: String,
    pub task: String,
    pub opts: EnvOptions,
}

impl Scene {
    pub fn new(suite: impl Into<String>, task: impl Into<String>, opts: EnvOptions) -> Self {
        Self { suite: suite.into(), task: task.into(), opts }
    }

    /// `suite/task`.
    pub fn id(&self) -> String {
        format!("{}/{}", self.suite, self.task)
    }
}

/// A job that finished, as [`Pool::run`] reports it.
pub struct Finished<'a, R> {
    /// The job's position in the list given to [`Pool::run`].
    pub index: usize,
    /// The worker that ran it.
    pub worker: usize,
    pub result: &'a R,
    /// Jobs finished so far (this one included), of `total`.
    pub done: usize,
    pub total: usize,
}

/// N simulator worker threads; see the module documentation.
pub struct Pool<S> {
    spawner: S,
    workers: usize,
    job_timeout: Option<Duration>,
    spawns: AtomicUsize,
}

/// The run's jobs not taken yet: (index, scene index, job).
type Queue<J> = Mutex<VecDeque<(usize, usize, J)>>;

/// Takes the next job, preferring one of the scene the thread has open.
fn take<J>(queue: &Queue<J>, open: Option<usize>) -> Option<(usize, usize, J)> {
    let mut q = queue.lock().ok()?;
    if let Some(s) = open {
        if let Some(i) = q.iter().position(|j| j.1 == s) {
            return q.remove(i);
        }
    }
    q.pop_front()
}

impl<S: Spawn> Pool<S> {
    /// A pool of (at most) `workers` threads starting workers with `spawner`.
    pub fn new(spawner: S, workers: usize) -> Self {
        Self { spawner, workers, job_timeout: None, spawns: AtomicUsize::new(0) }
    }

    /// Kills a worker that has not answered when a job has run for `limit` (the job fails with
    /// the worker's stderr tail; the next job gets a fresh worker).
    pub fn with_job_timeout(mut self, limit: Duration) -> Self {
        self.job_timeout = Some(limit);
        self
    }

    /// Threads a run of `jobs` jobs uses: one per worker, no more than jobs, at least one.
    pub fn threads(&self, jobs: usize) -> usize {
        self.workers.min(jobs).max(1)
    }

    /// Workers started so far (first starts, task switches whose reopen failed, replacements).
    pub fn spawns(&self) -> usize {
        self.spawns.load(Ordering::Relaxed)
    }

    /// Runs `work` on every job and returns the results in job order; `each` sees every result
    /// as it finishes, on this thread. The first error of `work` or `each` ends the run.
    pub fn run<J, X, R, E, W, F>(&self, jobs: Vec<(Scene, J)>, work: W, mut each: F) -> Result<Vec<R>, E>
    where
        J: Send,
        R: Send,
        E: Send + From<SimError>,
        W: Fn(&mut Seat<'_, S, X>, J) -> Result<R, E> + Sync,
        F: FnMut(Finished<'_, R>) -> Result<(), E>,
    {
        let total = jobs.len();
        let mut scenes: Vec<Scene> = Vec::new();
        let mut queue = VecDeque::with_capacity(total);
        for (index, (scene, job)) in jobs.into_iter().enumerate() {
            let s = match scenes.iter().position(|s| *s == scene) {
                Some(s) => s,
                None => {
                    scenes.push(scene);
                    scenes.len() - 1
                }
            };
            queue.push_back((index, s, job));
        }
        let queue = Mutex::new(queue);
        let abort = AtomicBool::new(false);
        let mut results: Vec<Option<R>> = (0..total).map(|_| None).collect();
        let mut failed: Option<E> = None;
        std::thread::scope(|s| {
            let (tx, rx) = mpsc::channel();
            let handles: Vec<_> = (0..self.threads(total))
                .map(|id| {
                    let (tx, queue, scenes, work, abort) = (tx.clone(), &queue, &scenes, &work, &abort);
                    s.spawn(move || self.serve(id, queue, scenes, work, abort, tx))
                })
                .collect();
            drop(tx);
            let mut done = 0;
            for (index, worker, r) in rx {
                match r {
                    Ok(r) if failed.is_none() => {
                        done += 1;
                        if let Err(e) = each(Finished { index, worker, result: &r, done, total }) {
                            abort.store(true, Ordering::Relaxed);
                            failed = Some(e);
                        }
                        results[index] = Some(r);
                    }
                    Ok(_) => {}
                    Err(e) => {
                        abort.store(true, Ordering::Relaxed);
                        failed.get_or_insert(e);
                    }
                }
            }
            for (id, h) in handles.into_iter().enumerate() {
                if h.join().is_err() {
                    let e = SimError::Worker { worker: id, message: "its pool thread panicked".into() };
                    failed.get_or_insert(e.into());
                }
            }
        });
        if let Some(e) = failed {
            return Err(e);
        }
        results
            .into_iter()
            .collect::<Option<Vec<R>>>()
            .ok_or_else(|| E::from(SimError::Worker { worker: 0, message: "the pool ended with jobs not run".into() }))
    }

    /// One thread: takes jobs until the queue is empty or the run is aborted.
    fn serve<J, X, R, E, W>(
        &self,
        id: usize,
        queue: &Queue<J>,
        scenes: &[Scene],
        work: &W,
        abort: &AtomicBool,
        tx: mpsc::Sender<(usize, usize, Result<R, E>)>,
    ) where
        W: Fn(&mut Seat<'_, S, X>, J) -> Result<R, E>,
    {
        let mut open: Option<Open<S::Worker, X>> = None;
        while !abort.load(Ordering::Relaxed) {
            let Some((index, scene_id, job)) = take(queue, open.as_ref().map(|o| o.scene)) else { break };
            let deadline = self.job_timeout.map(|t| Instant::now() + t);
            let mut seat = Seat { pool: self, id, scene_id, scene: &scenes[scene_id], open: &mut open, deadline };
            let r = work(&mut seat, job);
            if r.is_err() {
                abort.store(true, Ordering::Relaxed); // before this thread can take another job
            }
            if let Some(o) = open.as_mut() {
                if o.worker.is_dead() {
                    tracing::warn!("worker {id} died; the next job starts a new one");
                    open = None;
                } else {
                    o.worker.set_deadline(None);
                }
            }
            if tx.send((index, id, r)).is_err() {
                break;
            }
        }
    }
}
