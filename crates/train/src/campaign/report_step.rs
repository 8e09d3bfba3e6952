//! The report step of a campaign's expansion ([`super::expand`]): `vla report` of every
//! reported condition's evaluations, each condition's seeds under its one name (which `vla
//! report` reads as training seeds), the extras (evaluations kept elsewhere) first or where
//! `runs` names them, then each perturbed layout under `NAME@LAYOUT`; the timings log; needing
//! every evaluation and comparison it reads.
use super::expand::{eval_of, run_of, s, Builder, Check, RunPaths, Step, StepKind};
use super::spec::{Condition, Spec};

pub(super) fn report_step(spec: &Spec, bases: &[RunPaths], b: &Builder) -> Option<Step> {
    let r = spec.report.as_ref()?;
    let ei = r.evaluation.as_ref().and_then(|n| spec.evaluation.iter().position(|e| &e.name == n)).unwrap_or(0);
    let mut args = vec!["report".to_string()];
    let mut needs = Vec::new();
    let extra_name = |x: &String| x.split('=').next().unwrap_or_default().to_string();
    let listed = |x: &String| r.runs.as_ref().is_some_and(|v| v.contains(&extra_name(x)));
    for x in r.extra.iter().filter(|x| !listed(x)) {
        args.extend(["--run".into(), x.clone()]);
    }
    // A condition's seeds under its one name: `vla report` reads a name given again as
    // another training seed of that condition (seed 0's first). An extra named in `runs`
    // goes where it is named.
    let order: Vec<&Condition> = match &r.runs {
        Some(v) => v.iter().filter_map(|n| spec.condition.iter().find(|c| &c.name == n)).collect(),
        None => spec.condition.iter().collect(),
    };
    let mut clean: Vec<Result<&Condition, &String>> = order.iter().map(|c| Ok(*c)).collect();
    if let Some(v) = &r.runs {
        clean = v
            .iter()
            .filter_map(|n| match spec.condition.iter().find(|c| &c.name == n) {
                Some(c) => Some(Ok(c)),
                None => r.extra.iter().find(|x| &extra_name(x) == n).map(Err),
            })
            .collect();
    }
    // The clean evaluation under each condition's name, then every listed layout under
    // `NAME@LAYOUT`.
    let layouts = r.layouts.iter().filter_map(|l| spec.evaluation.iter().position(|e| &e.name == l));
    for (i, tag) in std::iter::once((ei, None)).chain(layouts.map(|i| (i, Some(&spec.evaluation[i].name)))) {
        let pass: Vec<Result<&Condition, &String>> =
            if tag.is_none() { clean.clone() } else { order.iter().map(|c| Ok(*c)).collect() };
        for c in pass {
            let c = match c {
                Ok(c) => c,
                Err(x) => {
                    args.extend(["--run".into(), x.clone()]);
                    continue;
                }
            };
            let p = &bases[spec.condition.iter().position(|x| x.name == c.name).expect("listed")];
            let name = match tag {
                Some(t) => format!("{}@{t}", c.name),
                None => c.name.clone(),
            };
            for &seed in spec.seeds_of(c) {
                let run = run_of(c, &p.out, seed);
                let (dir, step) = eval_of(&run, i, &spec.evaluation[i]);
                args.extend(["--run".into(), format!("{name}={}", dir.display())]);
                needs.push(step);
            }
        }
    }
    needs.extend(b.steps.iter().filter(|s| s.kind == StepKind::Compare).map(|s| s.name.clone()));
    args.extend(["--timings".into(), s(&spec.campaign.state.join("timings.jsonl"))]);
    args.extend(["--out".into(), s(&r.out)]);
    if let Some(f) = &r.fill {
        args.extend(["--fill".into(), s(f)]);
    }
    Some(Step {
        name: "report".into(),
        kind: StepKind::Report,
        args,
        resume_if: None,
        needs,
        cpus: 1,
        minutes: Some(0.1),
        check: Check::Always,
    })
}

/// `vla campaign records --out OUT --run NAME=EVAL_DIR ... --compare DIR ... --timings LOG`
/// after the report, when `[report] records = true`: each reported run under its run name
/// (`lt_s1`; a layout's evaluation as `lt_s1@swap`), every comparison's directory.
pub(super) fn records_step(spec: &Spec, bases: &[RunPaths], b: &Builder) -> Option<Step> {
    let r = spec.report.as_ref().filter(|r| r.records)?;
    let ei = r.evaluation.as_ref().and_then(|n| spec.evaluation.iter().position(|e| &e.name == n)).unwrap_or(0);
    let layouts = r.layouts.iter().filter_map(|l| spec.evaluation.iter().position(|e| &e.name == l));
    let mut args = vec!["campaign".to_string(), "records".into(), "--out".into(), s(&r.out)];
    for i in std::iter::once(ei).chain(layouts) {
        for (c, p) in spec.condition.iter().zip(bases) {
            if r.runs.as_ref().is_some_and(|v| !v.contains(&c.name)) {
                continue;
            }
            for &seed in spec.seeds_of(c) {
                let run = run_of(c, &p.out, seed);
                let (dir, _) = eval_of(&run, i, &spec.evaluation[i]);
                let name = if i == ei { run.name.clone() } else { format!("{}@{}", run.name, spec.evaluation[i].name) };
                args.extend(["--run".into(), format!("{name}={}", dir.display())]);
            }
        }
    }
    for st in b.steps.iter().filter(|s| s.kind == StepKind::Compare) {
        if let Check::File { path } = &st.check {
            args.extend(["--compare".into(), s(path.parent().unwrap_or(path))]);
        }
    }
    args.extend(["--timings".into(), s(&spec.campaign.state.join("timings.jsonl"))]);
    Some(Step {
        name: "records".into(),
        kind: StepKind::Records,
        args,
        resume_if: None,
        needs: vec!["report".into()],
        cpus: 1,
        minutes: Some(0.1),
        check: Check::Always,
    })
}
