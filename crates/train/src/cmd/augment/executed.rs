//! The executed actions of DART head demos, kept in the output directory.
//!
//! A `vla datagen --dart` demo records the expert's clean labels, while the simulator executed
//! label + noise, so a graft replays the executed actions to follow the recorded path
//! (`datagen::dart_replay`). Re-deriving them needs the head task's own scene, opened as
//! `vla datagen` opens it (no BDDL override, 10 settle steps), not the grafted one. So the
//! preparation pass ([`super::scenes`]) derives them once per pool segment into
//! `<out>/executed/<head task>/<demo>.json` (atomic writes, so a resumed run keeps what it
//! finished), and every graft of the segment reads them back ([`super::job::Source`]).
use super::plan::Segment;
use crate::cmd::datagen::dart_replay::{executed_actions, Mismatch, Rederived, RolloutSeed};
use anyhow::{Context, Result};
use data::format::DatasetReader;
use data::json_io::{read_json, write_json_atomic};
use data::tasks::Task;
use serde::{Deserialize, Serialize};
use sim::Env;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// One segment's executed actions as stored, with what they were derived from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Stored {
    file: PathBuf,
    demo: String,
    seed: u64,
    dart_sigma: f64,
    joint_noise: f64,
    /// The first executed actions of the demo (at least the segment's), widened to f64 so the
    /// JSON round trip gives the f32 values back exactly; empty when it did not re-derive.
    actions: Vec<[f64; 7]>,
    /// The step at which the re-derived label parted from the stored one (the demo is then not
    /// replayed), and by how much; absent when it re-derived.
    #[serde(default)]
    mismatch: Option<(usize, f64)>,
}

/// How the rollout of segment `seg`'s demo can be run again, if it needs re-deriving (a DART
/// demo made by `vla datagen`); `None`: its labels are what was executed.
pub fn needed(r: &DatasetReader, seg: &Segment) -> Result<Option<RolloutSeed>> {
    let extra = r.demo_extra(seg.demo).with_context(|| format!("{} {}", seg.file.display(), seg.demo_name))?;
    Ok(RolloutSeed::of(&extra))
}

/// Where the executed actions of `seg` (a demo of head task `task`) are kept.
pub fn path(out: &Path, task: &Task, seg: &Segment) -> PathBuf {
    out.join("executed").join(task.name).join(format!("{}.json", seg.demo_name))
}

/// The segment's executed actions (or where they stopped re-deriving), if an earlier pass stored
/// them for this demo and seed; `None` when they are missing or were derived from something else
/// (they are derived again).
pub fn load(out: &Path, task: &Task, seg: &Segment, rs: RolloutSeed) -> Result<Option<Rederived>> {
    let p = path(out, task, seg);
    if !p.exists() {
        return Ok(None);
    }
    let s: Stored = read_json(&p)?;
    let same = s.file == seg.file
        && s.demo == seg.demo_name
        && s.seed == rs.seed
        && s.dart_sigma == rs.dart_sigma
        && s.joint_noise == rs.joint_noise
        && (s.actions.len() >= seg.end || s.mismatch.is_some_and(|(step, _)| step < seg.end));
    if !same {
        tracing::warn!("{}: stored for another demo or segment; deriving them again", p.display());
        return Ok(None);
    }
    if let Some((step, diff)) = s.mismatch {
        return Ok(Some(Err(Mismatch { step, diff })));
    }
    Ok(Some(Ok(s.actions[..seg.end].iter().map(|a| a.map(|v| v as f32)).collect())))
}

fn save(out: &Path, task: &Task, seg: &Segment, rs: RolloutSeed, got: &Rederived) -> Result<()> {
    let p = path(out, task, seg);
    if let Some(dir) = p.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let s = Stored {
        file: seg.file.clone(),
        demo: seg.demo_name.clone(),
        seed: rs.seed,
        dart_sigma: rs.dart_sigma,
        joint_noise: rs.joint_noise,
        actions: got.as_ref().map(|a| a.iter().map(|a| a.map(f64::from)).collect()).unwrap_or_default(),
        mismatch: got.as_ref().err().map(|m| (m.step, m.diff)),
    };
    Ok(write_json_atomic(&p, &s)?)
}

/// Derives and stores the executed actions of segment `seg` (rollout `rs`) in `env`, the head
/// task's own scene.
pub fn derive(
    env: &mut dyn Env,
    task: &Task,
    r: &DatasetReader,
    seg: &Segment,
    rs: RolloutSeed,
    out: &Path,
) -> Result<()> {
    let what = format!("{} {}", seg.file.display(), seg.demo_name);
    let mut labels = r.actions(seg.demo).with_context(|| what.clone())?;
    labels.truncate(seg.end);
    let t0 = Instant::now();
    let got = executed_actions(env, task, rs, &labels, &what)?;
    save(out, task, seg, rs, &got)?;
    match &got {
        Ok(a) => {
            tracing::debug!("{what}: {} executed actions re-derived in {:.1} s", a.len(), t0.elapsed().as_secs_f64())
        }
        Err(m) => tracing::warn!(
            "{what}: its DART rollout does not re-derive (step {}, label differs by {:.1e}); not grafted from",
            m.step,
            m.diff
        ),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn segment(end: usize) -> Segment {
        Segment {
            head_task: "libero_spatial/x".into(),
            file: PathBuf::from("/data/x_demo.hdf5"),
            demo: 3,
            demo_name: "demo_3".into(),
            end,
            demo_len: 90,
            wrist: true,
        }
    }

    #[test]
    fn augment_executed_actions_round_trip_exactly_and_stale_ones_are_redone() {
        let dir = tempfile::tempdir().unwrap();
        let task = &data::tasks::CORE_TASKS[0].task;
        let rs = RolloutSeed { seed: 11, dart_sigma: 0.25, joint_noise: 0.02, layout_margin_m: 0.0 };
        let seg = segment(40);
        assert_eq!(load(dir.path(), task, &seg, rs).unwrap(), None, "nothing stored yet");
        // Values whose shortest decimal forms are long: they must come back bit for bit.
        let actions: Vec<[f32; 7]> = (0..40)
            .map(|t| std::array::from_fn(|i| (t as f32 * 0.1 + i as f32 / 3.0).sin() * 0.987_654_3 + f32::EPSILON))
            .collect();
        save(dir.path(), task, &seg, rs, &Ok(actions.clone())).unwrap();
        assert!(path(dir.path(), task, &seg).ends_with(format!("executed/{}/demo_3.json", task.name)));
        let back = load(dir.path(), task, &seg, rs).unwrap().unwrap().unwrap();
        assert!(back.iter().flatten().zip(actions.iter().flatten()).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert_eq!(load(dir.path(), task, &segment(25), rs).unwrap().map(|a| a.unwrap().len()), Some(25), "a prefix");
        assert_eq!(load(dir.path(), task, &segment(41), rs).unwrap(), None, "too short");
        assert_eq!(load(dir.path(), task, &seg, RolloutSeed { seed: 12, ..rs }).unwrap(), None, "another seed");
        // A demo that did not re-derive is stored as such and read back as not replayable.
        let miss = Mismatch { step: 7, diff: 3e-3 };
        save(dir.path(), task, &seg, rs, &Err(miss)).unwrap();
        assert_eq!(load(dir.path(), task, &seg, rs).unwrap(), Some(Err(miss)));
        assert_eq!(load(dir.path(), task, &segment(5), rs).unwrap(), None, "parted after a shorter segment: redo");
    }
}
