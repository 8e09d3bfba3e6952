//! A pool thread's worker as one job sees it: [`Seat::env`] hands out the worker with the job's
//! scene open — the thread's current worker when it already has that scene, the same worker
//! reopened in place when it has another (no interpreter start-up), a fresh one when it has none
//! (the first job, or after the last worker died or was discarded). Nothing is started until a
//! job asks, so a job that needs no simulator (e.g. one of a task datagen gave up on) costs none.
use super::{Pool, Scene, Spawn, Worker};
use crate::error::Result;
use std::sync::atomic::Ordering;
use std::time::Instant;

/// A thread's open worker: the scene it has open (an index into the run's scenes), the worker,
/// and what the caller cached about that scene (cleared when the scene changes).
pub(super) struct Open<W, X> {
    pub scene: usize,
    pub worker: W,
    pub cache: Option<X>,
}

/// One job's access to its thread's worker. `X` is the caller's per-scene cache (e.g. a task's
/// official layouts), kept while the worker keeps the scene.
pub struct Seat<'a, S: Spawn, X> {
    pub(super) pool: &'a Pool<S>,
    pub(super) id: usize,
    pub(super) scene_id: usize,
    pub(super) scene: &'a Scene,
    pub(super) open: &'a mut Option<Open<S::Worker, X>>,
    pub(super) deadline: Option<Instant>,
}

impl<S: Spawn, X> Seat<'_, S, X> {
    /// The worker's id (0..threads), the `worker` of its errors.
    pub fn worker_id(&self) -> usize {
        self.id
    }

    /// The scene this job runs in.
    pub fn scene(&self) -> &Scene {
        self.scene
    }

    /// The worker with the job's scene open (started or reopened if need be).
    pub fn env(&mut self) -> Result<&mut S::Worker> {
        Ok(self.env_and_cache()?.0)
    }

    /// [`Seat::env`] and the cache of the open scene (`None` until the caller fills it).
    pub fn env_and_cache(&mut self) -> Result<(&mut S::Worker, &mut Option<X>)> {
        let open = match self.open.take() {
            Some(mut o) if o.scene == self.scene_id => {
                o.worker.set_deadline(self.deadline);
                self.open.insert(o)
            }
            Some(mut o) => {
                o.worker.set_deadline(self.deadline); // bounds the reopen too
                match o.worker.reopen(self.scene) {
                    Ok(worker) => self.open.insert(Open { scene: self.scene_id, worker, cache: None }),
                    Err(e) => {
                        tracing::warn!(
                            "worker {}: reopening {} failed ({e}); starting a new worker",
                            self.id,
                            self.scene.id()
                        );
                        self.spawn()?
                    }
                }
            }
            None => self.spawn()?, // the spawner sets the deadline
        };
        Ok((&mut open.worker, &mut open.cache))
    }

    /// Drops the worker (after a failure that may have left it in an unknown state); the next
    /// job that asks for one gets a fresh process.
    pub fn discard(&mut self) {
        *self.open = None;
    }

    fn spawn(&mut self) -> Result<&mut Open<S::Worker, X>> {
        self.pool.spawns.fetch_add(1, Ordering::Relaxed);
        let worker = self.pool.spawner.spawn(self.id, self.scene, self.deadline)?;
        Ok(self.open.insert(Open { scene: self.scene_id, worker, cache: None }))
    }
}
