//! The perturbed-task tables (`data::tasks::perturbed`) agree with the LIBERO files installed in
//! the project venv, re-derived here from the BDDL files independently of the generator
//! (`scripts/gen_perturbed_tables.py`): every linked task's files exist (its BDDL and its own
//! init states), its primary object, target and `:language` are its file's, its goal is its base
//! task's goal after renaming the objects only one of the two files declares (in the order of
//! their objects of interest, then of declaration), its primary object is the renamed base one,
//! and its prompt is the base task's instruction unless its `:language` line differs from the
//! base's (`_lan`). Every unlinked task fails one of those conditions, and every BDDL file of
//! every suite folder is in exactly one of the two tables. A wrong link fails this test.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use data::tasks::perturbed::{Kind, PERTURBATIONS, PERTURBED_TASKS, UNLINKED};
use data::tasks::{every_task, Suite, SUITES};

use test_support::venv;

fn libero_dir() -> PathBuf {
    let p = venv::site_packages().join("libero/libero");
    assert!(p.join("bddl_files").is_dir(), "LIBERO not found: {} has no bddl_files; run scripts/setup.sh", p.display());
    p
}

fn read(p: &Path) -> String {
    fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The balanced-parenthesis body of `(<key> ...)`.
fn section<'a>(bddl: &'a str, key: &str) -> Option<&'a str> {
    let start = bddl.find(&format!("({key}"))?;
    let mut depth = 0usize;
    for (i, c) in bddl[start..].char_indices() {
        match c {
            '(' => depth += 1,
            ')' => {
                depth -= 1;
                if depth == 0 {
                    return Some(&bddl[start + key.len() + 1..start + i]);
                }
            }
            _ => {}
        }
    }
    None
}

fn words(s: Option<&str>) -> Vec<String> {
    s.unwrap_or("").split_whitespace().map(str::to_string).collect()
}

fn interest(bddl: &str) -> Vec<String> {
    words(section(bddl, ":obj_of_interest"))
}

fn language(bddl: &str) -> String {
    words(section(bddl, ":language")).join(" ")
}

/// Object and fixture instances in declaration order (`a_1 a_2 - type` lines).
fn instances(bddl: &str) -> Vec<String> {
    let mut out = Vec::new();
    for key in [":fixtures", ":objects"] {
        for line in section(bddl, key).unwrap_or("").lines() {
            if let Some((names, _)) = line.split_once(" - ") {
                out.extend(names.split_whitespace().map(str::to_string));
            }
        }
    }
    out
}

/// The renaming from the base's instances to the variant's, or `None` when the base declares
/// objects the variant has no counterpart for.
fn renaming(base: &str, var: &str) -> Option<BTreeMap<String, String>> {
    let (b, v) = (instances(base), instances(var));
    let only_b: Vec<&String> = b.iter().filter(|x| !v.contains(x)).collect();
    let only_v: Vec<&String> = v.iter().filter(|x| !b.contains(x)).collect();
    if only_b.len() > only_v.len() {
        return None;
    }
    let mut map = BTreeMap::new();
    for (x, y) in interest(base).iter().zip(interest(var).iter()) {
        if only_b.contains(&x) && only_v.contains(&y) && !map.contains_key(x) && !map.values().any(|m| m == y) {
            map.insert(x.clone(), y.clone());
        }
    }
    let rest_b: Vec<&&String> = only_b.iter().filter(|x| !map.contains_key(x.as_str())).collect();
    let rest_v: Vec<&&String> = only_v.iter().filter(|y| !map.values().any(|m| m == y.as_str())).collect();
    for (x, y) in rest_b.into_iter().zip(rest_v) {
        map.insert(x.to_string(), y.to_string());
    }
    Some(map)
}

/// A token renamed: an instance, or one of its sites (`wooden_cabinet_1_top_side`).
fn rename_token(t: &str, map: &BTreeMap<String, String>) -> String {
    for (old, new) in map {
        if t == old {
            return new.clone();
        }
        if let Some(rest) = t.strip_prefix(old.as_str()).filter(|r| r.starts_with('_')) {
            return format!("{new}{rest}");
        }
    }
    t.to_string()
}

/// A goal as tokens, parentheses separate, renamed.
fn goal_tokens(goal: &str, map: &BTreeMap<String, String>) -> Vec<String> {
    goal.replace('(', " ( ").replace(')', " ) ").split_whitespace().map(|t| rename_token(t, map)).collect()
}

/// Why the variant file `var` is no variant of `base`, or `None` when it is one.
fn link_failure(base: &str, var: &str) -> Option<String> {
    let Some(map) = renaming(base, var) else { return Some("objects without counterpart".into()) };
    let (gb, gv) = (section(base, ":goal")?, section(var, ":goal")?);
    if goal_tokens(gb, &map) != goal_tokens(gv, &BTreeMap::new()) {
        return Some(format!("goal {gv:?} is not {gb:?} renamed by {map:?}"));
    }
    let want: Vec<String> = interest(base).iter().take(2).map(|t| rename_token(t, &map)).collect();
    let got: Vec<String> = interest(var).into_iter().take(2).collect();
    (want != got).then(|| format!("objects of interest {got:?}, expected {want:?}"))
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn perturbed_links_match_the_installed_libero_files() {
    let libero = libero_dir();
    let (bddl_root, init_root) = (libero.join("bddl_files"), libero.join("init_files"));
    let registry = read(&libero.join("benchmark/__init__.py"));
    for t in PERTURBED_TASKS.iter() {
        let (id, base) = (t.id(), t.base());
        let var = read(&bddl_root.join(t.bddl_relpath()));
        let core = read(&bddl_root.join(base.bddl_relpath()));
        let init = init_root.join(t.scene_suite()).join(format!("{}.pruned_init.npz", t.name));
        assert!(init.is_file(), "{id}: its own init states {} are missing", init.display());
        assert_eq!(link_failure(&core, &var), None, "{id} is linked to {}", base.id());
        let ooi = interest(&var);
        assert_eq!([ooi[0].as_str(), ooi.get(1).map_or("", String::as_str)], [t.primary_object, t.target], "{id}");
        assert_eq!(language(&var), t.bddl_language, "{id}");
        let prompt = if language(&var) != language(&core) { language(&var) } else { base.instruction.to_string() };
        assert_eq!(t.instruction, prompt, "{id}: the prompt");
        if t.perturbation.unwrap().kind == Kind::Language {
            assert_ne!(t.instruction, base.instruction, "{id}: a language variant prompts with its paraphrase");
        }
    }
    for u in UNLINKED.iter() {
        let id = format!("{}/{}", u.suite, u.name);
        let var = read(&bddl_root.join(u.suite).join(format!("{}.bddl", u.name)));
        let base = PERTURBATIONS
            .iter()
            .find(|p| p.suite == u.suite)
            .and_then(|p| every_task().find(|b| b.suite == p.base && b.name == u.name && b.perturbation.is_none()));
        let Some(base) = base else { continue };
        let init = init_root.join(u.suite).join(format!("{}.pruned_init.npz", u.name));
        let failure = link_failure(&read(&bddl_root.join(base.bddl_relpath())), &var);
        // The generator also refuses a task whose init-state file holds fewer than 50 states
        // (reading the NPZ needs numpy); the reason says so.
        assert!(
            failure.is_some() || !init.is_file() || u.reason.contains("init states"),
            "{id} is listed as unlinked ({}) but is a variant of {}",
            u.reason,
            base.id()
        );
    }
    // Every BDDL file of every folder beside LIBERO's five suites is in exactly one table, and
    // the tables' suites are the folders whose names extend a suite's.
    let mut folders = 0;
    for entry in fs::read_dir(&bddl_root).unwrap() {
        let dir = entry.unwrap().path();
        let folder = dir.file_name().unwrap().to_string_lossy().to_string();
        if !dir.is_dir() || Suite::parse(&folder).is_some() {
            continue;
        }
        folders += 1;
        let p = PERTURBATIONS.iter().find(|p| p.suite == folder);
        let extends = SUITES.iter().any(|s| folder.starts_with(&format!("{}_", s.as_str())));
        assert_eq!(p.is_some(), extends, "{folder}");
        if let Some(p) = p {
            assert!(folder.starts_with(&format!("{}_", p.base.as_str())), "{folder}: base {}", p.base);
            assert_eq!(p.in_registry, registry.contains(&format!("\"{folder}\"")), "{folder}: registry");
        }
        for f in fs::read_dir(&dir).unwrap() {
            let name = f.unwrap().file_name().to_string_lossy().to_string();
            let Some(stem) = name.strip_suffix(".bddl") else { continue };
            let linked = PERTURBED_TASKS.iter().filter(|t| t.scene_suite() == folder && t.name == stem).count();
            let unlinked = UNLINKED.iter().filter(|u| u.suite == folder && u.name == stem).count();
            assert_eq!(linked + unlinked, 1, "{folder}/{stem}: listed {linked} + {unlinked} times");
        }
    }
    assert!(folders >= 60, "only {folders} suite folders found");
    let swap = PERTURBATIONS.iter().find(|p| p.suite == "libero_goal_swap").unwrap();
    assert!(swap.in_registry);
    let sweep = PERTURBATIONS.iter().find(|p| p.suite == "libero_object_temp_x0.1").unwrap();
    assert!(!sweep.in_registry, "the registry names the position sweeps only as libero_object_temp");
}
