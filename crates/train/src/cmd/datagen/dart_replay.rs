//! The actions the simulator actually executed in a recorded DART demo (paper §IV Step 2 needs
//! them to replay a head demo's approach in a grafted scene).
//!
//! With `vla datagen --dart` a demo's `actions` are the expert's clean labels while the simulator
//! executed label + noise (`sim::expert::dart`), and the noise is not stored (the official LIBERO
//! layout has no place for it). Replaying the labels open loop therefore leaves the recorded path
//! at the first step: measured on `data/libero_core_full_dart`, 88 of 88 APA grafts left the
//! source path by more than 1 mm at step 1 (4-12 cm by the end) and were all dropped.
//!
//! Every rollout of `vla datagen` is a pure function of its seed (the sampled layout, the joint
//! perturbation and the DART noise come from one seeded generator, the experts are deterministic
//! and so is MuJoCo), and each demo stores that seed (`source_seed`) and its noise settings
//! (`dart_sigma`, `joint_noise`). So the rollout is run again in the head task's own scene, the
//! noise drawn again in the same order, and every re-derived label is checked against the stored
//! one: a demo that does not re-derive (another expert version, another simulator build, a reset
//! whose settling differs) is reported as a [`Mismatch`], never silently replayed with the wrong
//! actions.
use super::{perturb_and_settle, DEFAULT_JOINT_NOISE};
use anyhow::{Context, Result};
use data::format::AttrValue;
use data::tasks::Task;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim::{Env, Frames, Reset};
use std::collections::BTreeMap;

/// Largest difference (action units) between a stored label and its re-derived one that still
/// counts as the same rollout (labels are stored as f64 from f32; a re-run is bit-identical on
/// one build, measured max 0).
pub const LABEL_TOLERANCE: f64 = 1e-4;

/// How a recorded demo's rollout can be run again, read from its attributes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RolloutSeed {
    pub seed: u64,
    pub dart_sigma: f64,
    pub joint_noise: f64,
    /// `vla datagen --layout-margin` of the run that recorded it (0: LIBERO's own regions).
    pub layout_margin_m: f64,
}

impl RolloutSeed {
    /// `None` for a demo without DART noise (its labels are what was executed) or one not made by
    /// `vla datagen` (no `source_seed`, e.g. an official LIBERO file: replayed as recorded).
    pub fn of(extra: &BTreeMap<String, AttrValue>) -> Option<Self> {
        let dart_sigma = match extra.get("dart_sigma") {
            Some(AttrValue::Float(v)) if *v > 0.0 => *v,
            _ => return None,
        };
        let seed = match extra.get("source_seed") {
            Some(AttrValue::Int(v)) => *v as u64,
            _ => return None,
        };
        let joint_noise = float_attr(extra, "joint_noise", DEFAULT_JOINT_NOISE);
        let layout_margin_m = float_attr(extra, super::LAYOUT_MARGIN_ATTR, 0.0);
        Some(Self { seed, dart_sigma, joint_noise, layout_margin_m })
    }
}

/// A demo's float attribute `key`, or `default` where it is absent (demos recorded before the
/// attribute existed were made with the default).
pub(super) fn float_attr(extra: &BTreeMap<String, AttrValue>, key: &str, default: f64) -> f64 {
    match extra.get(key) {
        Some(AttrValue::Float(v)) => *v,
        _ => default,
    }
}

/// A demo whose rollout did not re-derive: the first step whose re-derived label differs from
/// the stored one, and by how much (action units; infinite when the expert finished early).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mismatch {
    pub step: usize,
    pub diff: f64,
}

/// What a re-derivation gives: the executed actions, or where it parted from the stored labels.
pub type Rederived = std::result::Result<Vec<[f32; 7]>, Mismatch>;

/// The first `labels.len()` executed actions of the demo whose stored labels are `labels`,
/// re-derived in `env` (the head task's own scene, opened as `vla datagen` opens it: 10 settle
/// steps), or where the re-derivation parted from the stored labels. Errors are the simulator's.
///
/// Measured on `data/libero_core_full_dart`: every T1 and T2 demo `vla augment` tried
/// re-derived (a graft that touched nothing replayed with a path deviation of 0.0000 m); of T3's 45
/// (the bowl resting on the cookie box) 21 gave another first action in one fresh process
/// (differences 1e-4 to 6e-2), and a different subset in another (3 of the 5 that failed in `vla
/// augment` had re-derived in that process):
/// the layout depended on the process's history. Cause: LIBERO samples the
/// objects on regions from site positions computed before it re-places the fixtures, and a soft
/// reset kept the previous reset's fixtures (an object up to 1.1 cm apart for the same seed). The
/// bridge now restores the fixtures' XML poses before every soft reset, so a sampled layout is a
/// function of its seed (`sim_bridge::a_sampled_layout_is_the_same_after_any_history...`); data
/// generated before that fix keeps failing here and is dropped as `NotReplayable`.
pub fn executed_actions(
    env: &mut dyn Env,
    task: &Task,
    rs: RolloutSeed,
    labels: &[[f32; 7]],
    what: &str,
) -> Result<Rederived> {
    let mut rng = ChaCha8Rng::seed_from_u64(rs.seed);
    env.reset_with(&Reset::sampled(rs.seed, rs.layout_margin_m), Frames::Skip)
        .with_context(|| format!("{what}: resetting to its sampled layout (seed {})", rs.seed))?;
    let mut obs = perturb_and_settle(env, rs.joint_noise, &mut rng, Frames::Skip)?;
    let mut expert = sim::expert::expert_for(task.suite.as_str(), task.name, rs.seed)?;
    let mut out = Vec::with_capacity(labels.len());
    for (step, stored) in labels.iter().enumerate() {
        if expert.finished() {
            return Ok(Err(Mismatch { step, diff: f64::INFINITY }));
        }
        let label = expert.act(env, &obs)?;
        let diff = label.iter().zip(stored).map(|(a, b)| (f64::from(*a) - f64::from(*b)).abs()).fold(0.0, f64::max);
        if diff > LABEL_TOLERANCE {
            return Ok(Err(Mismatch { step, diff }));
        }
        let executed = sim::expert::dart::perturb(label, expert.phase(), rs.dart_sigma, &mut rng);
        out.push(executed);
        obs = env.step_with(&executed, Frames::Skip)?.obs;
    }
    Ok(Ok(out))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn attrs(kv: &[(&str, AttrValue)]) -> BTreeMap<String, AttrValue> {
        kv.iter().map(|(k, v)| (k.to_string(), v.clone())).collect()
    }

    #[test]
    fn only_seeded_dart_demos_need_re_deriving() {
        let dart = attrs(&[("dart_sigma", AttrValue::Float(0.25)), ("source_seed", AttrValue::Int(7))]);
        assert_eq!(
            RolloutSeed::of(&dart),
            Some(RolloutSeed { seed: 7, dart_sigma: 0.25, joint_noise: DEFAULT_JOINT_NOISE, layout_margin_m: 0.0 })
        );
        let mut with_noise = dart.clone();
        with_noise.insert("joint_noise".into(), AttrValue::Float(0.05));
        assert_eq!(RolloutSeed::of(&with_noise).map(|r| r.joint_noise), Some(0.05));
        assert_eq!(RolloutSeed::of(&attrs(&[("source_seed", AttrValue::Int(7))])), None, "no DART");
        assert_eq!(
            RolloutSeed::of(&attrs(&[("dart_sigma", AttrValue::Float(0.0)), ("source_seed", AttrValue::Int(7))])),
            None,
            "sigma 0"
        );
        assert_eq!(RolloutSeed::of(&attrs(&[("dart_sigma", AttrValue::Float(0.25))])), None, "official file");
    }
}
