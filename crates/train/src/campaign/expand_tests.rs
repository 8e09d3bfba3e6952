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
