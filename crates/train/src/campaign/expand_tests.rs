//! The expansion of a headline-like campaign: the steps in `headline.sh`'s order and with its
//! command lines, the seeds' runs, sharded evaluations and the refusals.
use super::*;
use crate::campaign::spec::Spec;

const HEADLINE: &str = r#"
[campaign]
state = "runs/headline"
seeds = [0, 1]
[[datagen]]
name = "full"
tasks = "core"
counts = "full"
out = "data/full"
args = ["--workers", "2", "--seed", "11"]
[[augment]]
name = "apa"
config = "configs/apa.toml"
data = "full"
[[condition]]
name = "lt"
config = "configs/lt.toml"
data = "full"
minutes = 45
[[condition]]
name = "apa"
config = "configs/apa.toml"
data = "full"
augment = "apa"
[[condition]]
name = "full"
config = "configs/full.toml"
data = "full"
seeds = [0]
[select]
last = 6
episodes = 4
args = ["--workers", "2"]
[[evaluation]]
name = "core"
tasks = "core"
episodes = 50
max_steps = 350
args = ["--workers", "2"]
[[evaluation]]
name = "swap"
tasks = "core@swap"
episodes = 10
max_steps = 350
[[compare]]
exposed = "apa"
reference = "lt"
[[compare]]
exposed = "lt"
reference = "full"
[report]
out = "docs/results"
runs = ["full", "lt", "apa"]
"#;

/// Every config trains on data/full; apa.toml's grafts go to data/apa; train.out = runs/<stem>.
fn resolve(cfg: &Path, set: &[String]) -> Result<RunPaths> {
    let stem = cfg.file_stem().unwrap().to_str().unwrap().to_string();
    let mut p = RunPaths {
        root: "data/full".into(),
        augmented: (stem == "apa").then(|| "data/apa".into()),
        out: format!("runs/{stem}").into(),
    };
    for s in set {
        if let Some(r) = s.strip_prefix("data.root=") {
            p.root = r.into();
        }
    }
    Ok(p)
}

fn plan(text: &str, shards: Option<usize>) -> Result<Plan> {
    let spec: Spec = toml::from_str(text).unwrap();
    spec.check().unwrap();
    expand(&spec, shards, &mut resolve)
}

fn names(p: &Plan) -> Vec<&str> {
    p.steps.iter().map(|s| s.name.as_str()).collect()
}

#[test]
fn the_headline_campaign_runs_in_the_scripts_order() {
    let p = plan(HEADLINE, None).unwrap();
    let n = names(&p);
    let seed0 = [
        "datagen:full",
        "train:lt",
        "select:lt",
        "eval:lt",
        "eval:lt@swap",
        "augment:apa",
        "train:apa",
        "select:apa",
        "eval:apa",
        "eval:apa@swap",
        "compare:apa",
        "train:full",
        "select:full",
        "eval:full",
        "eval:full@swap",
        "compare:lt",
    ];
    assert_eq!(n[..seed0.len()], seed0);
    assert_eq!(n[seed0.len()..n.len() - 1].iter().filter(|s| s.starts_with("train:")).count(), 2, "{n:?}");
    assert!(!n.contains(&"train:full_s1"), "full trains seed 0 only");
    assert_eq!(*n.last().unwrap(), "report");
    // Every step comes after what it needs.
    for (i, s) in p.steps.iter().enumerate() {
        for need in &s.needs {
            assert!(n[..i].contains(&need.as_str()), "{} needs {need}, which is not before it", s.name);
        }
    }
    let st = |name: &str| p.step(name).unwrap();
    assert_eq!(
        st("datagen:full").args.join(" "),
        "datagen --tasks core --counts full --out data/full --workers 2 --seed 11"
    );
    assert_eq!(st("datagen:full").cpus, 2);
    assert_eq!(st("train:lt").args.join(" "), "train --config configs/lt.toml");
    assert_eq!(st("train:lt").resume_if.as_deref(), Some(Path::new("runs/lt/last")));
    assert_eq!(st("train:lt").minutes, Some(45.0));
    assert_eq!(
        st("train:apa_s1").args.join(" "),
        "train --config configs/apa.toml --set train.seed=1 --set train.out=runs/apa_s1"
    );
    assert_eq!(st("train:apa_s1").needs, ["datagen:full", "augment:apa"]);
    assert_eq!(st("select:lt").args.join(" "), "select --run runs/lt --last 6 --episodes 4 --workers 2");
    assert_eq!(
        st("eval:lt").args.join(" "),
        "eval --checkpoint runs/lt/best --out runs/lt/eval --tasks core --episodes 50 --seeds 0 --max-steps 350 --workers 2"
    );
    assert!(st("eval:lt@swap").args.join(" ").contains("--out runs/lt/eval-swap --tasks core@swap --episodes 10"));
    assert_eq!(
        st("compare:apa_s1").args.join(" "),
        "compare --exposed runs/apa_s1/eval --reference runs/lt_s1/eval --out runs/headline/compare_apa_vs_lt_s1"
    );
    assert_eq!(
        st("report").args.join(" "),
        "report --run full=runs/full/eval --run lt=runs/lt/eval --run lt=runs/lt_s1/eval --run apa=runs/apa/eval \
         --run apa=runs/apa_s1/eval --timings runs/headline/timings.jsonl --out docs/results"
    );
}

#[test]
fn a_sharded_evaluation_is_its_shards_then_their_merge() {
    let p = plan(HEADLINE, Some(2)).unwrap();
    let n = names(&p);
    let i = n.iter().position(|s| *s == "eval:lt").unwrap();
    assert_eq!(n[i - 2..=i], ["eval:lt#1/2", "eval:lt#2/2", "eval:lt"]);
    let shard = p.step("eval:lt#2/2").unwrap();
    assert_eq!(shard.kind, StepKind::EvalShard);
    assert!(shard.args.join(" ").contains("--out runs/lt/eval-shard2of2 --tasks core"));
    assert!(shard.args.ends_with(&["--shard".to_string(), "2/2".to_string()]));
    let merge = p.step("eval:lt").unwrap();
    assert_eq!(merge.kind, StepKind::Merge);
    assert_eq!(merge.needs, ["eval:lt#1/2", "eval:lt#2/2"]);
    assert!(merge.args.join(" ").ends_with("--merge runs/lt/eval-shard1of2,runs/lt/eval-shard2of2"));
    assert!(merge.args.join(" ").contains("--out runs/lt/eval --tasks core"));
    assert_eq!(p.step("compare:apa").unwrap().needs, ["eval:apa", "eval:lt"]);
}

#[test]
fn a_condition_on_other_data_than_its_datagen_is_refused() {
    let text = HEADLINE
        .replace("config = \"configs/full.toml\"\n", "config = \"configs/full.toml\"\nset = [\"data.root=data/lt\"]\n");
    let e = plan(&text, None).unwrap_err().to_string();
    assert!(e.contains("condition \"full\"") && e.contains("data.root = data/lt"), "{e}");
    let text = HEADLINE.replace("augment = \"apa\"\n", "");
    let e = plan(&text, None).unwrap_err().to_string();
    assert!(e.contains("names no augment that makes them"), "{e}");
}

#[test]
fn train_resumes_once_the_run_has_a_checkpoint() {
    let d = tempfile::tempdir().unwrap();
    let mut s = plan(HEADLINE, None).unwrap().step("train:lt").unwrap().clone();
    s.resume_if = Some(d.path().join("last"));
    assert_eq!(s.args_now().last().unwrap(), "configs/lt.toml");
    std::fs::write(d.path().join("last"), "ckpt-00000010").unwrap();
    assert_eq!(s.args_now().last().unwrap(), "--resume");
}

#[test]
fn the_report_names_each_perturbed_evaluation_by_its_layout() {
    let text =
        HEADLINE.replace("runs = [\"full\", \"lt\", \"apa\"]\n", "runs = [\"full\", \"lt\"]\nlayouts = [\"swap\"]\n");
    let p = plan(&text, None).unwrap();
    let report = p.step("report").unwrap();
    assert_eq!(
        report.args.join(" "),
        "report --run full=runs/full/eval --run lt=runs/lt/eval --run lt=runs/lt_s1/eval \
         --run full@swap=runs/full/eval-swap --run lt@swap=runs/lt/eval-swap --run lt@swap=runs/lt_s1/eval-swap \
         --timings runs/headline/timings.jsonl --out docs/results"
    );
    assert!(report.needs.iter().any(|n| n == "eval:lt_s1@swap"), "{:?}", report.needs);
    let spec: Spec = toml::from_str(&text.replace("layouts = [\"swap\"]", "layouts = [\"core\"]")).unwrap();
    let e = spec.check().unwrap_err();
    assert!(e.contains("report.layouts") && e.contains("clean tasks"), "{e}");
}

/// The repository's campaign files, expanded with the real configs (read the way `vla campaign`
/// reads them: the file, its `--set` overrides, the config's serde types).
mod files {
    use super::*;
    use crate::campaign::complete::{status, Status};
    use crate::campaign::restore::check_records;
    use crate::campaign::Grow;

    fn repo() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    fn resolve_real(cfg: &Path, set: &[String]) -> Result<RunPaths> {
        let mut doc: toml::Table = toml::from_str(&std::fs::read_to_string(repo().join(cfg)).unwrap()).unwrap();
        for o in set {
            crate::config::apply_override(&mut doc, o).unwrap();
        }
        let c: crate::config::Config = doc.try_into().unwrap();
        Ok(RunPaths { root: c.data.root, augmented: c.data.augmented, out: c.train.out })
    }

    pub(super) fn load(file: &str, sets: &[&str]) -> std::result::Result<Plan, String> {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let spec = Spec::load(&repo().join("configs/campaign").join(file), &sets).map_err(|e| e.to_string())?;
        expand(&spec, None, &mut resolve_real).map_err(|e| e.to_string())
    }

    fn args(p: &Plan, step: &str) -> String {
        p.step(step).unwrap_or_else(|| panic!("no step {step}")).args.join(" ")
    }

    fn restored(p: &Plan) -> Vec<&str> {
        p.steps.iter().filter(|s| matches!(status(&s.check), Status::Restored(_))).map(|s| s.name.as_str()).collect()
    }

    const LT_STEPS: [&str; 9] = [
        "datagen:lt",
        "train:lt",
        "select:lt",
        "eval:lt",
        "augment:apa",
        "train:apa",
        "select:apa",
        "eval:apa",
        "compare:apa",
    ];

    #[test]
    fn ltdata_is_the_scripts_lt_count_run_against_the_shipped_full() {
        let p = load("ltdata.toml", &[]).unwrap();
        // The comparison with the shipped FULL needs LT's evaluation alone: it comes right after it.
        let want = [&LT_STEPS[..4], &["compare:lt"], &LT_STEPS[4..], &["report", "records"]].concat();
        assert_eq!(names(&p), want);
        assert_eq!(
            args(&p, "datagen:lt"),
            "datagen --tasks core --counts lt --out data/libero_core_lt_dart --workers 2 --fast-render --seed 11 --dart 0.25"
        );
        assert_eq!(
            args(&p, "train:lt"),
            "train --config configs/lt.toml --set data.root=data/libero_core_lt_dart --set train.out=runs/ltdata/lt"
        );
        assert_eq!(
            args(&p, "augment:apa"),
            "augment --config configs/apa.toml --set data.root=data/libero_core_lt_dart --set data.augmented=data/apa_core_ltdata_dart"
        );
        assert_eq!(
            args(&p, "train:apa"),
            "train --config configs/apa.toml --set data.root=data/libero_core_lt_dart \
             --set data.augmented=data/apa_core_ltdata_dart --set train.out=runs/ltdata/apa"
        );
        assert_eq!(args(&p, "select:apa"), "select --run runs/ltdata/apa --last 6 --episodes 4 --workers 2");
        assert_eq!(
            args(&p, "compare:lt"),
            "compare --exposed runs/ltdata/lt/eval --reference models/core-full/eval.json \
             --out runs/headline-ltdata/compare_lt_vs_full"
        );
        assert_eq!(
            args(&p, "report"),
            "report --run full=models/core-full/eval.json --run lt=runs/ltdata/lt/eval --run apa=runs/ltdata/apa/eval \
             --timings runs/headline-ltdata/timings.jsonl --out docs/results/ltdata"
        );
        assert!(p.grows.is_empty() && p.restores.is_empty());
    }

    #[test]
    fn ltdata_full_adds_full_after_apa_is_compared_growing_the_lt_files() {
        let p = load("ltdata_full.toml", &[]).unwrap();
        let tail = [
            "datagen:full",
            "train:full",
            "select:full",
            "eval:full",
            "compare:lt",
            "compare:full_ref",
            "report",
            "records",
        ];
        assert_eq!(names(&p), [&LT_STEPS[..], &tail[..]].concat());
        assert_eq!(
            p.grows,
            [Grow {
                step: "datagen:full".into(),
                from: "data/libero_core_lt_dart".into(),
                out: "data/libero_core_full_dart".into()
            }]
        );
        assert!(args(&p, "datagen:full")
            .starts_with("datagen --tasks core --counts full --out data/libero_core_full_dart "));
        assert_eq!(args(&p, "train:full"), "train --config configs/full.toml --set train.out=runs/ltdata/full");
        assert_eq!(p.step("train:full").unwrap().needs, ["datagen:full"]);
        assert_eq!(
            args(&p, "compare:lt"),
            "compare --exposed runs/ltdata/lt/eval --reference runs/ltdata/full/eval --out runs/headline-ltdata/compare_lt_vs_full"
        );
        assert_eq!(
            args(&p, "compare:full_ref"),
            "compare --exposed runs/ltdata/full/eval --reference models/core-full/eval.json \
             --out runs/headline-ltdata/compare_full_vs_ref"
        );
        assert!(args(&p, "report").starts_with(
            "report --run full=runs/ltdata/full/eval --run full_ref=models/core-full/eval.json --run lt=runs/ltdata/lt/eval \
             --run apa=runs/ltdata/apa/eval --timings"
        ));
        assert_eq!(
            args(&p, "records"),
            "campaign records --out docs/results/ltdata --run lt=runs/ltdata/lt/eval --run apa=runs/ltdata/apa/eval \
             --run full=runs/ltdata/full/eval --compare runs/headline-ltdata/compare_apa_vs_lt \
             --compare runs/headline-ltdata/compare_lt_vs_full --compare runs/headline-ltdata/compare_full_vs_ref \
             --timings runs/headline-ltdata/timings.jsonl"
        );
        assert_eq!(p.step("records").unwrap().needs, ["report"]);
    }

    const REC: &str = "condition.lt.from_records=docs/results/ltdata";
    const REC_APA: &str = "condition.apa.from_records=docs/results/ltdata";
    const REC_FULL: &str = "condition.full.from_records=docs/results/ltdata";

    #[test]
    fn restored_runs_and_the_inputs_only_they_need_count_as_done() {
        let p = load("ltdata_full.toml", &[REC, REC_APA]).unwrap();
        assert_eq!(restored(&p), LT_STEPS[..8]);
        assert_eq!(
            p.step("eval:lt").unwrap().check,
            Check::Restored { from: "docs/results/ltdata".into() },
            "restored from the records directory"
        );
        let r = &p.restores;
        assert_eq!(r.len(), 2);
        assert_eq!(
            (r[0].record.as_path(), r[0].eval_dir.as_path()),
            (Path::new("docs/results/ltdata/lt/eval.json"), Path::new("runs/ltdata/lt/eval"))
        );
        // The committed records are there; a missing one is named with its path.
        check_records(&p, &|f: &Path| repo().join(f).is_file()).unwrap();
        let e = check_records(&p, &|f: &Path| !f.ends_with("apa/eval.json")).unwrap_err().to_string();
        assert!(e.contains("condition \"apa\"") && e.contains("no record docs/results/ltdata/apa/eval.json"), "{e}");
        // With FULL restored too, only the comparisons and the report are left.
        let p = load("ltdata_full.toml", &[REC, REC_APA, REC_FULL]).unwrap();
        let left: Vec<&str> = names(&p).into_iter().filter(|n| !restored(&p).contains(n)).collect();
        assert_eq!(left, ["compare:apa", "compare:lt", "compare:full_ref", "report", "records"]);
        // Another training seed's runs need the datagens and the grafts: those run, seed 0's do not.
        let p = load("ltdata_full.toml", &[REC, REC_APA, REC_FULL, "campaign.seeds=[0, 1]"]).unwrap();
        let done = restored(&p);
        for n in ["datagen:lt", "datagen:full", "augment:apa", "train:lt_s1", "eval:full_s1"] {
            assert!(!done.contains(&n), "{n} is restored: {done:?}");
        }
        for n in ["train:lt", "select:apa", "eval:full"] {
            assert!(done.contains(&n), "{n} is not restored: {done:?}");
        }
    }

    #[test]
    fn a_restored_run_restores_every_evaluation_and_nothing_that_needs_its_checkpoint() {
        let text = HEADLINE.replace(
            "name = \"lt\"\nconfig = \"configs/lt.toml\"\n",
            "name = \"lt\"\nconfig = \"configs/lt.toml\"\nfrom_records = \"rec\"\n",
        );
        let p = plan(&text, Some(2)).unwrap();
        let recs: Vec<String> =
            p.restores.iter().map(|r| format!("{} {}", r.record.display(), r.eval_dir.display())).collect();
        assert_eq!(recs, ["rec/lt/eval.json runs/lt/eval", "rec/lt@swap/eval.json runs/lt/eval-swap"]);
        let done = restored(&p);
        assert!(
            done.contains(&"eval:lt#1/2") && done.contains(&"eval:lt@swap") && !done.contains(&"train:lt_s1"),
            "{done:?}"
        );
        let spec: Spec = toml::from_str(&text.replace("seeds = [0, 1]", "seeds = [1]")).unwrap();
        assert!(spec.check().unwrap_err().contains("restores the seed-0 run"));
        let e = load("pretrain.toml", &["condition.pretrain.from_records=x"]).unwrap_err();
        assert!(e.contains("not the checkpoint its [[export]] needs"), "{e}");
        let e = load("ltdata.toml", &["condition.lt.from_record=x"]).unwrap_err();
        assert!(e.contains("ltdata.toml") && e.contains("unknown field `from_record`"), "{e}");
    }
}

#[test]
fn the_headline_file_is_the_scripts_default_run() {
    let p = files::load("headline.toml", &["campaign.seeds=[0, 1]", "evaluation.core.episodes=30"]).unwrap();
    assert_eq!(names(&p)[..2], ["datagen:full", "train:lt"]);
    assert!(p.step("train:full_s1").is_some());
    assert!(p.step("eval:lt").unwrap().args.join(" ").contains("--episodes 30 --seeds 0"));
}
