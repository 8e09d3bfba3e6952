//! The task registry agrees with the LIBERO files installed in the project venv: each
//! task's BDDL file exists, its `:obj_of_interest` gives our primary object and target,
//! its `:language` line is our `bddl_language`, and `suite_index` is the task's position in
//! `libero_suite_task_map.py`. Also checks that every suite is registered whole (libero_10 and
//! libero_90 included) and that the pretraining set is exactly the other libero_spatial /
//! libero_object / libero_goal tasks.

use std::fs;
use std::path::PathBuf;

use data::tasks::{every_task, pretrain_tasks, suite_tasks, Suite, CORE_TASKS, SUITES};

use test_support::venv;

fn libero_dir() -> PathBuf {
    let p = venv::site_packages().join("libero/libero");
    assert!(p.join("bddl_files").is_dir(), "LIBERO not found: {} has no bddl_files; run scripts/setup.sh", p.display());
    p
}

/// Quoted names listed under `"<suite>": [` in libero_suite_task_map.py.
fn suite_task_names(map_py: &str, suite: &str) -> Vec<String> {
    let key = format!("\"{suite}\": [");
    let start = map_py.find(&key).unwrap_or_else(|| panic!("{suite} missing from the task map")) + key.len();
    let body = &map_py[start..start + map_py[start..].find(']').expect("unterminated list")];
    body.split('"').skip(1).step_by(2).map(str::to_string).collect()
}

/// The text inside `(<key> ... )` of a BDDL file.
fn bddl_field<'a>(bddl: &'a str, key: &str) -> &'a str {
    let start = bddl.find(key).unwrap_or_else(|| panic!("{key} missing")) + key.len();
    let end = start + bddl[start..].find(')').expect("unterminated field");
    bddl[start..end].trim()
}

/// LIBERO's `Task.language` (benchmark `grab_language_from_filename`): the file stem without
/// its `<SCENE>` prefix (LIBERO-100 names start upper-case), underscores as spaces.
fn libero_language(stem: &str) -> String {
    let words = match stem.find("SCENE") {
        Some(i) if stem.starts_with(char::is_uppercase) => {
            let rest = &stem[i + "SCENE".len()..];
            &rest[rest.find('_').map_or(0, |j| j + 1)..]
        }
        _ => stem,
    };
    words.replace('_', " ")
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn registry_matches_the_installed_libero_files() {
    let libero = libero_dir();
    let map_py = fs::read_to_string(libero.join("benchmark/libero_suite_task_map.py")).unwrap();
    for task in every_task() {
        let path = libero.join("bddl_files").join(task.bddl_relpath());
        let bddl = fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let objects: Vec<&str> = bddl_field(&bddl, "(:obj_of_interest").split_whitespace().collect();
        let first_two = [objects[0], objects.get(1).copied().unwrap_or("")];
        assert_eq!(first_two, [task.primary_object, task.target], "{}", task.id());
        assert_eq!(bddl_field(&bddl, "(:language"), task.bddl_language, "{}", task.id());
        assert_eq!(task.instruction, libero_language(task.name), "{}", task.id());
        let names = suite_task_names(&map_py, task.suite.as_str());
        assert_eq!(names.get(task.suite_index).map(String::as_str), Some(task.name), "{}", task.id());
    }
    // Every suite is registered whole, in the task map's order.
    for suite in SUITES {
        let names: Vec<&str> = suite_tasks(suite).iter().map(|t| t.name).collect();
        assert_eq!(names, suite_task_names(&map_py, suite.as_str()), "{suite}");
    }
    for suite in [Suite::LiberoSpatial, Suite::LiberoObject, Suite::LiberoGoal] {
        let mut others: Vec<String> = suite_task_names(&map_py, suite.as_str())
            .into_iter()
            .filter(|n| !CORE_TASKS.iter().any(|c| c.task.suite == suite && c.task.name == n))
            .collect();
        let mut ours: Vec<String> = pretrain_tasks().filter(|t| t.suite == suite).map(|t| t.name.to_string()).collect();
        others.sort();
        ours.sort();
        assert_eq!(ours, others, "pretraining set of {suite}");
    }
}
