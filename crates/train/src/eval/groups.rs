//! Head and tail tasks of an evaluated checkpoint: where its training demo counts come from. The
//! grouping itself (top 30%, Core tasks by the LIBERO-Core-LT counts, paper §III-B) is
//! `data::analysis::groups`.
//!
//! The counts are what the evaluated policy trained on: the run's `dataset_spec.json` (next to
//! its checkpoints) when present, else the counts of the checkpoint's `run_config.toml`
//! (`data.tasks` / `data.counts`), else, with a warning, the LIBERO-Core-LT counts. Scripted
//! experts and the zero policy did not train and take the LIBERO-Core-LT counts
//! (`Grouping::libero_core_lt`).
use crate::config::Config;
use data::analysis::groups::Grouping;
use data::construct::DatasetSpec;
use std::path::Path;

/// The grouping of a checkpoint: its own training counts, Core tasks regrouped by LIBERO-Core-LT.
pub fn for_checkpoint(ckpt: &Path, run: &Config) -> Grouping {
    own_counts(ckpt, run).with_core_lt_groups()
}

/// The grouping by the run's own training counts.
fn own_counts(ckpt: &Path, run: &Config) -> Grouping {
    if let Some(run_dir) = ckpt.parent() {
        let p = run_dir.join("dataset_spec.json");
        if p.is_file() {
            match DatasetSpec::load(&p) {
                Ok(spec) => return Grouping::from_spec(&spec, p.display().to_string()),
                Err(e) => tracing::warn!("{}: {e}; taking the counts from the run config", p.display()),
            }
        }
    }
    Grouping::from_task_set(&run.data.tasks, &run.data.counts).unwrap_or_else(|| {
        tracing::warn!("the checkpoint's training counts are unknown (no dataset_spec.json, data.counts = {:?}); head/tail follow the LIBERO-Core-LT counts", run.data.counts);
        Grouping::libero_core_lt()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use data::analysis::groups::Group;

    /// The grouping of a checkpoint with no run directory, trained on `tasks` x `counts`.
    fn grouping_of(tasks: &str, counts: &str) -> Grouping {
        let mut c = Config::default();
        c.data.tasks = tasks.into();
        c.data.counts = counts.into();
        for_checkpoint(Path::new("/nonexistent/ckpt-1"), &c)
    }

    #[test]
    fn core_runs_are_grouped_by_the_lt_counts_whatever_they_trained_on() {
        // FULL counts would make T2, T5, T7 (47 demos each) the head; the report keeps T1-T3.
        let g = grouping_of("core", "full");
        for core in &data::tasks::CORE_TASKS {
            let want = if core.index <= 3 { Group::Head } else { Group::Tail };
            assert_eq!(g.group(&core.task.id()), want, "task {}", core.index);
            assert_eq!(g.count(&core.task.id()), Some(core.full));
        }
        assert!(g.source.contains("LIBERO-Core-LT"), "{}", g.source);
    }

    #[test]
    fn counts_from_a_run_config() {
        let g = grouping_of("core:4,5,6", "3,9,1");
        let t = |i: usize| data::tasks::CORE_TASKS[i - 1].task.id();
        // Core tasks: grouped by the LT counts (all three are tail), counts from the config.
        assert_eq!(g.group(&t(5)), Group::Tail);
        assert_eq!(g.group(&t(4)), Group::Tail);
        assert_eq!(g.count(&t(5)), Some(9));
        assert_eq!(g.count(&t(6)), Some(1));
        assert_eq!(g.group(&t(1)), Group::Other);
    }

    #[test]
    fn unknown_counts_fall_back_to_the_lt_counts() {
        assert_eq!(grouping_of("core", "all").tasks, Grouping::libero_core_lt().tasks);
    }
}
