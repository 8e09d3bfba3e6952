//! The three APA configs of Table 4 (paper §V-C) parse, and differ exactly where the ablation says:
//! formatting and augmentation on (apa.toml), formatting only (apa_format_only.toml), augmentation
//! only (apa_aug_only.toml, same [apa] settings and output as apa.toml so it reuses that cache).
use std::path::{Path, PathBuf};
use train::config::{ApaCut, Config};

fn load(name: &str, root: &Path) -> Config {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs").join(name);
    // The pretraining checkpoint the configs fine-tune from need not exist for this test.
    let sets = [format!("data.root={}", root.display()), format!("train.init_from={}", root.display())];
    Config::load(&path, &sets).unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn table4_configs_differ_only_in_the_ablated_component() {
    let root = tempfile::tempdir().unwrap();
    let full = load("apa.toml", root.path());
    let fmt = load("apa_format_only.toml", root.path());
    let aug = load("apa_aug_only.toml", root.path());
    assert_eq!((full.data.augmented.is_some(), full.data.format_instructions), (true, true));
    assert_eq!((fmt.data.augmented.is_some(), fmt.data.format_instructions), (false, true));
    assert_eq!((aug.data.augmented.is_some(), aug.data.format_instructions), (true, false));
    assert_eq!(full.data.augmented, aug.data.augmented);
    assert_eq!(full.apa, aug.apa);
    assert_eq!((full.data.tasks.as_str(), full.data.counts.as_str()), ("core", "lt"));
    assert_eq!(full.apa.n_aug, 6);
    assert_eq!(full.apa.cut, ApaCut::GripperAction);
    // Everything but the ablated keys and the run directory is the same experiment.
    let strip = |c: &Config| {
        let mut c = c.clone();
        c.data.augmented = None;
        c.data.format_instructions = false;
        c.train.out = PathBuf::new();
        c
    };
    assert_eq!(strip(&full), strip(&fmt));
    assert_eq!(strip(&full), strip(&aug));
    assert_ne!(full.train.out, fmt.train.out);
    assert_ne!(full.train.out, aug.train.out);
}

#[test]
fn bad_apa_values_are_refused_by_name() {
    let root = tempfile::tempdir().unwrap();
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/apa.toml");
    for (set, field) in [
        ("apa.n_aug=0", "apa.n_aug"),
        ("apa.disturbance_m=0", "disturbance_m"),
        ("apa.path_deviation_m=-1", "path_deviation_m"),
        ("apa.image_size=4", "apa.image_size"),
        ("apa.disturbance=\"maybe\"", "maybe"),
    ] {
        let sets = [
            format!("data.root={}", root.path().display()),
            format!("train.init_from={}", root.path().display()),
            set.to_string(),
        ];
        let e = Config::load(&path, &sets).unwrap_err().to_string();
        assert!(e.contains(field), "{set}: {e}");
    }
}
