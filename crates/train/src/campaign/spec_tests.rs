//! The campaign file parsed and checked: defaults, refusals, a reference to an evaluation file.
use super::*;

const BASE: &str = r#"
[campaign]
state = "runs/c"
seeds = [0, 1]
[[datagen]]
name = "full"
tasks = "core"
counts = "full"
out = "data/full"
[[condition]]
name = "lt"
config = "configs/lt.toml"
data = "full"
[[evaluation]]
name = "core"
tasks = "core"
episodes = 50
max_steps = 350
"#;

fn parse(extra: &str) -> std::result::Result<Spec, String> {
    let s: Spec = toml::from_str(&format!("{BASE}{extra}")).map_err(|e| e.to_string())?;
    s.check()?;
    Ok(s)
}

#[test]
fn a_small_campaign_parses_with_defaults() {
    let s = parse("").unwrap();
    assert_eq!(s.campaign.seeds, [0, 1]);
    assert_eq!(s.evaluation[0].shards, 1);
    assert_eq!(s.evaluation[0].seeds, "0");
    assert!(s.select.is_none());
}

#[test]
fn unknown_keys_and_bad_references_are_refused() {
    let e = parse("[select]\nlast = 6\nepisodes = 4\nworkers = 2\n").unwrap_err();
    assert!(e.contains("unknown field `workers`"), "{e}");
    let e = parse("[[compare]]\nexposed = \"apa\"\nreference = \"lt\"\n").unwrap_err();
    assert!(e.contains("\"apa\" names no condition"), "{e}");
    let e = parse("[[condition]]\nname = \"lt\"\nconfig = \"x.toml\"\ndata = \"full\"\n").unwrap_err();
    assert!(e.contains("given twice"), "{e}");
    let e = parse("[[condition]]\nname = \"b\"\nconfig = \"x.toml\"\ndata = \"lt\"\n").unwrap_err();
    assert!(e.contains("names no datagen"), "{e}");
    let e = parse("[[condition]]\nname = \"a b\"\nconfig = \"x.toml\"\ndata = \"full\"\n").unwrap_err();
    assert!(e.contains("letters, digits"), "{e}");
    let e = parse("[report]\nout = \"r\"\nevaluation = \"swap\"\n").unwrap_err();
    assert!(e.contains("names no evaluation"), "{e}");
    let e = parse("[report]\nout = \"r\"\nlayouts = [\"swop\"]\n").unwrap_err();
    assert!(e.contains("report.layouts") && e.contains("names no evaluation"), "{e}");
}

#[test]
fn a_reference_may_be_an_evaluation_file() {
    let s = parse("[[compare]]\nexposed = \"lt\"\nreference = \"models/core-full/eval.json\"\n").unwrap();
    assert_eq!(s.compare.len(), 1);
}

#[test]
fn report_runs_may_place_an_extra_and_a_label_is_a_name() {
    assert!(parse("[report]\nout = \"r\"\nextra = [\"ref=x.json\"]\nruns = [\"ref\", \"lt\"]\n").is_ok());
    let e = parse("[report]\nout = \"r\"\nruns = [\"ref\"]\n").unwrap_err();
    assert!(e.contains("\"ref\" names no condition"), "{e}");
    let e = parse("[[compare]]\nexposed = \"lt\"\nreference = \"x.json\"\nlabel = \"a b\"\n").unwrap_err();
    assert!(e.contains("compare.label"), "{e}");
}
