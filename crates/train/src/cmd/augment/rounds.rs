//! The attempt rounds of `vla augment` (Step 2 at scale): each round every unfinished tail task
//! asks for as many untried candidates as it still needs, and the round's attempts run as jobs of
//! a [`sim::Pool`] whose scene is the pair's grafted scene ([`scenes::graft_scene`]), ordered by
//! grafted scene, the largest groups first, so a worker keeps its scene across a group (the seat
//! caches the scene's joint layout). Each attempt's part file (when kept) and JSON record are
//! written as it finishes; the records join `records` at the end of the round, so the next
//! round's choices depend on the seed only, not on which worker finished first.
use super::job::{self, Attempt, HeadScene, Pair, Record, Source, Sources};
use super::plan::{self, Plan, Settings};
use super::{parts_dir, record_path, scenes};
use anyhow::{Context, Result};
use data::format::PartDir;
use data::json_io::write_json_atomic;
use indicatif::{ProgressBar, ProgressStyle};
use sim::{Env, Finished, Pool, Processes, SceneLayout};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::time::Instant;

/// Tail task `tail` tries its candidate `candidate`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Job {
    tail: usize,
    candidate: usize,
}

/// A worker's seat; its cache holds the open grafted scene's joint layout.
type Seat<'a> = sim::Seat<'a, Processes, SceneLayout>;

/// What every attempt reads.
pub(super) struct Rounds<'a> {
    pub plan: &'a Plan,
    pub heads: &'a HashMap<String, HeadScene>,
    pub pairs: &'a HashMap<(String, usize), Pair>,
    pub sources: &'a Sources,
    pub out: &'a Path,
    pub settings: &'a Settings,
}

fn kept_of(r: &BTreeMap<usize, Record>) -> usize {
    r.values().filter(|x| x.kept()).count()
}

impl Rounds<'_> {
    /// Runs rounds in `pool` until every tail task not `done` has n_aug kept attempts or has tried
    /// its candidates (`max_tries`, else the whole pool), adding every attempt to `records`.
    pub fn run(&self, pool: &Pool<Processes>, records: &mut [BTreeMap<usize, Record>], done: &[bool]) -> Result<()> {
        let n_aug = self.settings.n_aug;
        let total = (self.plan.tails.len() * n_aug) as u64;
        let initial: usize = records.iter().zip(done).map(|(r, &d)| if d { n_aug } else { kept_of(r) }).sum();
        let bar = ProgressBar::new(total).with_position(initial as u64);
        bar.set_style(ProgressStyle::with_template(
            "{bar:40} {pos}/{len} grafts kept {elapsed_precise} eta {eta} {msg}",
        )?);
        let mut dropped = records.iter().flat_map(|r| r.values()).filter(|x| !x.kept()).count();
        loop {
            let jobs = self.round(records, done);
            if jobs.is_empty() {
                break;
            }
            let jobs = jobs.into_iter().map(|j| Ok((self.scene(j)?, j))).collect::<Result<Vec<_>>>()?;
            let ran = pool.run(
                jobs,
                |seat: &mut Seat<'_>, j: Job| self.attempt(seat, j),
                |f: Finished<'_, (Job, Record)>| -> Result<()> {
                    let rec = &f.result.1;
                    if rec.kept() {
                        bar.inc(1);
                    } else {
                        dropped += 1;
                    }
                    log(rec);
                    bar.set_message(format!("dropped {dropped}"));
                    Ok(())
                },
            );
            for (j, rec) in ran? {
                records[j.tail].insert(j.candidate, rec);
            }
        }
        bar.finish();
        Ok(())
    }

    /// The next round's attempts: every tail task not `done` tries its next untried candidates,
    /// as many as it still needs; grouped by grafted scene, the largest groups first.
    fn round(&self, records: &[BTreeMap<usize, Record>], done: &[bool]) -> Vec<Job> {
        let (plan, s) = (self.plan, self.settings);
        let limit = if s.max_tries == 0 { plan.pool.len() } else { s.max_tries.min(plan.pool.len()) };
        let mut groups: BTreeMap<(&str, usize), Vec<Job>> = BTreeMap::new();
        for (k, r) in records.iter().enumerate() {
            if done[k] {
                continue;
            }
            let need = s.n_aug.saturating_sub(kept_of(r));
            for c in (0..limit).filter(|c| !r.contains_key(c)).take(need) {
                let seg = &plan.pool[plan.orders[k][c]];
                groups.entry((seg.head_task.as_str(), k)).or_default().push(Job { tail: k, candidate: c });
            }
        }
        let mut groups: Vec<Vec<Job>> = groups.into_values().collect();
        groups.sort_by_key(|g| std::cmp::Reverse(g.len()));
        groups.into_iter().flatten().collect()
    }

    fn pair(&self, j: Job) -> Result<(&Pair, &plan::Segment)> {
        let seg = &self.plan.pool[self.plan.orders[j.tail][j.candidate]];
        let key = (seg.head_task.clone(), j.tail);
        let pair = self.pairs.get(&key).with_context(|| format!("no grafted scene for {key:?}"))?;
        Ok((pair, seg))
    }

    /// The scene attempt `j` runs in.
    fn scene(&self, j: Job) -> Result<sim::Scene> {
        let (pair, seg) = self.pair(j)?;
        Ok(scenes::graft_scene(pair, seg.wrist, self.settings))
    }

    /// Runs attempt `j` in its seat's grafted scene and writes its part file (when kept), then
    /// its record.
    fn attempt(&self, seat: &mut Seat<'_>, j: Job) -> Result<(Job, Record)> {
        let t0 = Instant::now();
        let (plan, s) = (self.plan, self.settings);
        let (pair, seg) = self.pair(j)?;
        let tail = &plan.tails[j.tail];
        let head = self.heads.get(&seg.head_task).with_context(|| format!("no head scene {}", seg.head_task))?;
        let source = Source::read(self.sources.get(&seg.file)?, seg, pair.head_task, self.out)?;
        let a = Attempt {
            pair,
            head,
            seg,
            tail,
            candidate: j.candidate,
            seed: plan::graft_seed(s.seed, tail.task, j.candidate),
            settings: s,
            source: &source,
        };
        let (id, scene) = (seat.worker_id(), seat.scene().id());
        let (env, layout) = seat.env_and_cache().with_context(|| format!("opening {scene} in worker {id}"))?;
        if layout.is_none() {
            *layout = Some(env.scene_layout()?);
        }
        let layout = layout.as_ref().context("grafted scene layout")?;
        let (mut rec, kept) = job::graft(env, layout, &a)?;
        rec.seconds = t0.elapsed().as_secs_f64(); // with reading the source and opening the scene
        if let Some(kp) = kept {
            PartDir::create(parts_dir(self.out, tail.task))?.write(j.candidate, &kp.header, &kp.demo)?;
        }
        write_json_atomic(&record_path(self.out, tail.task, j.candidate), &rec)?;
        Ok((j, rec))
    }
}

fn log(rec: &Record) {
    let name = |id: &str| id.rsplit('/').next().unwrap_or_default().to_string();
    tracing::info!(
        "{} <- {} {}: {:?} (object moved at {:?}, robot deflected at {:?}; max {:.4} m / {:.4} m; {:.1} s)",
        name(&rec.tail_task),
        name(&rec.head_task),
        rec.head_demo,
        rec.verdict,
        rec.touched_at,
        rec.deflected_at,
        rec.max_displacement_m,
        rec.max_path_deviation_m,
        rec.seconds
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use data::apa::{DropReason, Verdict};
    use data::tasks::CORE_TASKS;

    fn segment(head: usize) -> plan::Segment {
        let task = &CORE_TASKS[head].task;
        plan::Segment {
            head_task: task.id(),
            file: format!("{}_demo.hdf5", task.name).into(),
            demo: 0,
            demo_name: "demo_0".into(),
            end: 30,
            demo_len: 90,
            wrist: true,
        }
    }

    fn record(kept: bool) -> Record {
        let v =
            if kept { Verdict::Keep { len: 30, cut: false } } else { Verdict::Drop(DropReason::NotNear { len: 30 }) };
        Record {
            tail_task: String::new(),
            candidate: 0,
            head_task: String::new(),
            head_file: Default::default(),
            head_demo: String::new(),
            segment_len: 30,
            seed: 0,
            touched_at: None,
            deflected_at: None,
            disturbed_at: None,
            max_displacement_m: 0.0,
            max_path_deviation_m: 0.0,
            placement_tries: 1,
            verdict_drop_rule: v,
            verdict_cut_rule: v,
            verdict: v,
            tail_start: [0.0; 3],
            head_start: [0.0; 3],
            seconds: 0.0,
        }
    }

    /// Heads: Core 2 (`.../pick_up_the_black_bowl_next_to_the_cookie_box...`, the smaller id) and
    /// Core 1; tails: Core 8 and 9; segments 0 and 2 of Core 2, segment 1 of Core 1.
    fn plan() -> Plan {
        let tail = |i: usize| plan::TailTask {
            task: &CORE_TASKS[i].task,
            category: "x".into(),
            instruction: "approach the x".into(),
        };
        Plan {
            heads: vec![&CORE_TASKS[0].task, &CORE_TASKS[1].task],
            tails: vec![tail(7), tail(8)],
            pool: vec![segment(1), segment(0), segment(1)],
            orders: vec![vec![0, 1, 2], vec![2, 0, 1]],
            unsegmented: vec![],
        }
    }

    fn jobs(v: &[(usize, usize)]) -> Vec<Job> {
        v.iter().map(|&(tail, candidate)| Job { tail, candidate }).collect()
    }

    #[test]
    fn augment_rounds_ask_for_what_each_tail_still_needs_grouped_by_grafted_scene() {
        let plan = plan();
        let mut settings = Settings::of(&crate::config::Config::default());
        settings.n_aug = 2;
        let (heads, pairs, sources) = (HashMap::new(), HashMap::new(), Sources::default());
        let out = Path::new("/nowhere");
        let r = Rounds { plan: &plan, heads: &heads, pairs: &pairs, sources: &sources, out, settings: &settings };
        // Round 1: tail 1's two candidates share the Core 2 scene (the largest group, first);
        // then tail 0's single ones, by head task id.
        let mut records = vec![BTreeMap::new(), BTreeMap::new()];
        assert_eq!(r.round(&records, &[false, false]), jobs(&[(1, 0), (1, 1), (0, 0), (0, 1)]));
        assert_eq!(r.round(&records, &[true, false]), jobs(&[(1, 0), (1, 1)]), "a merged tail asks nothing");
        // Round 2: tail 0 kept one and dropped one, so it tries its next candidate; tail 1 is done.
        records[0].insert(0, record(true));
        records[0].insert(1, record(false));
        records[1].insert(0, record(true));
        records[1].insert(1, record(true));
        assert_eq!(r.round(&records, &[false, false]), jobs(&[(0, 2)]));
        // With max_tries 2 tail 0 has tried its candidates: no round is left.
        let two = Settings { max_tries: 2, ..settings.clone() };
        let r = Rounds { settings: &two, ..r };
        assert!(r.round(&records, &[false, false]).is_empty());
    }
}
