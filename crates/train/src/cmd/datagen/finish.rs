//! The end of a `vla datagen` run: every task whose demos are all finished is merged into its
//! LIBERO file, the tallies are printed and written to `datagen-last-run.json` (where `vla eval`
//! reads the render mode back), and the run fails naming the tasks it gave up.
use super::jobs::TaskTally;
use super::{part_dir, task_file, Args};
use anyhow::{bail, Result};
use data::format::{merge_parts, PartDir};
use data::tasks::Task;

/// Merges the parts of every task that has all `counts` demos: a task without a file yet, or one
/// being grown (its file unpacked into parts, replaced atomically by the merge).
pub(super) fn merge_finished(a: &Args, tasks: &[&'static Task], counts: &[usize], tallies: &[TaskTally]) -> Result<()> {
    for ((task, &n), t) in tasks.iter().zip(counts).zip(tallies) {
        let file = task_file(&a.out, task);
        if (file.exists() && !part_dir(&a.out, task).exists()) || t.gave_up_at_demo.is_some() {
            continue;
        }
        let parts = PartDir::create(part_dir(&a.out, task))?;
        let finished = parts.finished()?;
        anyhow::ensure!(finished.len() >= n, "{}: {} of {n} demos finished", task.id(), finished.len());
        let header = parts.open(finished[0])?.header().clone();
        let summary = merge_parts(parts.dir(), &header, &file)?;
        std::fs::remove_dir_all(parts.dir()).ok();
        tracing::info!("{}: {} demos, {} frames", file.display(), summary.demos, summary.frames);
    }
    let _ = std::fs::remove_dir(a.out.join(".parts"));
    Ok(())
}

/// Prints the tally table and the rate, and records the run in `datagen-last-run.json`.
pub(super) fn report(a: &Args, tallies: &[TaskTally], made: usize, secs: f64) -> Result<()> {
    println!("{:<75} {:>5} {:>8} {:>7} {:>7} {:>8}", "task", "demos", "attempts", "failed", "refused", "frames");
    for t in tallies {
        println!(
            "{:<75} {:>5} {:>8} {:>7} {:>7} {:>8}",
            t.task, t.demos, t.attempts, t.failed_rollouts, t.refused_official_layouts, t.frames
        );
    }
    println!(
        "{made} new demos in {secs:.0} s ({:.1} demos/hour) with {} workers",
        made as f64 * 3600.0 / secs.max(1e-9),
        a.workers
    );
    crate::rundir::write_json(
        &a.out.join("datagen-last-run.json"),
        &serde_json::json!({
            "tasks": tallies, "new_demos": made, "seconds": secs, "workers": a.workers, "seed": a.seed,
            "image_size": a.image_size, "fast_render": a.fast_render || a.lean_render, "lean_render": a.lean_render,
            "wrist": !a.no_wrist, "dart_sigma": a.dart,
            "sim_loop": a.sim.sim_loop.name(), "layout_margin_m": a.layout_margin,
        }),
    )
}

/// Fails naming every task that was given up (its finished demos are kept as parts).
pub(super) fn refuse_given_up(a: &Args, tasks: &[&'static Task], tallies: &[TaskTally]) -> Result<()> {
    let given_up: Vec<String> = tasks
        .iter()
        .zip(tallies)
        .filter_map(|(task, t)| {
            t.gave_up_at_demo.map(|slot| {
                format!(
                    "{} (demo {slot}; its finished demos are kept in {})",
                    task.id(),
                    part_dir(&a.out, task).display()
                )
            })
        })
        .collect();
    if !given_up.is_empty() {
        bail!(
            "no successful expert rollout in {} attempts, so these tasks were given up (every other task is merged): {}. \
             Rerun with a larger --max-attempts to continue them, or delete a task's part directory to record it anew with other settings (e.g. a lower --dart)",
            a.max_attempts,
            given_up.join("; ")
        );
    }
    Ok(())
}
