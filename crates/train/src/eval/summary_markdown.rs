//! The evaluation report as markdown (`eval.md`, and what `vla eval` prints): the per-task table
//! with Wilson intervals, seed mean ± std, phase counts and both p_exec columns (Eq. 4 and Table 3's
//! n_exec / N), the group rows, the episode accounting, timing and the approach-margin
//! sensitivity; plus the number formats the other reports share.
use super::sensitivity;
use super::summary::EvalSummary;

/// `0.567` → `56.7`; `None` → `-`.
pub fn pct(x: Option<f64>) -> String {
    x.map(|v| format!("{:.1}", 100.0 * v)).unwrap_or_else(|| "-".into())
}

/// A probability with 3 decimals, as the paper's Table 3.
pub fn prob(x: Option<f64>) -> String {
    x.map(|v| format!("{v:.3}")).unwrap_or_else(|| "-".into())
}

fn pm(m: Option<f64>, s: Option<f64>) -> String {
    match (m, s) {
        (Some(m), Some(s)) => format!("{:.1} ± {:.1}", 100.0 * m, 100.0 * s),
        (Some(m), None) => format!("{:.1}", 100.0 * m),
        _ => "-".into(),
    }
}

fn short(s: &str, n: usize) -> String {
    if s.chars().count() <= n {
        s.to_string()
    } else {
        format!("{}…", s.chars().take(n - 1).collect::<String>())
    }
}

/// Which rows are perturbed variants, and of what (empty when none is).
fn perturbed_note(s: &EvalSummary) -> String {
    let mut suites: Vec<&str> = Vec::new();
    for t in s.tasks.iter().filter(|t| t.base.is_some()) {
        let suite = t.task.split_once('/').map_or(t.task.as_str(), |p| p.0);
        if !suites.contains(&suite) {
            suites.push(suite);
        }
    }
    if suites.is_empty() {
        return String::new();
    }
    format!(
        "Perturbed tasks ({}): each from its own official init states, labelled, grouped and given the step limit and \
         training demos of the task it varies; `vla compare` matches it with that task's clean row.\n",
        suites.join(", ")
    )
}

impl EvalSummary {
    /// The report as a markdown table (also what `vla eval` prints).
    pub fn to_markdown(&self) -> String {
        let m = &self.manifest;
        let mut o = String::new();
        o += &format!(
            "policy `{}`{}{}{}; {} seeds x {} episodes per task; step limit {}; render {} px{}; {} settle steps\n\n",
            m.policy,
            m.checkpoint.as_ref().map(|c| format!(" ({c})")).unwrap_or_default(),
            m.instructions.as_ref().map(|i| format!(", {i} instructions")).unwrap_or_default(),
            m.action_execution.as_ref().map(|e| format!(", {}", e.describe())).unwrap_or_default(),
            self.seeds.len(),
            self.episodes_per_seed,
            m.step_limit,
            m.render_size,
            if m.lean_render {
                " (lean render)"
            } else if m.fast_render {
                " (fast render)"
            } else {
                ""
            },
            m.settle_steps
        );
        o += &self.task_table();
        o += &format!(
            "\nepisodes: {} planned, {} ran, {} failed to run, {} missing. Head/tail from {}.\n",
            self.planned, self.ran, self.failed, self.missing, self.grouping
        );
        o += &perturbed_note(self);
        let warn: Vec<String> = self
            .tasks
            .iter()
            .filter(|t| t.success_without_approach > 0)
            .map(|t| format!("{} ({})", t.label, t.success_without_approach))
            .collect();
        if !warn.is_empty() {
            o += &format!(
                "WARNING: successes without a detected approach (the approach rule missed them): {}\n",
                warn.join(", ")
            );
        }
        let f = |x: Option<f64>, unit: &str| x.map(|v| format!("{v:.1} {unit}")).unwrap_or_else(|| "-".into());
        o += &format!(
            "timing: policy {} per step ({} per query), environment {} per step and worker, {} in total this run\n",
            f(self.timing.policy_ms_per_step, "ms"),
            f(self.timing.policy_ms_per_query, "ms"),
            f(self.timing.env_ms_per_step, "ms"),
            f(self.timing.steps_per_s, "steps/s")
        );
        o += &sensitivity::to_markdown(&self.approach_sensitivity, &m.approach_rule.to_string());
        o
    }

    /// The per-task rows (counts, Eq. 3-4 probabilities, intervals) and a mean row per group.
    fn task_table(&self) -> String {
        let mut o = String::new();
        o += "| # | task | group | demos | n | success % | 95% CI | seeds mean ± std | n_appr | n_exec | n_succ | p_appr | p_exec (Eq. 4) | n_exec/N (Table 3) | steps | errors |\n";
        o += "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
        for t in &self.tasks {
            let ci = t.ci95.map(|[a, b]| format!("{:.1}–{:.1}", 100.0 * a, 100.0 * b)).unwrap_or_else(|| "-".into());
            o += &format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                t.label,
                short(&t.instruction, 56),
                t.group.as_str(),
                t.train_demos.map(|d| d.to_string()).unwrap_or_else(|| "-".into()),
                t.ran,
                pct(t.success_rate),
                ci,
                pm(t.seed_mean, t.seed_std),
                t.counts.n_appr,
                t.counts.n_exec,
                t.counts.n_succ,
                prob(t.p_appr),
                prob(t.p_exec),
                prob(t.p_exec_share),
                t.mean_steps.map(|s| format!("{s:.0}")).unwrap_or_else(|| "-".into()),
                t.failed + t.missing
            );
        }
        for g in &self.groups {
            if g.tasks == 0 {
                continue;
            }
            o += &format!(
                "| **{}** | mean of {} tasks | | | | {} | | {} | | | | {} | {} | {} | | |\n",
                g.group,
                g.tasks,
                pct(g.success_rate),
                pm(g.success_rate, g.seed_std),
                prob(g.p_appr),
                prob(g.p_exec),
                prob(g.p_exec_share)
            );
        }
        o
    }
}
