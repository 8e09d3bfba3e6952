//! Unit tests of config reading, overrides and validation.
use super::*;

fn parse(text: &str, overrides: &[&str]) -> Result<Config, ConfigError> {
    let dir = tempfile::tempdir().unwrap();
    let text = text.replace("ROOT", &dir.path().display().to_string());
    let mut ov: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    // Neither length has a default; the tests that are not about it train 1,000 steps.
    if !text.contains("steps")
        && !text.contains("epochs")
        && !ov.iter().any(|o| o.starts_with("train.steps") || o.starts_with("train.epochs"))
    {
        ov.push("train.steps=1000".into());
    }
    Config::from_toml_str(&text, Path::new("test.toml"), &ov)
}

#[test]
fn epochs_alone_set_the_length_and_neither_is_an_error() {
    let c = parse("[data]\nroot = \"ROOT\"\n[train]\nepochs = 10\n", &[]).unwrap();
    assert_eq!((c.train.epochs, c.train.steps), (Some(10), None));
    let c = parse("[data]\nroot = \"ROOT\"\n[train]\nepochs = 10\n", &["train.steps=7"]).unwrap();
    assert_eq!((c.train.epochs, c.train.steps), (Some(10), Some(7)));
    let dir = tempfile::tempdir().unwrap();
    let text = format!("[data]\nroot = \"{}\"\n", dir.path().display());
    let e = Config::from_toml_str(&text, Path::new("test.toml"), &[]).unwrap_err().to_string();
    assert!(e.contains("train.steps or train.epochs"), "{e}");
}

#[test]
fn defaults_and_overrides() {
    let c = parse(
        "[data]\nroot = \"ROOT\"\n",
        &["train.steps=7", "data.stream=resample", "data.q=0.25", "train.out=runs/x"],
    )
    .unwrap();
    assert_eq!(c.train.steps, Some(7));
    assert_eq!(c.data.stream, StreamKind::Resample);
    assert_eq!(c.data.q, 0.25);
    assert_eq!(c.train.out, PathBuf::from("runs/x"));
    let c = parse("[data]\nroot = \"ROOT\"\ncounts = [5, 4]\n", &[]).unwrap();
    assert_eq!(c.data.counts, "5,4");
    let c = parse("[data]\nroot = \"ROOT\"\n", &["data.counts=3"]).unwrap();
    assert_eq!(c.data.counts, "3");
    // Augmentation is off unless asked for, and recorded in the run config when it is.
    assert_eq!((c.data.augment_shift_px, c.data.augment_color_jitter), (0, 0.0));
    let c = parse("[data]\nroot = \"ROOT\"\naugment_shift_px = 4\naugment_color_jitter = 0.2\n", &[]).unwrap();
    assert_eq!((c.data.augment_shift_px, c.data.augment_color_jitter), (4, 0.2));
    let text = toml::to_string_pretty(&c).unwrap();
    assert!(text.contains("augment_shift_px = 4") && text.contains("augment_color_jitter = 0.2"), "{text}");
}

#[test]
fn every_example_config_parses_and_validates() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let tmp = tempfile::tempdir().unwrap();
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        let text = std::fs::read_to_string(&p).unwrap();
        let mut c: Config = toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        // Paths point at data and runs that exist only after datagen / pretraining.
        c.data.root = tmp.path().to_path_buf();
        if c.train.init_from.is_some() {
            c.train.init_from = Some(tmp.path().to_path_buf());
        }
        c.validate(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        n += 1;
    }
    assert!(n >= 7, "only {n} configs found in {}", dir.display());
}

#[test]
fn unknown_key_is_rejected_with_its_name() {
    let e = parse("[data]\nroot = \"ROOT\"\nsampler = 3\n", &[]).unwrap_err().to_string();
    assert!(e.contains("sampler"), "{e}");
    let e = parse("[data]\nroot = \"ROOT\"\n[trian]\n", &[]).unwrap_err().to_string();
    assert!(e.contains("trian"), "{e}");
}

#[test]
fn bad_values_are_rejected_before_work() {
    let e = parse("[data]\nroot = \"ROOT\"\nq = 1.5\n", &[]).unwrap_err().to_string();
    assert!(e.contains("data.q") && e.contains("1.5"), "{e}");
    let e = parse("[data]\nroot = \"ROOT\"\n[train]\nbatch_size = 0\n", &[]).unwrap_err().to_string();
    assert!(e.contains("batch_size"), "{e}");
    let e = parse("[data]\nroot = \"/no/such/dir\"\n", &[]).unwrap_err().to_string();
    assert!(e.contains("/no/such/dir"), "{e}");
    let e = parse("[data]\nroot = \"ROOT\"\naugment_color_jitter = 1.5\n", &[]).unwrap_err().to_string();
    assert!(e.contains("augment_color_jitter"), "{e}");
    let e = parse("[data]\nroot = \"ROOT\"\n", &["data.augment_shift_px=40"]).unwrap_err().to_string();
    assert!(e.contains("augment_shift_px") && e.contains("40"), "{e}");
    let e = parse("[data]\nroot = \"ROOT\"\ntasks = \"core:1,4\"\ncounts = \"4,2\"\nval_demos = 2\n", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("data.val_demos") && e.contains("keeps 2 demos") && e.contains("at least 3"), "{e}");
    assert!(parse("[data]\nroot = \"ROOT\"\ntasks = \"core:1,4\"\ncounts = \"4,3\"\nval_demos = 2\n", &[]).is_ok());
    let e = parse("[data]\nroot = \"ROOT\"\n", &["train.val_every=0"]).unwrap_err().to_string();
    assert!(e.contains("val_every"), "{e}");
    let e = parse("[data]\nroot = \"ROOT\"\n", &["train.keep_checkpoints=0"]).unwrap_err().to_string();
    assert!(e.contains("keep_checkpoints"), "{e}");
    let e = parse("[data]\nroot = \"ROOT\"\n", &["nodot=1"]).unwrap_err().to_string();
    assert!(e.contains("section.key"), "{e}");
}

#[test]
fn augmented_chunks_reads_its_two_rules_and_needs_augmented_demos() {
    let c = parse("[data]\nroot = \"ROOT\"\n", &[]).unwrap();
    assert_eq!(c.data.augmented_chunks, data::chunk_starts::AugmentedChunks::Pad);
    let e = parse("[data]\nroot = \"ROOT\"\naugmented_chunks = \"inside\"\n", &[]).unwrap_err().to_string();
    assert!(e.contains("data.augmented_chunks") && e.contains("data.augmented is not set"), "{e}");
    let e = parse("[data]\nroot = \"ROOT\"\naugmented_chunks = \"mask\"\n", &[]).unwrap_err().to_string();
    assert!(e.contains("mask"), "{e}");
    let c = parse("[data]\nroot = \"ROOT\"\naugmented = \"ROOT\"\naugmented_chunks = \"inside\"\n", &[]).unwrap();
    assert_eq!(c.data.augmented_chunks, data::chunk_starts::AugmentedChunks::Inside);
}

#[test]
fn the_training_engine_is_train_engine_and_the_old_model_key_is_refused_naming_it() {
    let c = parse("[data]\nroot = \"ROOT\"\n", &[]).unwrap();
    assert_eq!(c.train.engine, model::TrainEngine::Fused);
    let c = parse("[data]\nroot = \"ROOT\"\n[train]\nengine = \"graph\"\n", &[]).unwrap();
    assert_eq!(c.train.engine, model::TrainEngine::Graph);
    assert!(toml::to_string_pretty(&c).unwrap().contains("engine = \"graph\""));
    assert!(parse("[data]\nroot = \"ROOT\"\n[train]\nengine = \"fast\"\n", &[]).is_err());
    for (v, engine) in [("false", "graph"), ("true", "fused")] {
        let e =
            parse(&format!("[data]\nroot = \"ROOT\"\n[model]\nfused_attention = {v}\n"), &[]).unwrap_err().to_string();
        assert!(e.contains("model.fused_attention") && e.contains(&format!("engine = \"{engine}\"")), "{e}");
        let e = parse("[data]\nroot = \"ROOT\"\n", &[&format!("model.fused_attention={v}")]).unwrap_err().to_string();
        assert!(e.contains("train.engine"), "{e}");
    }
    // A checkpoint's saved run config is read without validation (inference never trains):
    // the retired key there is accepted and not written back.
    let saved: Config = toml::from_str("[model]\nfused_attention = false\n").unwrap();
    assert!(!toml::to_string_pretty(&saved).unwrap().contains("fused_attention"));
}
