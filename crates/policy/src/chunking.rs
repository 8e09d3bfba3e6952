//! How predicted action chunks become one action per control step (`vla eval`, the Python
//! package, `vla serve`'s clients).
//!
//! The policy predicts the next K actions from one observation (`model.chunk`). Two ways to
//! execute them, mutually exclusive ([`Execution`]):
//!
//! - **Horizon H** (`--action-horizon H`, default H = K): query the policy, execute the first H
//!   actions of the chunk open loop, then query again. H = 1 queries every step and executes only
//!   the first action; with K = 1 that is the single-step policy of before chunks.
//! - **Temporal ensembling** (`--ensemble`, ACT, Zhao et al. 2023): query every step and keep the
//!   chunks predicted at earlier steps. A chunk predicted at step s holds predictions for steps
//!   s..s+K. The action executed at step t is the weighted mean of every stored prediction for t,
//!   with weights `w_i = exp(-m * i)`, `i = 0` for the OLDEST prediction (ACT's convention, so
//!   with m > 0 older predictions weigh more; m = `--ensemble-decay`, ACT's 0.01). The mean is over
//!   the continuous (de-tokenised) actions; the gripper dimension is then snapped to ±1 by sign
//!   (`> 0` closes, else open, as `ActionTokenizer` binarises it).
//!
//! Either way, `--sticky-gripper N` (SimplerEnv's "sticky gripper" for RT-1 and Octo) can hold a
//! gripper command for N steps once the executed command switches, whatever the policy says in
//! between. Why (docs/measured.md, T8): a chunk that ends in "close" is re-queried from a state
//! where it again says "open for a few steps, then close", so the fingers start closing in the
//! chunk's last slots, reopen in the next chunk's first ones and never close around the object.
//!
//! [`Executor`] holds the per-episode state (the queue, or the ensemble buffer); one is built per
//! episode, so nothing carries over between episodes. Everything here is pure and unit-tested.
use crate::error::{PolicyError, Result};
use model::GRIPPER_DIM;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// One action (OSC_POSE deltas, then the gripper).
pub type Action = [f32; model::ACTION_DIM];

/// ACT's ensembling decay.
pub const DEFAULT_ENSEMBLE_DECAY: f64 = 0.01;

/// How predicted chunks are executed; recorded in `eval_config.json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Execution {
    /// K, the actions the checkpoint predicts per query.
    pub chunk: usize,
    /// H: actions executed per query (`None` with ensembling, which queries every step).
    pub action_horizon: Option<usize>,
    /// m of the ensembling weights `exp(-m * i)` (`None` without ensembling).
    pub ensemble_decay: Option<f64>,
    /// N: once the executed gripper command switches, hold the new one for N steps (`None` off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sticky_gripper: Option<usize>,
    /// Each action token is its logits' median bin instead of the argmax (`model::median_bin`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub median_decoding: bool,
}

impl Execution {
    /// Validates the command-line choice against the checkpoint's chunk size K.
    /// `horizon` and `ensemble` are mutually exclusive; `decay` needs `ensemble`.
    pub fn resolve(chunk: usize, horizon: Option<usize>, ensemble: bool, decay: Option<f64>) -> Result<Self> {
        if chunk == 0 {
            return Err(PolicyError::Policy("the checkpoint's model.chunk is 0".into()));
        }
        if ensemble {
            if horizon.is_some() {
                return Err(PolicyError::Plan(
                    "--ensemble queries the policy every step; it cannot be combined with --action-horizon".into(),
                ));
            }
            let m = decay.unwrap_or(DEFAULT_ENSEMBLE_DECAY);
            if !m.is_finite() {
                return Err(PolicyError::Plan(format!("--ensemble-decay must be a finite number, got {m}")));
            }
            return Ok(Self {
                chunk,
                action_horizon: None,
                ensemble_decay: Some(m),
                sticky_gripper: None,
                median_decoding: false,
            });
        }
        if decay.is_some() {
            return Err(PolicyError::Plan("--ensemble-decay only applies with --ensemble".into()));
        }
        let h = horizon.unwrap_or(chunk);
        if h == 0 || h > chunk {
            return Err(PolicyError::Plan(format!(
                "--action-horizon {h} is out of range: the checkpoint predicts {chunk} action(s) per query, so it must be 1..={chunk}"
            )));
        }
        Ok(Self { chunk, action_horizon: Some(h), ensemble_decay: None, sticky_gripper: None, median_decoding: false })
    }

    /// What an evaluation without chunks did (K = 1, one action per query).
    pub fn single_step() -> Self {
        Self { chunk: 1, action_horizon: Some(1), ensemble_decay: None, sticky_gripper: None, median_decoding: false }
    }

    /// With the gripper held for `n` steps after a switch; `0` turns holding off.
    pub fn with_sticky_gripper(mut self, n: usize) -> Self {
        self.sticky_gripper = (n > 0).then_some(n);
        self
    }

    /// With tokens decoded as their median bin (`true`) or their argmax.
    pub fn with_median_decoding(mut self, on: bool) -> Self {
        self.median_decoding = on;
        self
    }

    /// `chunk 8, horizon 8` / `chunk 8, temporal ensemble m = 0.01`, then `, sticky gripper N`.
    pub fn describe(&self) -> String {
        let base = match (self.action_horizon, self.ensemble_decay) {
            (_, Some(m)) => format!("chunk {}, temporal ensemble m = {m}", self.chunk),
            (Some(h), None) => format!("chunk {}, horizon {h}", self.chunk),
            (None, None) => format!("chunk {}", self.chunk),
        };
        let base = match self.sticky_gripper {
            Some(n) => format!("{base}, sticky gripper {n}"),
            None => base,
        };
        if self.median_decoding {
            format!("{base}, median decoding")
        } else {
            base
        }
    }
}

/// Ensembling weights of `n` predictions for one step, oldest first: `exp(-m * i)`.
pub fn ensemble_weights(n: usize, m: f64) -> Vec<f64> {
    (0..n).map(|i| (-m * i as f64).exp()).collect()
}

/// The gripper command of an averaged action: `+1` when positive, else `-1`.
pub fn snap_gripper(v: f32) -> f32 {
    if v > 0.0 {
        1.0
    } else {
        -1.0
    }
}

/// Weighted mean of `predictions` (oldest first) under [`ensemble_weights`], gripper snapped.
/// `None` when there is nothing to average.
pub fn ensemble_mean(predictions: &[Action], m: f64) -> Option<Action> {
    if predictions.is_empty() {
        return None;
    }
    let w = ensemble_weights(predictions.len(), m);
    let total: f64 = w.iter().sum();
    let mut out = [0f32; model::ACTION_DIM];
    for (d, o) in out.iter_mut().enumerate() {
        let s: f64 = predictions.iter().zip(&w).map(|(a, w)| f64::from(a[d]) * w).sum();
        *o = (s / total) as f32;
    }
    out[GRIPPER_DIM] = snap_gripper(out[GRIPPER_DIM]);
    Some(out)
}

/// Chunks predicted at earlier steps, each tagged with the step it was predicted at.
#[derive(Debug, Clone, Default)]
pub struct EnsembleBuffer {
    chunks: VecDeque<(usize, Vec<Action>)>,
}

impl EnsembleBuffer {
    /// Stores the chunk predicted at `step` (its action k is the prediction for `step + k`).
    pub fn push(&mut self, step: usize, chunk: Vec<Action>) {
        self.chunks.push_back((step, chunk));
    }

    /// Every stored prediction for `step`, oldest first.
    pub fn predictions_for(&self, step: usize) -> Vec<Action> {
        self.chunks.iter().filter(|(s, _)| *s <= step).filter_map(|(s, c)| c.get(step - s).copied()).collect()
    }

    /// Drops the chunks that predict nothing at or after `step`.
    pub fn forget_before(&mut self, step: usize) {
        self.chunks.retain(|(s, c)| s + c.len() > step);
    }

    pub fn len(&self) -> usize {
        self.chunks.len()
    }

    pub fn is_empty(&self) -> bool {
        self.chunks.is_empty()
    }
}

/// The sticky-gripper rule as a state machine: the executed gripper command of the previous
/// step (while a switch is held, that is the held command) and the steps it is still held for.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StickyGripper {
    last: Option<f32>,
    left: usize,
}

impl StickyGripper {
    /// The gripper command to execute when the policy asks for `wanted`, holding every switch
    /// for `n` steps (the switching step included). The first command of an episode is no
    /// switch.
    pub fn apply(&mut self, n: usize, wanted: f32) -> f32 {
        let out = match self.last {
            Some(held) if self.left > 0 => {
                self.left -= 1;
                held
            }
            Some(prev) if prev != wanted => {
                self.left = n.saturating_sub(1);
                wanted
            }
            _ => wanted,
        };
        self.last = Some(out);
        out
    }
}

/// Per-episode execution state: which step comes next, the queued actions or the ensemble
/// buffer, the sticky gripper, and how many times the policy was queried.
#[derive(Debug, Clone)]
pub struct Executor {
    exec: Execution,
    step: usize,
    queue: VecDeque<Action>,
    buffer: EnsembleBuffer,
    sticky: StickyGripper,
    queries: usize,
}

impl Executor {
    pub fn new(exec: Execution) -> Self {
        Self {
            exec,
            step: 0,
            queue: VecDeque::new(),
            buffer: EnsembleBuffer::default(),
            sticky: StickyGripper::default(),
            queries: 0,
        }
    }

    /// Forward passes so far.
    pub fn queries(&self) -> usize {
        self.queries
    }

    /// Whether the next [`Executor::next`] runs the policy (so reads the observation): every
    /// step with ensembling, else when the queue of H actions is empty.
    pub fn will_query(&self) -> bool {
        self.exec.ensemble_decay.is_some() || self.queue.is_empty()
    }

    /// The action for the next step. `query` runs the policy on the current observation and
    /// returns its chunk; it is called only on the steps that need a new chunk.
    pub fn next(&mut self, query: impl FnOnce() -> Result<Vec<Action>>) -> Result<Action> {
        let t = self.step;
        let mut action = match self.exec.ensemble_decay {
            Some(m) => {
                let chunk = self.checked(query()?)?;
                self.buffer.push(t, chunk);
                let a = ensemble_mean(&self.buffer.predictions_for(t), m)
                    .ok_or_else(|| PolicyError::Policy(format!("no prediction for step {t}")))?;
                self.buffer.forget_before(t + 1);
                a
            }
            None => {
                if self.queue.is_empty() {
                    let chunk = self.checked(query()?)?;
                    let h = self.exec.action_horizon.unwrap_or(self.exec.chunk);
                    self.queue.extend(chunk.into_iter().take(h));
                }
                self.queue
                    .pop_front()
                    .ok_or_else(|| PolicyError::Policy("the policy returned an empty chunk".into()))?
            }
        };
        if let Some(n) = self.exec.sticky_gripper {
            action[GRIPPER_DIM] = self.sticky.apply(n, action[GRIPPER_DIM]);
        }
        self.step += 1;
        Ok(action)
    }

    fn checked(&mut self, chunk: Vec<Action>) -> Result<Vec<Action>> {
        self.queries += 1;
        if chunk.len() != self.exec.chunk {
            return Err(PolicyError::Policy(format!(
                "the policy returned {} actions, its config says chunk = {}",
                chunk.len(),
                self.exec.chunk
            )));
        }
        Ok(chunk)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fake policy: the chunk queried at step `s` predicts, for step `u = s + k`, an action
    /// whose dim 0 is `u` (step alignment) and dim 1 is `s` (which query it came from).
    fn chunk_at(s: usize, k: usize, grip: f32) -> Vec<Action> {
        (0..k).map(|i| [(s + i) as f32, s as f32, 0.5, 0.0, 0.0, 0.0, grip]).collect()
    }

    fn run(exec: Execution, steps: usize) -> (Vec<Action>, Vec<usize>) {
        let mut e = Executor::new(exec);
        let mut queried = Vec::new();
        let mut out = Vec::new();
        let mut announced = Vec::new();
        for t in 0..steps {
            if e.will_query() {
                announced.push(t);
            }
            out.push(
                e.next(|| {
                    queried.push(t);
                    Ok(chunk_at(t, exec.chunk, 1.0))
                })
                .unwrap(),
            );
        }
        assert_eq!(e.queries(), queried.len());
        assert_eq!(announced, queried, "will_query announces exactly the steps that query");
        (out, queried)
    }

    #[test]
    fn resolve_defaults_to_the_whole_chunk_and_validates() {
        assert_eq!(Execution::resolve(8, None, false, None).unwrap().action_horizon, Some(8));
        assert_eq!(Execution::resolve(8, Some(3), false, None).unwrap().action_horizon, Some(3));
        for bad in [0, 9] {
            let e = Execution::resolve(8, Some(bad), false, None).unwrap_err().to_string();
            assert!(e.contains("--action-horizon") && e.contains("1..=8"), "{e}");
        }
        let e = Execution::resolve(8, Some(2), true, None).unwrap_err().to_string();
        assert!(e.contains("--ensemble") && e.contains("--action-horizon"), "{e}");
        assert!(Execution::resolve(8, None, false, Some(0.1)).is_err());
        assert!(Execution::resolve(8, None, true, Some(f64::NAN)).is_err());
        assert!(Execution::resolve(0, None, false, None).is_err());
        let ens = Execution::resolve(8, None, true, None).unwrap();
        assert_eq!((ens.action_horizon, ens.ensemble_decay), (None, Some(DEFAULT_ENSEMBLE_DECAY)));
        assert_eq!(Execution::resolve(1, None, false, None).unwrap(), Execution::single_step());
        assert_eq!(ens.describe(), "chunk 8, temporal ensemble m = 0.01");
    }

    #[test]
    fn a_sticky_gripper_holds_each_switch_for_n_steps() {
        // The pattern of the T8 failure: "open, open, close, close" chunk after chunk.
        let wanted = [-1.0, -1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1.0, -1.0, -1.0];
        let mut g = StickyGripper::default();
        let out: Vec<f32> = wanted.iter().map(|&w| g.apply(3, w)).collect();
        // The switch at step 2 holds close through step 4 (3 steps); step 5 follows the policy's
        // open again, a switch held through step 7, so the closes asked at 6 and 7 are ignored.
        assert_eq!(out, [-1.0, -1.0, 1.0, 1.0, 1.0, -1.0, -1.0, -1.0, -1.0, -1.0]);
        // The first command is no switch; n = 1 is no holding at all.
        let mut g = StickyGripper::default();
        assert_eq!(g.apply(5, 1.0), 1.0);
        assert_eq!(g.apply(5, 1.0), 1.0);
        let mut g = StickyGripper::default();
        let one: Vec<f32> = wanted.iter().map(|&w| g.apply(1, w)).collect();
        assert_eq!(one, wanted);
    }

    #[test]
    fn the_executor_applies_the_sticky_gripper_after_the_horizon() {
        let exec = Execution::resolve(4, None, false, None).unwrap().with_sticky_gripper(6);
        assert_eq!(exec.describe(), "chunk 4, horizon 4, sticky gripper 6");
        assert_eq!(Execution::resolve(4, None, false, None).unwrap().with_sticky_gripper(0).sticky_gripper, None);
        let mut e = Executor::new(exec);
        // Every chunk says "open, open, close, close".
        let grips: Vec<f32> = (0..12)
            .map(|_| {
                e.next(|| Ok([-1.0, -1.0, 1.0, 1.0].iter().map(|&g| [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, g]).collect()))
                    .unwrap()[GRIPPER_DIM]
            })
            .collect();
        assert_eq!(grips, [-1.0, -1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, -1.0, -1.0, -1.0, -1.0]);
        // Recorded only when set, so older eval_config.json files read and compare as before.
        let plain = serde_json::to_string(&Execution::resolve(4, None, false, None).unwrap()).unwrap();
        assert!(!plain.contains("sticky"), "{plain}");
        let back: Execution = serde_json::from_str(&serde_json::to_string(&exec).unwrap()).unwrap();
        assert_eq!(back, exec);
    }

    #[test]
    fn weights_are_exp_decay_with_the_oldest_first() {
        let w = ensemble_weights(3, 0.01);
        assert_eq!(w[0], 1.0);
        assert!((w[1] - (-0.01f64).exp()).abs() < 1e-15 && (w[2] - (-0.02f64).exp()).abs() < 1e-15);
        // A large decay leaves the oldest prediction in charge, a negative one the newest.
        let old = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];
        let new = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
        let a = ensemble_mean(&[old, new], 50.0).unwrap();
        assert!((a[0] - 1.0).abs() < 1e-6 && a[6] == -1.0, "{a:?}");
        let b = ensemble_mean(&[old, new], -50.0).unwrap();
        assert!(b[0].abs() < 1e-6 && b[6] == 1.0, "{b:?}");
        // m = 0 is the plain mean.
        assert_eq!(ensemble_mean(&[old, new], 0.0).unwrap()[0], 0.5);
        assert!(ensemble_mean(&[], 0.01).is_none());
    }

    #[test]
    fn gripper_is_snapped_by_sign_after_the_mean() {
        assert_eq!((snap_gripper(0.3), snap_gripper(-0.2), snap_gripper(0.0)), (1.0, -1.0, -1.0));
        let c = |g: f32| [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, g];
        // Two closes against one open: the mean is positive, so close.
        assert_eq!(ensemble_mean(&[c(1.0), c(-1.0), c(1.0)], 0.0).unwrap()[6], 1.0);
        assert_eq!(ensemble_mean(&[c(-1.0), c(-1.0), c(1.0)], 0.0).unwrap()[6], -1.0);
        // An exact tie opens, like ActionTokenizer's binarisation of 0.
        assert_eq!(ensemble_mean(&[c(1.0), c(-1.0)], 0.0).unwrap()[6], -1.0);
    }

    #[test]
    fn ensemble_averages_every_stored_prediction_for_the_current_step() {
        let exec = Execution::resolve(3, None, true, Some(0.5)).unwrap();
        let (out, queried) = run(exec, 6);
        assert_eq!(queried, vec![0, 1, 2, 3, 4, 5], "queries every step");
        for (t, a) in out.iter().enumerate() {
            // Every prediction averaged is a prediction for step t ...
            assert_eq!(a[0], t as f32, "step {t}");
            // ... from the queries max(0, t-2)..=t, oldest first with weights exp(-0.5 i).
            let from: Vec<f64> = (t.saturating_sub(2)..=t).map(|s| s as f64).collect();
            let w = ensemble_weights(from.len(), 0.5);
            let want = from.iter().zip(&w).map(|(s, w)| s * w).sum::<f64>() / w.iter().sum::<f64>();
            assert!((f64::from(a[1]) - want).abs() < 1e-6, "step {t}: {} vs {want}", a[1]);
            assert_eq!(a[6], 1.0);
        }
    }

    #[test]
    fn ensemble_buffer_forgets_chunks_that_no_longer_reach_the_future() {
        let mut b = EnsembleBuffer::default();
        for s in 0..10 {
            b.push(s, chunk_at(s, 4, 1.0));
            assert_eq!(b.predictions_for(s).len(), (s + 1).min(4));
            b.forget_before(s + 1);
            assert!(b.len() <= 3, "{}", b.len());
        }
        assert!(b.predictions_for(100).is_empty() && !b.is_empty());
    }

    #[test]
    fn k1_is_the_single_step_policy_under_both_modes() {
        let a = |t: usize| -> Action {
            [0.1 * t as f32, -0.3, 0.7, 0.01, 0.0, 0.2, if t.is_multiple_of(2) { 1.0 } else { -1.0 }]
        };
        for exec in [Execution::single_step(), Execution::resolve(1, None, true, None).unwrap()] {
            let mut e = Executor::new(exec);
            for t in 0..5 {
                let got = e.next(|| Ok(vec![a(t)])).unwrap();
                assert_eq!(got, a(t), "{exec:?} step {t}: bit-equal to the policy's own action");
            }
            assert_eq!(e.queries(), 5);
        }
    }

    #[test]
    fn horizon_executes_h_actions_per_query_in_order() {
        let (out, queried) = run(Execution::resolve(4, None, false, None).unwrap(), 10);
        assert_eq!(queried, vec![0, 4, 8]);
        assert!(out.iter().enumerate().all(|(t, a)| a[0] == t as f32), "the chunk is executed in time order");
        assert_eq!(out[5][1], 4.0, "step 5 comes from the query at step 4");
        let (out, queried) = run(Execution::resolve(4, Some(2), false, None).unwrap(), 7);
        assert_eq!(queried, vec![0, 2, 4, 6]);
        assert!(out.iter().enumerate().all(|(t, a)| a[0] == t as f32 && a[1] == (t - t % 2) as f32));
        let (_, queried) = run(Execution::resolve(4, Some(1), false, None).unwrap(), 3);
        assert_eq!(queried, vec![0, 1, 2]);
    }

    #[test]
    fn a_chunk_of_the_wrong_length_is_an_error() {
        let mut e = Executor::new(Execution::resolve(4, None, false, None).unwrap());
        let err = e.next(|| Ok(chunk_at(0, 3, 1.0))).unwrap_err().to_string();
        assert!(err.contains("3 actions") && err.contains("chunk = 4"), "{err}");
        let mut e = Executor::new(Execution::resolve(4, None, true, None).unwrap());
        assert!(e.next(|| Ok(vec![])).is_err());
    }
}
