//! Which episodes an evaluation runs (LIBERO protocol, paper §III-C/§V: "30 rollouts across three
//! random seeds" per task, each from one of the task's 50 official init states).
//!
//! Episode `e` of seed `s` starts from init state `perm_s[e]`, where `perm_s` is a Fisher–Yates
//! shuffle of `0..50` driven by `ChaCha8Rng::seed_from_u64(s)` — the same permutation for every
//! task. With greedy decoding and a deterministic simulator, a VLA policy's seeds differ only in
//! which init states they draw (30 of 50 each, so seeds overlap); the scripted expert also takes a
//! per-episode noise seed derived from (seed, task, episode).
//!
//! `vla select` plans instead start every episode from a freshly sampled layout
//! ([`Start::Sampled`]), never from an official init state (those stay held out for the reported
//! evaluation): candidate layout seeds are [`layout_seed`]`(seed, task, episode, attempt)`, a
//! hash under its own domain string, so they are the same for every checkpoint (a paired
//! comparison) and disjoint from `vla datagen`'s demo seeds; the rollout takes the first
//! candidate whose layout is not a look-alike of an official one (`layouts.rs`).
//!
//! Step limits: the paper's code allows 350 policy steps per episode for every task (our default).
//! LIBERO's own evaluation uses per-suite limits — libero_spatial 220, libero_object 280,
//! libero_goal 300, libero_10 520, libero_90 400 — selected with `--max-steps libero`. The 10
//! settle no-op steps after each reset are not counted (the bridge runs them in `reset`).
use super::error::{EvalError, Result};
use data::tasks::Task;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Official init states per LIBERO task.
pub const LIBERO_INIT_STATES: usize = 50;

/// The paper's code: 350 policy steps for every task.
pub const PAPER_MAX_STEPS: usize = 350;

/// Per-episode policy step limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepLimit {
    /// The same limit for every task.
    Fixed(usize),
    /// LIBERO's per-suite limits.
    Libero,
}

impl StepLimit {
    /// `350` or `libero`.
    pub fn parse(s: &str) -> Result<Self> {
        match s.trim() {
            "libero" => Ok(Self::Libero),
            t => match t.parse::<usize>() {
                Ok(n) if n > 0 => Ok(Self::Fixed(n)),
                _ => Err(EvalError::Plan(format!(
                    "--max-steps {s:?}: give a positive number of policy steps or `libero`"
                ))),
            },
        }
    }

    /// The limit for a task of `suite`.
    pub fn for_suite(&self, suite: &str) -> usize {
        match self {
            Self::Fixed(n) => *n,
            Self::Libero => libero_suite_limit(suite),
        }
    }
}

impl std::fmt::Display for StepLimit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Fixed(n) => write!(f, "{n}"),
            Self::Libero => f.write_str("libero"),
        }
    }
}

/// LIBERO's evaluation step limit of a suite (`run_libero_eval` in OpenVLA / LIBERO's scripts).
pub fn libero_suite_limit(suite: &str) -> usize {
    match suite {
        "libero_spatial" => 220,
        "libero_object" => 280,
        "libero_goal" => 300,
        "libero_10" => 520,
        "libero_90" => 400,
        _ => PAPER_MAX_STEPS,
    }
}

/// Seeded permutation of `0..n` (Fisher–Yates over ChaCha8).
pub fn init_permutation(seed: u64, n: usize) -> Vec<usize> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut p: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = rng.random_range(0..=i);
        p.swap(i, j);
    }
    p
}

/// Noise seed of the scripted expert for one episode (FNV-1a of seed, task id, episode).
pub fn expert_seed(seed: u64, task_id: &str, episode: usize) -> u64 {
    let mut h = data::hash::Fnv1a::default();
    h.u64(seed);
    h.str(task_id);
    h.u64(episode as u64);
    h.finish()
}

/// Layouts tried per sampled episode before it fails (a look-alike of an official init state is
/// refused and the next attempt's seed is drawn).
pub const MAX_LAYOUT_ATTEMPTS: usize = 8;

/// Sampled episodes per task and seed at most.
pub const MAX_SAMPLED_EPISODES: usize = 1000;

/// Domain of [`layout_seed`], which keeps selection layouts apart from `vla datagen`'s seeds.
const LAYOUT_DOMAIN: &str = "vla select: sampled layout";

/// `Reset::Sampled` seed of attempt `attempt` of sampled episode `episode` of `seed` on a task
/// (FNV-1a of a domain string, seed, task id, episode and attempt).
pub fn layout_seed(seed: u64, task_id: &str, episode: usize, attempt: usize) -> u64 {
    let mut h = data::hash::Fnv1a::default();
    h.str(LAYOUT_DOMAIN);
    h.u64(seed);
    h.str(task_id);
    h.u64(episode as u64);
    h.u64(attempt as u64);
    h.finish()
}

/// Where an episode starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Start {
    /// One of the task's official init states (`vla eval`).
    Init(usize),
    /// A freshly sampled layout, seeds from [`layout_seed`] (`vla select`).
    Sampled,
}

impl Start {
    /// The official init state, if the episode starts from one.
    pub fn init(&self) -> Option<usize> {
        match self {
            Self::Init(i) => Some(*i),
            Self::Sampled => None,
        }
    }
}

/// Identifies one episode across runs of the same evaluation.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct EpisodeKey {
    /// `suite/name`.
    pub task: String,
    pub seed: u64,
    pub episode: usize,
}

/// One planned episode.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Job {
    /// Index into the plan's task list.
    pub task: usize,
    pub seed: u64,
    pub episode: usize,
    pub start: Start,
    pub max_steps: usize,
}

/// Every episode of an evaluation, task-major, then seed, then episode.
#[derive(Debug, Clone)]
pub struct Plan {
    pub tasks: Vec<&'static Task>,
    pub seeds: Vec<u64>,
    pub episodes: usize,
    pub step_limit: StepLimit,
    /// Episodes start from sampled layouts (`vla select`), not official init states.
    pub sampled: bool,
    pub jobs: Vec<Job>,
}

impl Plan {
    pub fn new(tasks: Vec<&'static Task>, seeds: Vec<u64>, episodes: usize, step_limit: StepLimit) -> Result<Self> {
        if tasks.is_empty() {
            return Err(EvalError::Plan("no tasks to evaluate".into()));
        }
        if seeds.is_empty() {
            return Err(EvalError::Plan("--seeds: give at least one seed".into()));
        }
        if let Some(s) = seeds.iter().enumerate().find_map(|(i, s)| seeds[..i].contains(s).then_some(s)) {
            return Err(EvalError::Plan(format!("--seeds: seed {s} listed twice")));
        }
        if episodes == 0 || episodes > LIBERO_INIT_STATES {
            return Err(EvalError::Plan(format!(
                "--episodes {episodes}: must be 1..={LIBERO_INIT_STATES} (each episode of a seed starts from a different official init state)"
            )));
        }
        let mut jobs = Vec::with_capacity(tasks.len() * seeds.len() * episodes);
        for (ti, t) in tasks.iter().enumerate() {
            let max_steps = step_limit.for_suite(t.suite.as_str());
            for &seed in &seeds {
                let perm = init_permutation(seed, LIBERO_INIT_STATES);
                jobs.extend((0..episodes).map(|e| Job {
                    task: ti,
                    seed,
                    episode: e,
                    start: Start::Init(perm[e]),
                    max_steps,
                }));
            }
        }
        Ok(Self { tasks, seeds, episodes, step_limit, sampled: false, jobs })
    }

    /// A plan whose episodes start from sampled layouts ([`Start::Sampled`], `vla select`).
    pub fn sampled(tasks: Vec<&'static Task>, seeds: Vec<u64>, episodes: usize, step_limit: StepLimit) -> Result<Self> {
        if episodes == 0 || episodes > MAX_SAMPLED_EPISODES {
            return Err(EvalError::Plan(format!("--episodes {episodes}: must be 1..={MAX_SAMPLED_EPISODES}")));
        }
        let mut p = Self::new(tasks, seeds, 1, step_limit)?;
        p.jobs.clear();
        for (ti, t) in p.tasks.iter().enumerate() {
            let max_steps = step_limit.for_suite(t.suite.as_str());
            for &seed in &p.seeds {
                p.jobs.extend((0..episodes).map(|e| Job {
                    task: ti,
                    seed,
                    episode: e,
                    start: Start::Sampled,
                    max_steps,
                }));
            }
        }
        p.episodes = episodes;
        p.sampled = true;
        Ok(p)
    }

    /// How the episodes start, for reports.
    pub fn describe_starts(&self) -> String {
        if self.sampled {
            format!("episode e of seed s on task t starts from a freshly sampled layout (LIBERO's placement sampler), Reset::Sampled(FNV-1a(\"{LAYOUT_DOMAIN}\", s, t, e, attempt)), the first attempt (of {MAX_LAYOUT_ATTEMPTS}) that is no look-alike of an official init state; never an official init state")
        } else {
            "episode e of seed s starts from official init state perm_s[e], perm_s = Fisher-Yates shuffle of 0..50 by ChaCha8(seed s)".into()
        }
    }

    pub fn key(&self, j: &Job) -> EpisodeKey {
        EpisodeKey { task: self.tasks[j.task].id(), seed: j.seed, episode: j.episode }
    }
}

/// `0,1,2` → seeds.
pub fn parse_seeds(s: &str) -> Result<Vec<u64>> {
    s.split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.parse::<u64>().map_err(|_| EvalError::Plan(format!("--seeds {s:?}: {t:?} is not a non-negative integer")))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn permutations_are_seeded_and_complete() {
        let a = init_permutation(0, 50);
        let mut sorted = a.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..50).collect::<Vec<_>>());
        assert_eq!(a, init_permutation(0, 50));
        assert_ne!(a, init_permutation(1, 50));
        assert_ne!(a, (0..50).collect::<Vec<_>>());
    }

    #[test]
    fn plan_covers_tasks_seeds_and_episodes() {
        let tasks = data::task_set::parse_task_set("core:1,4").unwrap();
        let p = Plan::new(tasks, vec![0, 1, 2], 30, StepLimit::Libero).unwrap();
        assert_eq!(p.jobs.len(), 2 * 3 * 30);
        // Within one (task, seed) the init states are distinct.
        let s0: Vec<usize> =
            p.jobs.iter().filter(|j| j.task == 0 && j.seed == 1).filter_map(|j| j.start.init()).collect();
        let mut d = s0.clone();
        d.sort_unstable();
        d.dedup();
        assert_eq!(d.len(), 30);
        // Same seed, other task: the same init states.
        let s1: Vec<usize> =
            p.jobs.iter().filter(|j| j.task == 1 && j.seed == 1).filter_map(|j| j.start.init()).collect();
        assert_eq!(s0, s1);
        assert_eq!(p.jobs[0].max_steps, 220, "libero_spatial");
        assert_eq!(p.jobs.last().unwrap().max_steps, 280, "libero_object");
        let keys: std::collections::HashSet<EpisodeKey> = p.jobs.iter().map(|j| p.key(j)).collect();
        assert_eq!(keys.len(), p.jobs.len());
    }

    #[test]
    fn bad_plans_are_refused() {
        let tasks = data::task_set::parse_task_set("core:1").unwrap();
        assert!(Plan::new(tasks.clone(), vec![0], 51, StepLimit::Fixed(350)).is_err());
        assert!(Plan::new(tasks.clone(), vec![0], 0, StepLimit::Fixed(350)).is_err());
        assert!(Plan::new(tasks.clone(), vec![], 5, StepLimit::Fixed(350)).is_err());
        assert!(Plan::new(tasks, vec![3, 3], 5, StepLimit::Fixed(350)).is_err());
        assert!(Plan::new(vec![], vec![0], 5, StepLimit::Fixed(350)).is_err());
        assert_eq!(StepLimit::parse("350").unwrap(), StepLimit::Fixed(350));
        assert_eq!(StepLimit::parse("libero").unwrap(), StepLimit::Libero);
        assert!(StepLimit::parse("0").is_err() && StepLimit::parse("x").is_err());
        assert_eq!(parse_seeds("0, 1,2").unwrap(), vec![0, 1, 2]);
        assert!(parse_seeds("0,-1").is_err());
    }

    #[test]
    fn sampled_plans_start_from_layout_seeds() {
        let tasks = data::task_set::parse_task_set("core:1,4").unwrap();
        let p = Plan::sampled(tasks.clone(), vec![0], 60, StepLimit::Fixed(20)).unwrap();
        assert_eq!(p.jobs.len(), 2 * 60, "more episodes than official init states is fine");
        assert!(p.sampled && p.jobs.iter().all(|j| j.start == Start::Sampled && j.start.init().is_none()));
        assert!(p.describe_starts().contains("sampled layout"));
        assert!(Plan::sampled(tasks.clone(), vec![0], 0, StepLimit::Fixed(20)).is_err());
        assert!(Plan::sampled(tasks, vec![0], MAX_SAMPLED_EPISODES + 1, StepLimit::Fixed(20)).is_err());
        // Seeds differ across every coordinate and are stable.
        let a = layout_seed(0, "libero_goal/x", 0, 0);
        assert_eq!(a, layout_seed(0, "libero_goal/x", 0, 0));
        for b in [
            layout_seed(1, "libero_goal/x", 0, 0),
            layout_seed(0, "libero_goal/y", 0, 0),
            layout_seed(0, "libero_goal/x", 1, 0),
            layout_seed(0, "libero_goal/x", 0, 1),
        ] {
            assert_ne!(a, b);
        }
    }

    #[test]
    fn selection_layout_seeds_are_disjoint_from_datagens() {
        // The bridge seeds numpy with `seed % 2^32`, so compare what it sees, per task (the same
        // seed on another task is another scene). Datagen: its default --seed 0 and the seeds the
        // repo's data used (up to 15), every demo slot of the FULL counts, every attempt of
        // --max-attempts 6. Selection: seed 0, 50 episodes, every attempt.
        for t in data::task_set::parse_task_set("core").unwrap() {
            let datagen: std::collections::HashSet<u64> = (0..16)
                .flat_map(|s| (0..100).flat_map(move |slot| (0..6).map(move |a| (s, slot, a))))
                .map(|(s, slot, a)| crate::cmd::datagen::attempt_seed(s, t, slot, a) % (1 << 32))
                .collect();
            for e in 0..50 {
                for a in 0..MAX_LAYOUT_ATTEMPTS {
                    let s = layout_seed(0, &t.id(), e, a);
                    assert!(!datagen.contains(&(s % (1 << 32))), "{} episode {e} attempt {a}", t.id());
                }
            }
        }
    }

    #[test]
    fn expert_seeds_differ() {
        let a = expert_seed(0, "libero_goal/x", 0);
        assert_ne!(a, expert_seed(1, "libero_goal/x", 0));
        assert_ne!(a, expert_seed(0, "libero_goal/y", 0));
        assert_ne!(a, expert_seed(0, "libero_goal/x", 1));
    }
}
