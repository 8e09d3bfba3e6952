//! The overview of every run and the paper's figures as tables and PNGs: Fig. 1 (§I, relative
//! degradation of the success rate LT vs FULL per task and for head and tail), Fig. 2 (§III-B,
//! demos per task, FULL vs LT) and Fig. 4 (§V-A, APA vs LT per task with 95% intervals). The
//! paper's values sit beside ours: Fig. 1 derived from Table 3, Fig. 2 = Table 1, Fig. 4 only the
//! mean over tasks (its per-task bars are not in the .tex).
use super::paper;
use super::{pooled, rate_ci, Runs, Section};
use crate::eval::compare::compare;
use crate::eval::grouped::{Grouped, Series};
use crate::eval::summary::EvalSummary;
use data::analysis::groups::Group;
use data::analysis::stats::{difference_95, log_normal_95, risk_ratio, wilson_95, PhaseCounts};

/// (label, group) rows: head, tail, all.
pub const GROUPS: [(&str, Option<Group>); 3] =
    [("head", Some(Group::Head)), ("tail", Some(Group::Tail)), ("all", None)];

fn paper_range(g: Option<Group>) -> std::ops::Range<usize> {
    match g {
        Some(Group::Head) => paper::HEAD,
        Some(Group::Tail) => paper::TAIL,
        _ => 0..10,
    }
}

/// Every run: episodes, head / tail / all success with Wilson 95% intervals, the paper's value.
pub fn overview(runs: &Runs) -> Section {
    let mut o = String::new();
    if runs.0.is_empty() {
        o += "**Missing:** no evaluation was given: no number of ours is shown.\n\n";
    }
    o += "| run | eval | episodes ran / planned | head % (95% CI) | tail % (95% CI) | all % (95% CI) | paper all % | paper source |\n|---|---|---|---|---|---|---|---|\n";
    // Every training seed's evaluation gets its row: `lt`, then `lt` (training 2 of 3), ….
    let each = || {
        runs.0.iter().flat_map(|r| {
            r.seeds.iter().enumerate().map(move |(i, (p, s))| {
                let label = match r.seeds.len() {
                    1 => format!("`{}`", r.name),
                    n => format!("`{}` (training {} of {n})", r.name, i + 1),
                };
                (r, label, p, s)
            })
        })
    };
    for (r, label, path, s) in each() {
        let cells: Vec<String> = GROUPS.iter().map(|(_, g)| rate_ci(&pooled(s, *g))).collect();
        let (p, src) = paper::overall_pct(&r.name)
            .map(|(p, s)| (format!("{p:.1}"), s))
            .unwrap_or(("-".into(), "not in the paper"));
        o += &format!(
            "| {label} | `{}` | {} / {} | {} | {} | {} | {p} | {src} |\n",
            path.display(),
            s.ran,
            s.planned,
            cells[0],
            cells[1],
            cells[2]
        );
    }
    o += "\nProtocol of each evaluation (from its `eval_config.json`):\n\n";
    for (_, label, _, s) in each() {
        let m = &s.manifest;
        o += &format!(
            "- {label}: seeds {:?} × {} episodes per task, {}; step limit {}; render {} px{}; {}{}\n",
            s.seeds,
            s.episodes_per_seed,
            s.init_states,
            m.step_limit,
            m.render_size,
            if m.lean_render {
                " (lean)"
            } else if m.fast_render {
                " (fast)"
            } else {
                ""
            },
            m.execution().map(|e| e.describe()).unwrap_or_else(|| "single-step".into()),
            m.checkpoint.as_ref().map(|c| format!("; checkpoint `{c}`")).unwrap_or_default()
        );
        if s.failed + s.missing > 0 {
            o += &format!(
                "  - **{} of {} planned episodes did not run**; the figures leave them out\n",
                s.failed + s.missing,
                s.planned
            );
        }
    }
    if let Some(first) = runs.0.first() {
        for r in &runs.0[1..] {
            let d = crate::eval::compare::protocol_differences(&r.summary, &first.summary);
            if !d.is_empty() {
                o += &format!(
                    "\n**WARNING:** `{}` and `{}` ran under different protocols: {}\n",
                    r.name,
                    first.name,
                    d.join("; ")
                );
            }
        }
    }
    o += "\nGroup columns pool the episodes of their tasks (the mean over tasks when every task ran the same number), with Wilson 95% intervals.\n";
    Section { name: "summary", title: "Overview: every evaluation given", body: o, chart: None }
}

/// 1 − ratio of success rates with a Katz 95% interval (on corrected counts when one is 0).
pub fn degradation(lt: &PhaseCounts, full: &PhaseCounts) -> Option<(f64, (f64, f64))> {
    let (pl, pf) = (lt.success_rate()?, full.success_rate()?);
    if pf <= 0.0 {
        return None;
    }
    let d = 1.0 - pl / pf;
    let (rr, var) = risk_ratio(lt.n_succ, lt.total(), full.n_succ, full.total())?;
    let (lo, hi) = log_normal_95(rr.rr, var);
    // A zero-corrected interval is centred on the corrected ratio: widen it to hold the estimate.
    Some((d, ((1.0 - hi).min(d), (1.0 - lo).max(d))))
}

pub fn fig1(runs: &Runs) -> Section {
    let mut o = runs.missing(&["full", "lt"]).unwrap_or_default();
    o += "| task | group | ours % (95% CI) | paper % (from Table 3) |\n|---|---|---|---|\n";
    let ci = |x: Option<(f64, (f64, f64))>| {
        x.map(|(d, (lo, hi))| format!("{:.1} ({:.1} to {:.1})", 100.0 * d, 100.0 * lo, 100.0 * hi))
            .unwrap_or_else(|| "-".into())
    };
    let mut cats = Vec::new();
    let (mut ours, mut ours_ci, mut theirs) = (Vec::new(), Vec::new(), Vec::new());
    let pair = runs.get("lt").zip(runs.get("full"));
    let rows = pair.map(|(l, f)| compare(&l.summary, &f.summary, "lt", "full").rows).unwrap_or_default();
    let mut push = |label: String, group: &str, d: Option<(f64, (f64, f64))>, p: Option<f64>, o: &mut String| {
        *o += &format!(
            "| {label} | {group} | {} | {} |\n",
            ci(d),
            p.map(|v| format!("{v:.1}")).unwrap_or_else(|| "-".into())
        );
        cats.push(label);
        ours.push(d.map(|x| 100.0 * x.0));
        ours_ci.push(d.map(|(_, (lo, hi))| (100.0 * lo, 100.0 * hi)));
        theirs.push(p);
    };
    if pair.is_none() {
        for i in 0..10 {
            let g = if paper::HEAD.contains(&i) { "head" } else { "tail" };
            push(format!("T{}", i + 1), g, None, paper::degradation_pct(i), &mut o);
        }
    }
    for r in &rows {
        let index = r.label.strip_prefix('T').and_then(|i| i.parse::<usize>().ok());
        push(
            r.label.clone(),
            r.group.as_str(),
            degradation(&r.exposed.counts, &r.reference.counts),
            index.and_then(|i| paper::degradation_pct(i - 1)),
            &mut o,
        );
    }
    for (label, g) in GROUPS {
        let d = pair.and_then(|(l, f)| degradation(&pooled(&l.summary, g), &pooled(&f.summary, g)));
        push(format!("**{label}**"), "", d, Some(paper::group_degradation_pct(paper_range(g))), &mut o);
    }
    o += "\nRelative degradation = (succ_FULL − succ_LT) / succ_FULL. The paper's Fig. 1 is an image; its values here are computed from Table 3's success rates (group rows: from the group means). Ours: 95% intervals by Katz's log method on the success counts (zero-corrected ones widened to hold the estimate); group rows pool the group's episodes.\n";
    let cats: Vec<String> = cats.into_iter().map(|c| c.replace("**", "")).collect();
    let mut chart = Grouped {
        title: "Fig. 1: relative degradation of the success rate, LT vs FULL",
        y_label: "degradation (%)",
        categories: cats,
        series: vec![
            Series { name: "ours".into(), values: ours, intervals: ours_ci },
            Series { name: "paper (Table 3)".into(), values: theirs, intervals: vec![] },
        ],
        y_range: (0.0, 1.0),
        decimals: 0,
    };
    chart.fit_range();
    if chart.cut_below(-100.0) {
        o += "\nIn the chart, bars and intervals below −100 % are cut at the axis (their values are printed at the zero line).\n";
    }
    Section { name: "fig1_degradation", title: "Fig. 1: relative degradation, LT vs FULL", body: o, chart: Some(chart) }
}

pub fn fig2(runs: &Runs) -> Section {
    let mut o = runs.missing(&["full", "lt"]).unwrap_or_default();
    let sides: Vec<(&str, Option<&EvalSummary>)> =
        ["full", "lt"].iter().map(|n| (*n, runs.get(n).map(|r| &r.summary))).collect();
    o += "| task | FULL ours | FULL paper | LT ours | LT paper |\n|---|---|---|---|---|\n";
    let mut series: Vec<Series> = Vec::new();
    let labels: Vec<String> = data::tasks::CORE_TASKS.iter().map(|c| format!("T{}", c.index)).collect();
    for (n, s) in &sides {
        if s.is_some() {
            series.push(Series {
                name: format!("{} (ours)", n.to_uppercase()),
                values: vec![None; 10],
                intervals: vec![],
            });
        }
    }
    for (i, c) in data::tasks::CORE_TASKS.iter().enumerate() {
        let mut cells = vec![labels[i].clone()];
        let mut k = 0;
        for ((_, s), theirs) in sides.iter().zip([c.full, c.lt]) {
            let ours = s.and_then(|s| s.tasks.iter().find(|t| t.index == Some(c.index))).and_then(|t| t.train_demos);
            cells.push(match (s, ours) {
                (None, _) => "missing".into(),
                (Some(_), None) => "-".into(),
                (Some(_), Some(d)) => d.to_string(),
            });
            cells.push(theirs.to_string());
            if s.is_some() {
                series[k].values[i] = ours.map(|d| d as f64);
                k += 1;
            }
        }
        o += &format!("| {} |\n", cells.join(" | "));
    }
    o += "\nOurs: the training demos of each task in the run's `dataset_spec.json`, as its `eval.json` records them (`train_demos`; APA's augmented demos not counted). Paper: Table 1.\n";
    let chart = (!series.is_empty()).then(|| {
        let mut g = Grouped {
            title: "Fig. 2: training demos per task",
            y_label: "demos",
            categories: labels,
            series,
            y_range: (0.0, 1.0),
            decimals: 0,
        };
        g.fit_range();
        g
    });
    Section { name: "fig2_demos", title: "Fig. 2: demos per task, FULL vs LT", body: o, chart }
}

/// One row of Fig. 4: label, LT and APA counts, the paper's LT and APA %, and a note.
type Fig4Row = (String, Option<PhaseCounts>, Option<PhaseCounts>, Option<f64>, Option<f64>, String);

/// Fig. 4's rows: every task of the evaluations (LT and APA counts), then the head / tail / all
/// groups pooled, with the paper's means where the .tex gives them.
fn fig4_rows(lt: Option<&EvalSummary>, apa: Option<&EvalSummary>) -> Vec<Fig4Row> {
    let counts = |s: Option<&EvalSummary>, id: &str| {
        s.and_then(|s| s.tasks.iter().find(|t| t.clean_id() == id).map(|t| t.counts))
    };
    let ids: Vec<(String, String)> = lt
        .or(apa)
        .map(|s| s.tasks.iter().map(|t| (t.clean_id().to_string(), t.label.clone())).collect())
        .unwrap_or_default();
    let mut rows: Vec<Fig4Row> = ids
        .iter()
        .map(|(id, label)| {
            (
                label.clone(),
                counts(lt, id.as_str()),
                counts(apa, id.as_str()),
                None,
                None,
                "not in the .tex".to_string(),
            )
        })
        .collect();
    for (label, g) in GROUPS {
        let (pl, pa, note) = match g {
            None => (Some(paper::FIG4_LT_PCT), Some(paper::FIG4_APA_PCT), String::new()),
            Some(_) => (None, None, "better (§V-A text, no number)".to_string()),
        };
        rows.push((format!("**{label}**"), lt.map(|s| pooled(s, g)), apa.map(|s| pooled(s, g)), pl, pa, note));
    }
    rows
}

pub fn fig4(runs: &Runs) -> Section {
    let mut o = runs.missing(&["lt", "apa"]).unwrap_or_default();
    let (lt, apa) = (runs.get("lt").map(|r| &r.summary), runs.get("apa").map(|r| &r.summary));
    o += "| task | LT ours % (95% CI) | APA ours % (95% CI) | APA − LT, pp (95% CI) | paper LT % | paper APA % |\n|---|---|---|---|---|---|\n";
    let mut cats: Vec<String> = Vec::new();
    let mut series: Vec<Series> = ["LT (ours)", "APA (ours)", "LT (paper, mean only)", "APA (paper, mean only)"]
        .iter()
        .map(|n| Series { name: n.to_string(), values: vec![], intervals: vec![] })
        .collect();
    let rows = fig4_rows(lt, apa);
    let bar = |c: &Option<PhaseCounts>| -> (Option<f64>, Option<(f64, f64)>) {
        match c.as_ref().and_then(|c| c.success_rate().map(|p| (p, wilson_95(c.n_succ, c.total())))) {
            Some((p, (lo, hi))) => (Some(100.0 * p), Some((100.0 * lo, 100.0 * hi))),
            None => (None, None),
        }
    };
    for (label, l, a, pl, pa, note) in &rows {
        let diff = match (l, a) {
            (Some(l), Some(a)) => difference_95(a.n_succ, a.total(), l.n_succ, l.total())
                .map(|(d, (lo, hi))| format!("{:+.1} ({:+.1} to {:+.1})", 100.0 * d, 100.0 * lo, 100.0 * hi))
                .unwrap_or_else(|| "-".into()),
            _ => "-".into(),
        };
        let side = |c: &Option<PhaseCounts>, given: bool| {
            if given {
                c.as_ref().map(rate_ci).unwrap_or_else(|| "-".into())
            } else {
                "missing".into()
            }
        };
        let p = |x: &Option<f64>| x.map(|v| format!("{v:.1}")).unwrap_or_else(|| note.clone());
        o += &format!(
            "| {label} | {} | {} | {diff} | {} | {} |\n",
            side(l, lt.is_some()),
            side(a, apa.is_some()),
            p(pl),
            p(pa)
        );
        cats.push(label.replace("**", ""));
        for (k, c) in [l, a].into_iter().enumerate() {
            let (v, ci) = bar(c);
            series[k].values.push(v);
            series[k].intervals.push(ci);
        }
        series[2].values.push(*pl);
        series[3].values.push(*pa);
    }
    o += "\nOurs: success with Wilson 95% intervals; APA − LT with Newcombe's hybrid-score interval; group rows pool the group's episodes. The paper's Fig. 4 is an image: the .tex gives only the mean over the ten tasks (26.5 % → 36.1 %) and that head and tail both improve.\n";
    let mut chart = Grouped {
        title: "Fig. 4: APA vs LT, success per task",
        y_label: "success (%)",
        categories: cats,
        series,
        y_range: (0.0, 1.0),
        decimals: 0,
    };
    chart.fit_range();
    Section { name: "fig4_apa", title: "Fig. 4: APA vs the LT baseline", body: o, chart: Some(chart) }
}
