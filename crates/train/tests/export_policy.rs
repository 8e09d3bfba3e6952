//! `vla export` end to end on a tiny trained run: the export holds the inference files and no
//! optimizer state, its run config records the render protocol resolved from the training data,
//! it is itself a checkpoint `vla export` (and so `vla eval`) accepts, an existing export is
//! replaced only with `--force`, an evaluation's record (`--eval`) travels along, and weights
//! holding a NaN are refused without touching it. Then the policies shipped in `models/`: they
//! load, match their provenance, and `models/pretrain` initialises every Core config.
mod common;
use common::*;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn export_to(ck: &Path, out: &Path, more: &[&str]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_vla"));
    c.arg("export").arg("--checkpoint").arg(ck).arg("--out").arg(out).args(more);
    c.output().unwrap()
}

#[test]
fn a_trained_run_exports_to_a_self_contained_policy_directory() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset(&root);
    let run = d.path().join("run");
    let o = train(&config(d.path(), &root, &run, "[eval]\nfast_render = true\n"), &[]);
    assert!(o.status.success(), "{}", text(&o));
    let notes = d.path().join("notes.md");
    std::fs::write(&notes, "# A tiny test policy\n\nTrained by the export test.\n").unwrap();
    let out = d.path().join("models").join("tiny");
    let o = export_to(&run, &out, &["--notes", notes.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));

    for f in [
        "model.safetensors",
        "model_config.json",
        "tokenizer.json",
        "action_stats.json",
        "run_config.toml",
        "state.json",
        "dataset_spec.json",
        "provenance.json",
        "README.md",
    ] {
        assert!(out.join(f).is_file(), "{f} missing from the export");
    }
    assert!(!out.join("optimizer.safetensors").exists(), "the optimizer state is not shipped");
    let weights = std::fs::read(out.join("model.safetensors")).unwrap();
    assert_eq!(weights, std::fs::read(run.join("ckpt-00000016/model.safetensors")).unwrap());

    // The render protocol is resolved into the shipped config: fast render from [eval], and the
    // training frames' size (64 px) read from the data, which a user's machine will not have.
    let cfg: toml::Value = toml::from_str(&std::fs::read_to_string(out.join("run_config.toml")).unwrap()).unwrap();
    assert_eq!(cfg["eval"]["fast_render"].as_bool(), Some(true));
    assert_eq!(cfg["eval"]["image_size"].as_integer(), Some(64));
    let prov: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("provenance.json")).unwrap()).unwrap();
    assert_eq!(prov["step"].as_u64(), Some(16));
    assert_eq!(prov["weights_sha256"].as_str().map(str::len), Some(64));
    assert_eq!(prov["training"]["last_step"].as_u64(), Some(16));
    let readme = std::fs::read_to_string(out.join("README.md")).unwrap();
    assert!(readme.starts_with("# A tiny test policy"), "{readme}");
    assert!(readme.contains("| step | 16 |") && readme.contains("sha256"), "{readme}");

    // The export is a checkpoint directory in its own right: it exports again, unchanged.
    let again = d.path().join("models").join("again");
    let o = export_to(&out, &again, &[]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(std::fs::read(again.join("model.safetensors")).unwrap(), weights);

    // An existing export is replaced only with --force.
    let o = export_to(&run, &out, &[]);
    assert!(!o.status.success() && text(&o).contains("--force"), "{}", text(&o));
    // With --eval, the evaluation's record travels along: eval.json is what `vla report` and
    // `vla compare` read, so a shipped policy can be reported without re-running its episodes.
    // It must be an evaluation of these weights: its eval_config.json records their sha256.
    let ev = d.path().join("eval");
    std::fs::create_dir_all(&ev).unwrap();
    let sha =
        |p: &Path| -> String { Sha256::digest(std::fs::read(p).unwrap()).iter().map(|b| format!("{b:02x}")).collect() };
    let other = sha(&run.join("ckpt-00000012/model.safetensors"));
    let manifest = |h: &str| format!("{{\"policy\": \"vla\", \"checkpoint\": \"x\", \"weights_sha256\": \"{h}\"}}");
    for (f, body) in [("eval.md", "| task | success |\n".to_string()), ("eval.json", "{\"planned\": 1}".into())] {
        std::fs::write(ev.join(f), body).unwrap();
    }
    std::fs::write(ev.join("eval_config.json"), manifest(&other)).unwrap();
    let o = export_to(&run, &out, &["--force", "--eval", ev.to_str().unwrap()]);
    assert!(!o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("an evaluation of other weights") && text(&o).contains(&other), "{}", text(&o));
    std::fs::write(ev.join("eval_config.json"), manifest(&sha(&run.join("ckpt-00000016/model.safetensors")))).unwrap();
    let o = export_to(&run, &out, &["--force", "--eval", ev.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(out.join("model.safetensors").is_file());
    for f in ["eval.md", "eval.json", "eval_config.json"] {
        assert_eq!(std::fs::read(out.join(f)).unwrap(), std::fs::read(ev.join(f)).unwrap(), "{f} not exported");
    }
}

#[test]
fn weights_with_a_nan_are_refused_and_the_existing_export_survives() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset(&root);
    let run = d.path().join("run");
    let o = train(&config(d.path(), &root, &run, ""), &[]);
    assert!(o.status.success(), "{}", text(&o));
    let out = d.path().join("export");
    let o = export_to(&run, &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let good = std::fs::read(out.join("model.safetensors")).unwrap();

    // Poison one value of the run's last checkpoint: the first f32 after the safetensors header.
    let ck = run.join("ckpt-00000016/model.safetensors");
    let mut bytes = std::fs::read(&ck).unwrap();
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let at = 8 + header_len;
    bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&ck, &bytes).unwrap();
    // The changed file no longer matches the sha256 its checkpoint recorded: refused, both named.
    let recorded = std::fs::read_to_string(run.join("ckpt-00000016/state.json")).unwrap();
    let o = export_to(&run, &out, &["--force"]);
    assert!(!o.status.success() && text(&o).contains("does not match weights_sha256"), "{}", text(&o));
    // A run that trained into NaN records the NaN weights' own hash: then the values are checked.
    let st: serde_json::Value = serde_json::from_str(&recorded).unwrap();
    let new_sha: String = Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect();
    let rewritten = recorded.replace(st["weights_sha256"].as_str().unwrap(), &new_sha);
    std::fs::write(run.join("ckpt-00000016/state.json"), rewritten).unwrap();
    let o = export_to(&run, &out, &["--force"]);
    assert!(!o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("NaN") && text(&o).contains("model.safetensors"), "{}", text(&o));
    assert_eq!(std::fs::read(out.join("model.safetensors")).unwrap(), good, "the old export was touched");

    // A directory that is no checkpoint gets a message naming it.
    let o = export_to(&root, &out, &[]);
    assert!(!o.status.success() && text(&o).contains(root.to_str().unwrap()), "{}", text(&o));
}

/// `--force` replaces only an export, never what the export is made from, never a directory or
/// file it did not make; each refusal leaves the target byte for byte as it was.
#[test]
fn force_replaces_only_an_export_and_never_its_source() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    dataset(&root);
    let run = d.path().join("run");
    assert!(train(&config(d.path(), &root, &run, ""), &[]).status.success());
    let snapshot = |p: &Path| -> Vec<(PathBuf, Vec<u8>)> {
        let mut v: Vec<(PathBuf, Vec<u8>)> =
            walkdir(p).into_iter().map(|f| (f.clone(), std::fs::read(&f).unwrap())).collect();
        v.sort();
        v
    };
    let before = snapshot(&run);
    for (out, why) in [(run.clone(), "overlaps the --checkpoint source"), (run.join("ckpt-00000016"), "overlaps")] {
        let o = export_to(&run, &out, &["--force"]);
        assert!(!o.status.success() && text(&o).contains(why), "{}", text(&o));
    }
    assert_eq!(snapshot(&run), before, "the run is untouched");
    let mine = d.path().join("mine");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join("thesis.tex"), "keep").unwrap();
    let o = export_to(&run, &mine, &["--force"]);
    assert!(!o.status.success() && text(&o).contains("was not made by `vla export`"), "{}", text(&o));
    assert_eq!(std::fs::read_to_string(mine.join("thesis.tex")).unwrap(), "keep");
    let file = d.path().join("afile");
    std::fs::write(&file, "data").unwrap();
    let o = export_to(&run, &file, &["--force"]);
    assert!(!o.status.success() && text(&o).contains("is a file"), "{}", text(&o));
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "data");
    assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 5, "no stray .old-export or temporary");
    // An export onto itself is refused; an export elsewhere is replaced with --force.
    let e = d.path().join("e");
    assert!(export_to(&run, &e, &[]).status.success());
    let o = export_to(&e, &e, &["--force"]);
    assert!(!o.status.success() && text(&o).contains("overlaps"), "{}", text(&o));
    assert!(export_to(&run.join("ckpt-00000012"), &e, &["--force"]).status.success());
    let prov = std::fs::read_to_string(e.join("provenance.json")).unwrap();
    assert!(prov.contains("ckpt-00000012"), "{prov}");
}

fn walkdir(p: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(p).unwrap().flatten() {
        if e.path().is_dir() {
            out.extend(walkdir(&e.path()));
        } else {
            out.push(e.path());
        }
    }
    out
}

/// The policies shipped under `models/` (the reference policy `core-full`, the pretraining
/// checkpoint `pretrain`): every file inference and `vla report` need, weights whose sha256 and
/// parameter count are the ones their provenance names and that load into the model their config
/// describes, a tokenizer that encodes every Core instruction (plain, Step 3 formatted and APA's
/// augmented form) whole, and, for `models/pretrain`, a model every libero128 Core config accepts
/// as `train.init_from` (fine-tuning keeps the checkpoint's architecture and refuses another).
#[test]
fn shipped_models_load_and_pretrain_initialises_every_core_config() {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut pretrain_model = None;
    for name in ["core-full", "pretrain"] {
        let dir = repo.join("models").join(name);
        let files =
            train::trainer::checkpoint::read_policy_files(&dir).unwrap_or_else(|e| panic!("models/{name}: {e:#}"));
        for f in ["proprio_stats.json", "provenance.json", "README.md", "eval.json", "eval.md"] {
            assert!(dir.join(f).is_file(), "models/{name}/{f} missing");
        }
        let weights = dir.join("model.safetensors");
        let prov: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("provenance.json")).unwrap()).unwrap();
        let sha: String = Sha256::digest(std::fs::read(&weights).unwrap()).iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(
            prov["weights_sha256"].as_str(),
            Some(sha.as_str()),
            "models/{name}: weights differ from provenance.json"
        );
        let (varmap, _) =
            model::load_model(&files.model_config, &weights).unwrap_or_else(|e| panic!("models/{name}: {e}"));
        assert_eq!(Some(model::count_params(&varmap) as u64), prov["parameters"].as_u64(), "models/{name}");
        for i in 1..=10 {
            let instr = data::tasks::core_by_index(i).unwrap().task.instruction;
            let target = data::instruction::parse_instruction(instr).unwrap().target_object;
            for text in [
                instr.to_string(),
                data::instruction::format_original(instr).unwrap(),
                data::instruction::format_augmented(&target),
            ] {
                let e = files.tokenizer.encode(&text).unwrap();
                let unk = e.ids[..e.len].contains(&files.tokenizer.unk_id());
                assert!(!unk && !e.truncated, "models/{name}: T{i} {text:?} encodes to {:?}", &e.ids[..e.len]);
            }
        }
        if name == "pretrain" {
            pretrain_model = Some(files.model_config);
        }
    }
    let pretrain_model = pretrain_model.unwrap();
    let root = tempfile::tempdir().unwrap();
    let init = repo.join("models/pretrain");
    for cfg in PAPER_CONFIGS.into_iter().chain(["reference.toml"]) {
        let overrides = [format!("data.root={}", root.path().display()), format!("train.init_from={}", init.display())];
        let c = train::config::Config::load(&repo.join("configs").join(cfg), &overrides)
            .unwrap_or_else(|e| panic!("{cfg} with init_from = models/pretrain: {e}"));
        assert_eq!(c.model.resolve().unwrap(), pretrain_model, "{cfg}: [model] is not models/pretrain's architecture");
    }
}
