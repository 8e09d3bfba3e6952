//! Every experiment config of the paper's tables (Table 1/3 FULL and LT, Table 2 re-sampling,
//! Table 4/5 APA) is one recipe: each differs from `configs/lt.toml` only in the keys its
//! experiment is about, so a difference in the results is the experiment's and not the recipe's.
//! The recipe is the reference policy's (`configs/reference.toml`): the same model, optimiser and
//! data files, and the same number of epochs for every run (paper §V-A: 36 epochs for all).
mod common;
use common::PAPER_CONFIGS;
use std::path::{Path, PathBuf};
use train::config::{Config, StreamKind};

fn load(name: &str, root: &Path) -> Config {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs").join(name);
    Config::load(&path, &[format!("data.root={}", root.display())]).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// The config with the keys an experiment may change reset to `lt.toml`'s.
fn recipe(c: &Config, lt: &Config) -> Config {
    let mut c = c.clone();
    c.data.counts = lt.data.counts.clone();
    c.data.stream = lt.data.stream;
    c.data.q = lt.data.q;
    c.data.augmented = None;
    c.data.format_instructions = false;
    c.train.out = lt.train.out.clone();
    c.apa = lt.apa.clone();
    c
}

#[test]
fn paper_configs_share_the_lt_recipe_and_differ_only_in_their_experiment() {
    let root = tempfile::tempdir().unwrap();
    let lt = load("lt.toml", root.path());
    assert_eq!((lt.data.counts.as_str(), lt.data.stream), ("lt", StreamKind::Natural));
    assert_eq!(lt.train.init_from, None, "the recipe trains from scratch: no pretraining checkpoint needed");
    assert_eq!((lt.train.epochs, lt.train.steps), (Some(10), None), "every run trains the same number of epochs");
    assert_eq!(lt.data.val_demos, 0, "the tail keeps exactly the Table 1 counts");
    let reference = load("reference.toml", root.path());
    assert_eq!(lt.model, reference.model);
    assert_eq!(lt.optim, reference.optim);
    assert_eq!(lt.data.augment_shift_px, reference.data.augment_shift_px);
    assert_eq!(lt.train.batch_size, reference.train.batch_size);

    let mut outs = vec![lt.train.out.clone()];
    for name in PAPER_CONFIGS.into_iter().filter(|n| *n != "lt.toml") {
        let c = load(name, root.path());
        assert_eq!(recipe(&c, &lt), lt, "{name} differs from lt.toml outside its experiment's keys");
        outs.push(c.train.out.clone());
        match name {
            "full.toml" => assert_eq!(c.data.counts, "full"),
            n if n.starts_with("resample") => {
                assert_eq!((c.data.counts.as_str(), c.data.stream), ("lt", StreamKind::Resample));
                // Table 2's three re-sampling exponents, one per config, named in the file name.
                let q = match n {
                    "resample_q025.toml" => 0.25,
                    "resample_q050.toml" => 0.5,
                    "resample_q075.toml" => 0.75,
                    other => panic!("{other}: a re-sampling config the paper does not have"),
                };
                assert_eq!(c.data.q, q, "{name}");
            }
            _ => assert_eq!(c.data.counts, "lt"),
        }
    }
    outs.sort();
    outs.dedup();
    assert_eq!(outs.len(), 8, "every experiment writes its own run directory");
}
