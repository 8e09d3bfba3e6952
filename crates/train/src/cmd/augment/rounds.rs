//! The attempt rounds of `vla augment` (Step 2 at scale): each round every unfinished tail task
//! asks for as many untried candidates as it still needs; the jobs are grouped by grafted scene
//! (a worker reuses its scene across a group), the largest groups first, and served by one
//! thread per simulator worker. Each attempt's part file (when kept) and JSON record are written
//! as it finishes; the records join `records` at the end of the round, so the next round's
//! choices depend on the seed only, not on which worker finished first.
use super::job::{HeadScene, Pair, Record, Worker};
use super::plan::{self, Plan, Settings};
use super::{parts_dir, record_path};
use anyhow::{Context, Result};
use data::format::PartDir;
use data::json_io::write_json_atomic;
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::Path;
use std::sync::Mutex;

/// (tail index, candidate index).
type Job = (usize, usize);
/// The jobs of one grafted scene: (head task id, tail index) and its jobs.
type Group = ((String, usize), Vec<Job>);

/// What every worker thread reads.
pub(super) struct Rounds<'a> {
    pub plan: &'a Plan,
    pub heads: &'a HashMap<String, HeadScene>,
    pub pairs: &'a HashMap<(String, usize), Pair>,
    pub out: &'a Path,
    pub settings: &'a Settings,
}

fn kept_of(r: &BTreeMap<usize, Record>) -> usize {
    r.values().filter(|x| x.kept()).count()
}

impl Rounds<'_> {
    /// Runs rounds until every tail task not `done` has n_aug kept attempts or has tried its
    /// candidates (`max_tries`, else the whole pool), adding every attempt to `records`.
    pub fn run(&self, workers: &mut [Worker], records: &mut [BTreeMap<usize, Record>], done: &[bool]) -> Result<()> {
        let (plan, settings) = (self.plan, self.settings);
        let limit = if settings.max_tries == 0 { plan.pool.len() } else { settings.max_tries.min(plan.pool.len()) };
        let total = (plan.tails.len() * settings.n_aug) as u64;
        let initial: usize = records.iter().zip(done).map(|(r, &d)| if d { settings.n_aug } else { kept_of(r) }).sum();
        let bar = ProgressBar::new(total).with_position(initial as u64);
        bar.set_style(ProgressStyle::with_template(
            "{bar:40} {pos}/{len} grafts kept {elapsed_precise} eta {eta} {msg}",
        )?);
        let dropped = Mutex::new(records.iter().flat_map(|r| r.values()).filter(|x| !x.kept()).count());
        loop {
            let mut jobs: Vec<Job> = Vec::new();
            for (k, r) in records.iter().enumerate() {
                if done[k] {
                    continue;
                }
                let need = settings.n_aug.saturating_sub(kept_of(r));
                jobs.extend((0..limit).filter(|c| !r.contains_key(c)).take(need).map(|c| (k, c)));
            }
            if jobs.is_empty() {
                break;
            }
            let queue = Mutex::new(self.groups(&jobs));
            let results: Mutex<Vec<(usize, usize, Record)>> = Mutex::new(Vec::new());
            let outcome: Vec<Result<()>> = std::thread::scope(|s| {
                let hs: Vec<_> = workers
                    .iter_mut()
                    .map(|w| {
                        let (queue, results, bar, dropped) = (&queue, &results, &bar, &dropped);
                        s.spawn(move || self.serve(w, queue, results, bar, dropped))
                    })
                    .collect();
                hs.into_iter()
                    .map(|h| h.join().unwrap_or_else(|_| Err(anyhow::anyhow!("worker thread panicked"))))
                    .collect()
            });
            for r in outcome {
                r?;
            }
            for (k, c, rec) in results.into_inner().map_err(|_| anyhow::anyhow!("poisoned"))? {
                records[k].insert(c, rec);
            }
        }
        bar.finish();
        Ok(())
    }

    /// The round's jobs by grafted scene, the largest groups first.
    fn groups(&self, jobs: &[Job]) -> VecDeque<Group> {
        let mut groups: BTreeMap<(String, usize), Vec<Job>> = BTreeMap::new();
        for &(k, c) in jobs {
            let seg = &self.plan.pool[self.plan.orders[k][c]];
            groups.entry((seg.head_task.clone(), k)).or_default().push((k, c));
        }
        let mut groups: Vec<Group> = groups.into_iter().collect();
        groups.sort_by_key(|(_, g)| std::cmp::Reverse(g.len()));
        groups.into_iter().collect()
    }

    /// One worker thread: takes groups off `queue` until it is empty, runs their attempts in
    /// worker `w`, writes each attempt's files and pushes its record to `results`.
    fn serve(
        &self,
        w: &mut Worker,
        queue: &Mutex<VecDeque<Group>>,
        results: &Mutex<Vec<(usize, usize, Record)>>,
        bar: &ProgressBar,
        dropped: &Mutex<usize>,
    ) -> Result<()> {
        let (plan, settings, out) = (self.plan, self.settings, self.out);
        loop {
            let Some((key, group)) = queue.lock().map_err(|_| anyhow::anyhow!("queue poisoned"))?.pop_front() else {
                return Ok(());
            };
            let pair = self.pairs.get(&key).with_context(|| format!("no grafted scene for {key:?}"))?;
            let head = self.heads.get(&key.0).with_context(|| format!("no head scene {}", key.0))?;
            for (k, c) in group {
                let tail = &plan.tails[k];
                let seg = &plan.pool[plan.orders[k][c]];
                let seed = plan::graft_seed(settings.seed, tail.task, c);
                let (rec, kept) = w.graft(pair, head, seg, tail, c, seed, settings.disturbance, settings)?;
                if let Some(kp) = kept {
                    PartDir::create(parts_dir(out, tail.task))?.write(c, &kp.header, &kp.demo)?;
                    bar.inc(1);
                } else {
                    *dropped.lock().map_err(|_| anyhow::anyhow!("poisoned"))? += 1;
                }
                write_json_atomic(&record_path(out, tail.task, c), &rec)?;
                tracing::info!(
                    "{} <- {} {}: {:?} (object moved at {:?}, robot deflected at {:?}; max {:.4} m / {:.4} m; {:.1} s)",
                    tail.task.name,
                    seg.head_task.rsplit('/').next().unwrap_or_default(),
                    seg.demo_name,
                    rec.verdict,
                    rec.touched_at,
                    rec.deflected_at,
                    rec.max_displacement_m,
                    rec.max_path_deviation_m,
                    rec.seconds
                );
                bar.set_message(format!("dropped {}", dropped.lock().map(|d| *d).unwrap_or(0)));
                results.lock().map_err(|_| anyhow::anyhow!("poisoned"))?.push((k, c, rec));
            }
        }
    }
}
