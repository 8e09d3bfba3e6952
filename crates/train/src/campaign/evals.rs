//! The evaluation and comparison steps of a campaign's expansion ([`super::expand`]): an
//! evaluation as one `vla eval` step, or as `--shard i/N` steps and the `--merge` that joins
//! them into the unsharded evaluation; a comparison per training seed both conditions have.
use super::expand::{eval_of, run_of, s, workers, Builder, Check, Run, RunPaths, Step, StepKind};
use super::spec::{Evaluation, Spec};
use super::Result;
use std::path::{Path, PathBuf};

/// Evaluation `i` of a run: one step, or `shards` shard steps and their merge.
pub(super) fn eval_steps(
    b: &mut Builder,
    run: &Run,
    i: usize,
    e: &Evaluation,
    shards: usize,
    ckpt: &Path,
    ckpt_step: &str,
) -> Result<()> {
    let (dir, name) = eval_of(run, i, e);
    let mut base = vec!["eval".into(), "--checkpoint".into(), s(ckpt)];
    let mut protocol = Vec::new();
    if let Some(t) = &e.tasks {
        protocol.extend(["--tasks".into(), t.clone()]);
    }
    protocol.extend(["--episodes".into(), e.episodes.to_string(), "--seeds".into(), e.seeds.clone()]);
    if let Some(m) = e.max_steps {
        protocol.extend(["--max-steps".into(), m.to_string()]);
    }
    protocol.extend(e.args.iter().cloned());
    let cpus = e.cpus.or(workers(&e.args)).unwrap_or(1);
    if shards == 1 {
        base.extend(["--out".into(), s(&dir)]);
        base.extend(protocol);
        return b.push(Step {
            name,
            kind: StepKind::Eval,
            args: base,
            resume_if: None,
            needs: vec![ckpt_step.into()],
            cpus,
            minutes: e.minutes,
            check: Check::File { path: dir.join("eval.json") },
        });
    }
    let mut dirs = Vec::new();
    for k in 1..=shards {
        let d = PathBuf::from(format!("{}-shard{k}of{shards}", dir.display()));
        let mut args = base.clone();
        args.extend(["--out".into(), s(&d)]);
        args.extend(protocol.iter().cloned());
        args.extend(["--shard".into(), format!("{k}/{shards}")]);
        b.push(Step {
            name: format!("{name}#{k}/{shards}"),
            kind: StepKind::EvalShard,
            args,
            resume_if: None,
            needs: vec![ckpt_step.into()],
            cpus,
            minutes: e.minutes.map(|m| m / shards as f64),
            check: Check::File { path: d.join("eval.json") },
        })?;
        dirs.push(d);
    }
    let mut args = base;
    args.extend(["--out".into(), s(&dir)]);
    args.extend(protocol);
    let list: Vec<String> = dirs.iter().map(|d| s(d)).collect();
    args.extend(["--merge".into(), list.join(",")]);
    b.push(Step {
        needs: (1..=shards).map(|k| format!("{name}#{k}/{shards}")).collect(),
        name,
        kind: StepKind::Merge,
        args,
        resume_if: None,
        cpus: 1,
        minutes: Some(0.1),
        check: Check::File { path: dir.join("eval.json") },
    })
}

/// Every comparison's steps (one per seed of the exposed condition), not yet placed.
pub(super) fn compare_steps(spec: &Spec, bases: &[RunPaths]) -> Result<Vec<Step>> {
    let mut out = Vec::new();
    let cond = |n: &str| spec.condition.iter().position(|c| c.name == n);
    for c in &spec.compare {
        let ei = c.evaluation.as_ref().and_then(|n| spec.evaluation.iter().position(|e| &e.name == n)).unwrap_or(0);
        let e = &spec.evaluation[ei];
        let xi = cond(&c.exposed).expect("checked");
        let x = &spec.condition[xi];
        for &seed in spec.seeds_of(x) {
            let xr = run_of(x, &bases[xi].out, seed);
            let (xdir, xstep) = eval_of(&xr, ei, e);
            let (rdir, rstep, rlabel) = match cond(&c.reference) {
                Some(ri) => {
                    let r = &spec.condition[ri];
                    // Compared on the seeds both conditions train.
                    if !spec.seeds_of(r).contains(&seed) {
                        continue;
                    }
                    let (d, st) = eval_of(&run_of(r, &bases[ri].out, seed), ei, e);
                    (d, Some(st), r.name.clone())
                }
                None => (PathBuf::from(&c.reference), None, "ref".to_string()),
            };
            let sx = if seed == 0 { String::new() } else { format!("_s{seed}") };
            let (ex, edir) =
                if ei == 0 { (String::new(), String::new()) } else { (format!("@{}", e.name), format!("-{}", e.name)) };
            let name = c.name.clone().unwrap_or_else(|| c.exposed.clone());
            let rlabel = c.label.clone().unwrap_or(rlabel);
            let out_dir = spec.campaign.state.join(format!("compare_{}_vs_{rlabel}{sx}{edir}", c.exposed));
            let mut args = vec!["compare".into(), "--exposed".into(), s(&xdir), "--reference".into(), s(&rdir)];
            args.extend(["--out".into(), s(&out_dir)]);
            let mut needs = vec![xstep];
            needs.extend(rstep);
            out.push(Step {
                name: format!("compare:{name}{sx}{ex}"),
                kind: StepKind::Compare,
                args,
                resume_if: None,
                needs,
                cpus: 1,
                minutes: Some(0.1),
                check: Check::File { path: out_dir.join("compare.md") },
            });
        }
    }
    Ok(out)
}
