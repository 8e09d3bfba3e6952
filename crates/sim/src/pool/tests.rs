//! The pool without Python: a fake worker that logs what the pool asks of it, and worker
//! processes (`sh`) that die at start or never answer.
use super::*;
use crate::error::Result;
use std::sync::Arc;

type Log = Arc<Mutex<Vec<String>>>;

fn push(log: &Log, s: String) {
    log.lock().unwrap_or_else(|e| e.into_inner()).push(s);
}

fn events(log: &Log) -> Vec<String> {
    log.lock().unwrap_or_else(|e| e.into_inner()).clone()
}

struct Fake {
    log: Log,
    fail_reopen: bool,
}

struct FakeWorker {
    id: usize,
    log: Log,
    fail_reopen: bool,
    dead: bool,
}

impl Spawn for Fake {
    type Worker = FakeWorker;
    fn spawn(&self, id: usize, scene: &Scene, _deadline: Option<Instant>) -> Result<FakeWorker> {
        push(&self.log, format!("spawn {id} {}", scene.task));
        Ok(FakeWorker { id, log: Arc::clone(&self.log), fail_reopen: self.fail_reopen, dead: false })
    }
}

impl Worker for FakeWorker {
    fn reopen(self, scene: &Scene) -> Result<Self> {
        push(&self.log, format!("reopen {} {}", self.id, scene.task));
        if self.fail_reopen {
            return Err(SimError::Worker { worker: self.id, message: "cannot reopen".into() });
        }
        Ok(self)
    }
    fn is_dead(&self) -> bool {
        self.dead
    }
}

fn fake(workers: usize, fail_reopen: bool) -> (Pool<Fake>, Log) {
    let log = Log::default();
    (Pool::new(Fake { log: Arc::clone(&log), fail_reopen }, workers), log)
}

fn scene(task: &str) -> Scene {
    Scene::new("suite", task, EnvOptions::default())
}

/// Jobs `0..n` alternating over `tasks`.
fn jobs(n: usize, tasks: &[&str]) -> Vec<(Scene, usize)> {
    (0..n).map(|i| (scene(tasks[i % tasks.len()]), i)).collect()
}

#[test]
fn results_come_back_in_job_order_and_each_is_reported_once() {
    let (pool, _) = fake(3, false);
    let mut seen = Vec::new();
    let out = pool
        .run(
            jobs(7, &["a", "b"]),
            |seat: &mut Seat<'_, Fake, ()>, j| -> Result<usize> {
                seat.env()?;
                Ok(j * 10)
            },
            |f| {
                seen.push((f.index, *f.result, f.done, f.total));
                Ok(())
            },
        )
        .unwrap();
    assert_eq!(out, (0..7).map(|j| j * 10).collect::<Vec<_>>());
    assert_eq!(seen.iter().map(|s| s.2).collect::<Vec<_>>(), (1..=7).collect::<Vec<_>>());
    seen.sort();
    assert_eq!(
        seen.iter().map(|s| (s.0, s.1, s.3)).collect::<Vec<_>>(),
        (0..7).map(|j| (j, j * 10, 7)).collect::<Vec<_>>()
    );
}

#[test]
fn a_thread_keeps_its_scene_then_reopens_in_place() {
    let (pool, log) = fake(1, false);
    let work = |seat: &mut Seat<'_, Fake, usize>, j: usize| -> Result<usize> {
        let (_, cache) = seat.env_and_cache()?;
        let first = *cache.get_or_insert(j); // the first job of the scene fills the cache
        push(&log, format!("job {j} cache {first}"));
        Ok(first)
    };
    let out = pool.run(jobs(4, &["a", "b"]), work, |_| Ok(())).unwrap();
    assert_eq!(out, [0, 1, 0, 1]);
    assert_eq!(
        events(&log),
        ["spawn 0 a", "job 0 cache 0", "job 2 cache 0", "reopen 0 b", "job 1 cache 1", "job 3 cache 1"]
    );
    assert_eq!(pool.spawns(), 1);
}

#[test]
fn dead_and_discarded_workers_are_replaced_and_failed_reopens_too() {
    let (pool, log) = fake(1, false);
    let work = |seat: &mut Seat<'_, Fake, ()>, j: usize| -> Result<()> {
        let env = seat.env()?;
        if j == 0 {
            env.dead = true;
        } else if j == 1 {
            seat.discard();
        }
        Ok(())
    };
    pool.run(jobs(3, &["a"]), work, |_| Ok(())).unwrap();
    assert_eq!(events(&log), ["spawn 0 a", "spawn 0 a", "spawn 0 a"]);
    assert_eq!(pool.spawns(), 3);

    let (pool, log) = fake(1, true);
    pool.run(jobs(2, &["a", "b"]), |seat: &mut Seat<'_, Fake, ()>, _| seat.env().map(|_| ()), |_| Ok(())).unwrap();
    assert_eq!(events(&log), ["spawn 0 a", "reopen 0 b", "spawn 0 b"]);
}

#[test]
fn jobs_that_ask_for_no_worker_start_none() {
    let (pool, log) = fake(2, false);
    let out = pool.run(jobs(3, &["a"]), |_: &mut Seat<'_, Fake, ()>, j| Ok::<_, SimError>(j), |_| Ok(())).unwrap();
    assert_eq!(out, [0, 1, 2]);
    assert!(events(&log).is_empty());
    assert_eq!(pool.spawns(), 0);
}

#[test]
fn an_error_stops_the_run() {
    let (pool, log) = fake(1, false);
    let work = |_: &mut Seat<'_, Fake, ()>, j: usize| -> Result<usize> {
        push(&log, format!("job {j}"));
        if j == 1 {
            return Err(SimError::Invalid("job 1 fails".into()));
        }
        Ok(j)
    };
    let e = pool.run(jobs(4, &["a"]), work, |_| Ok(())).unwrap_err();
    assert_eq!(e.to_string(), "job 1 fails");
    assert_eq!(events(&log), ["job 0", "job 1"]);

    let (pool, _) = fake(1, false);
    let mut reported = 0;
    let e = pool
        .run(
            jobs(4, &["a"]),
            |_: &mut Seat<'_, Fake, ()>, j| Ok::<_, SimError>(j),
            |_| {
                reported += 1;
                Err(SimError::Invalid("cannot write".into()))
            },
        )
        .unwrap_err();
    assert_eq!((e.to_string(), reported), ("cannot write".to_string(), 1));
}

fn sh(script: &str) -> Processes {
    Processes { program: "sh".into(), args: vec!["-c".into(), script.into()] }
}

#[test]
fn a_worker_that_dies_fails_its_job_with_its_stderr_and_is_replaced() {
    let pool = Pool::new(sh("echo boom-from-pool >&2; exit 3"), 1);
    let work = |seat: &mut Seat<'_, Processes, ()>, _| Ok::<_, SimError>(seat.env().err().map(|e| e.to_string()));
    let out = pool.run(jobs(2, &["a"]), work, |_| Ok(())).unwrap();
    for e in &out {
        let e = e.as_deref().unwrap_or_default();
        assert!(e.contains("sim worker 0") && e.contains("boom-from-pool"), "{e}");
    }
    assert_eq!(pool.spawns(), 2);
}

#[test]
fn a_job_past_its_time_limit_kills_its_worker() {
    // `cat` reads the requests and never answers.
    let pool = Pool::new(sh("cat >/dev/null"), 1).with_job_timeout(Duration::from_millis(200));
    let work = |seat: &mut Seat<'_, Processes, ()>, _| Ok::<_, SimError>(seat.env().err().map(|e| e.to_string()));
    let out = pool.run(jobs(1, &["a"]), work, |_| Ok(())).unwrap();
    let e = out[0].as_deref().unwrap_or_default();
    assert!(e.contains("time limit ran out"), "{e}");
}
