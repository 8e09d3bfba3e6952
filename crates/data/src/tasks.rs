//! Task registry: the ten LIBERO-Core tasks of the paper's Table 1 (§III-B) with their
//! FULL / LT / LT-Shuffled demo counts (Table 1 and the appendix table), and the pretraining
//! set: every other libero_spatial / libero_object / libero_goal task, so that it covers the
//! scenes of all ten Core tasks. The libero_10 and libero_90 suites are registered too (`tasks/`,
//! generated from LIBERO's files, as are the other libero_goal tasks), so official files of every
//! LIBERO suite can be read, trained on and evaluated; only the Core and pretraining tasks have
//! scripted experts.
//!
//! Names, primary objects and targets come from LIBERO's own files: `name` is the BDDL
//! file stem (`bddl_files/<suite>/<name>.bddl`), `suite_index` the task's position in
//! `libero_suite_task_map.py` (LIBERO's task id), `primary_object` / `target` the two
//! entries of the BDDL `:obj_of_interest` (the target is an object instance or a region /
//! site name). `instruction` is LIBERO's `Task.language` (the file stem with spaces, the
//! wording of the paper's tables and of the evaluation prompt); `bddl_language` is the
//! BDDL `:language` line, which differs ("Pick the akita black bowl ...") and is kept only
//! for reference. Parsing of CLI task sets and count presets lives in `task_set`.
//!
//! The perturbed suites of the installed package (LIBERO-PRO's `*_swap`, `*_object`, `*_lan`, the
//! position sweeps `libero_object_temp_x0.1` ...) are tasks too, each linked to the task it varies:
//! `perturbed` (evaluation only; nothing trains on them).

use crate::error::{DataError, Result};

/// The LIBERO suites the registry draws from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Suite {
    LiberoSpatial,
    LiberoObject,
    LiberoGoal,
    #[serde(rename = "libero_10")]
    Libero10,
    #[serde(rename = "libero_90")]
    Libero90,
}

/// Every suite, in LIBERO's order.
pub const SUITES: [Suite; 5] =
    [Suite::LiberoSpatial, Suite::LiberoObject, Suite::LiberoGoal, Suite::Libero10, Suite::Libero90];

impl Suite {
    /// LIBERO's suite name, also the `bddl_files/` sub-directory.
    pub fn as_str(self) -> &'static str {
        match self {
            Suite::LiberoSpatial => "libero_spatial",
            Suite::LiberoObject => "libero_object",
            Suite::LiberoGoal => "libero_goal",
            Suite::Libero10 => "libero_10",
            Suite::Libero90 => "libero_90",
        }
    }

    /// Parse a suite name as written by [`Suite::as_str`].
    pub fn parse(s: &str) -> Option<Suite> {
        SUITES.into_iter().find(|suite| suite.as_str() == s)
    }
}

impl std::fmt::Display for Suite {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One LIBERO task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Task {
    pub suite: Suite,
    /// 0-based task id within the suite (LIBERO's `get_task(i)`).
    pub suite_index: usize,
    /// BDDL file stem, LIBERO's task name.
    pub name: &'static str,
    /// LIBERO's `Task.language`: the name with underscores replaced by spaces.
    pub instruction: &'static str,
    /// The BDDL `:language` line (reference only).
    pub bddl_language: &'static str,
    /// First `:obj_of_interest` entry: the object the robot approaches first.
    pub primary_object: &'static str,
    /// Second `:obj_of_interest` entry: object instance or region/site name.
    pub target: &'static str,
    /// `None` for a task of LIBERO's five suites; for a perturbed variant its suite folder (then
    /// `suite` is the base suite, and the other fields are the variant's own; see `perturbed`).
    pub perturbation: Option<&'static Perturbation>,
}

impl Task {
    /// `suite/name`, the unambiguous id used in specs and CLI lists (a perturbed task's suite is
    /// its folder: `libero_goal_swap/put_the_wine_bottle_on_the_rack`).
    pub fn id(&self) -> String {
        format!("{}/{}", self.scene_suite(), self.name)
    }

    /// Path of the BDDL file relative to LIBERO's `bddl_files/` directory.
    pub fn bddl_relpath(&self) -> String {
        format!("{}/{}.bddl", self.scene_suite(), self.name)
    }
}

/// A LIBERO-Core task with its paper demo counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CoreTask {
    /// 1-based index of the paper's Table 1.
    pub index: usize,
    pub task: Task,
    /// LIBERO-Core-FULL count (Table 1).
    pub full: usize,
    /// LIBERO-Core-LT count (Table 1).
    pub lt: usize,
    /// LIBERO-Core-LT-Shuffled count (appendix table).
    pub lt_shuffled: usize,
}

mod libero_90;
mod libero_goal_10;
pub mod perturbed;
mod perturbed_tables;
pub use libero_90::LIBERO_90_TASKS;
pub use libero_goal_10::{GOAL_OTHER_TASKS, LIBERO_10_TASKS};
pub use perturbed::Perturbation;

const fn task(
    suite: Suite,
    suite_index: usize,
    name: &'static str,
    instruction: &'static str,
    bddl_language: &'static str,
    primary_object: &'static str,
    target: &'static str,
) -> Task {
    Task { suite, suite_index, name, instruction, bddl_language, primary_object, target, perturbation: None }
}

const fn core(index: usize, task: Task, full: usize, lt: usize, lt_shuffled: usize) -> CoreTask {
    CoreTask { index, task, full, lt, lt_shuffled }
}

use Suite::{LiberoGoal as G, LiberoObject as O, LiberoSpatial as S};

/// The ten LIBERO-Core tasks in the order of the paper's Table 1.
#[rustfmt::skip]
pub static CORE_TASKS: [CoreTask; 10] = [
    core(1, task(S, 8, "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate",
        "pick up the black bowl next to the plate and place it on the plate",
        "Pick the akita black bowl next to the plate and place it on the plate",
        "akita_black_bowl_1", "plate_1"), 46, 46, 29),
    core(2, task(S, 6, "pick_up_the_black_bowl_next_to_the_cookie_box_and_place_it_on_the_plate",
        "pick up the black bowl next to the cookie box and place it on the plate",
        "Pick the akita black bowl next to the cookies box and place it on the plate",
        "akita_black_bowl_1", "plate_1"), 47, 28, 10),
    core(3, task(S, 3, "pick_up_the_black_bowl_on_the_cookie_box_and_place_it_on_the_plate",
        "pick up the black bowl on the cookie box and place it on the plate",
        "Pick the akita black bowl on the cookies box and place it on the plate",
        "akita_black_bowl_1", "plate_1"), 45, 19, 8),
    core(4, task(O, 4, "pick_up_the_ketchup_and_place_it_in_the_basket",
        "pick up the ketchup and place it in the basket",
        "Pick the ketchup and place it in the basket",
        "ketchup_1", "basket_1"), 42, 15, 42),
    core(5, task(O, 0, "pick_up_the_alphabet_soup_and_place_it_in_the_basket",
        "pick up the alphabet soup and place it in the basket",
        "Pick the alphabet soup and place it in the basket",
        "alphabet_soup_1", "basket_1"), 47, 11, 21),
    core(6, task(G, 5, "push_the_plate_to_the_front_of_the_stove",
        "push the plate to the front of the stove",
        "Push the plate to the front of the stove",
        "plate_1", "main_table_stove_front_region"), 39, 9, 15),
    core(7, task(G, 4, "put_the_bowl_on_top_of_the_cabinet",
        "put the bowl on top of the cabinet",
        "Put the bowl on the top of the drawer",
        "akita_black_bowl_1", "wooden_cabinet_1_top_side"), 47, 8, 5),
    core(8, task(G, 6, "put_the_cream_cheese_in_the_bowl",
        "put the cream cheese in the bowl",
        "Put the cream cheese on the bowl",
        "cream_cheese_1", "akita_black_bowl_1"), 39, 7, 6),
    core(9, task(G, 2, "put_the_wine_bottle_on_top_of_the_cabinet",
        "put the wine bottle on top of the cabinet",
        "Put the wine bottle on the top of the drawer",
        "wine_bottle_1", "wooden_cabinet_1_top_side"), 45, 6, 7),
    core(10, task(G, 9, "put_the_wine_bottle_on_the_rack",
        "put the wine bottle on the rack",
        "Put the wine bottle on the rack",
        "wine_bottle_1", "wine_rack_1_top_region"), 38, 5, 12),
];

/// The libero_spatial and libero_object tasks that are not in LIBERO-Core, in LIBERO's
/// suite order: the first part of the pretraining set ([`pretrain_tasks`]), whose other part is
/// [`GOAL_OTHER_TASKS`].
#[rustfmt::skip]
pub static PRETRAIN_TASKS: [Task; 15] = [
    task(S, 0, "pick_up_the_black_bowl_between_the_plate_and_the_ramekin_and_place_it_on_the_plate",
        "pick up the black bowl between the plate and the ramekin and place it on the plate",
        "Pick the akita black bowl between the plate and the ramekin and place it on the plate",
        "akita_black_bowl_1", "plate_1"),
    task(S, 1, "pick_up_the_black_bowl_next_to_the_ramekin_and_place_it_on_the_plate",
        "pick up the black bowl next to the ramekin and place it on the plate",
        "Pick the akita black bowl next to the ramekin and place it on the plate",
        "akita_black_bowl_1", "plate_1"),
    task(S, 2, "pick_up_the_black_bowl_from_table_center_and_place_it_on_the_plate",
        "pick up the black bowl from table center and place it on the plate",
        "Pick the akita black bowl from table center and place it on the plate",
        "akita_black_bowl_1", "plate_1"),
    task(S, 4, "pick_up_the_black_bowl_in_the_top_drawer_of_the_wooden_cabinet_and_place_it_on_the_plate",
        "pick up the black bowl in the top drawer of the wooden cabinet and place it on the plate",
        "Pick the akita black bowl in the top layer of the wooden cabinet and place it on the plate",
        "akita_black_bowl_1", "plate_1"),
    task(S, 5, "pick_up_the_black_bowl_on_the_ramekin_and_place_it_on_the_plate",
        "pick up the black bowl on the ramekin and place it on the plate",
        "Pick the akita black bowl on the ramekin and place it on the plate",
        "akita_black_bowl_1", "plate_1"),
    task(S, 7, "pick_up_the_black_bowl_on_the_stove_and_place_it_on_the_plate",
        "pick up the black bowl on the stove and place it on the plate",
        "Pick the akita black bowl on the stove and place it on the plate",
        "akita_black_bowl_1", "plate_1"),
    task(S, 9, "pick_up_the_black_bowl_on_the_wooden_cabinet_and_place_it_on_the_plate",
        "pick up the black bowl on the wooden cabinet and place it on the plate",
        "Pick the akita black bowl on the wooden cabinet and place it on the plate",
        "akita_black_bowl_1", "plate_1"),
    task(O, 1, "pick_up_the_cream_cheese_and_place_it_in_the_basket",
        "pick up the cream cheese and place it in the basket",
        "Pick the cream cheese and place it in the basket", "cream_cheese_1", "basket_1"),
    task(O, 2, "pick_up_the_salad_dressing_and_place_it_in_the_basket",
        "pick up the salad dressing and place it in the basket",
        "Pick the salad dressing and place it in the basket", "salad_dressing_1", "basket_1"),
    task(O, 3, "pick_up_the_bbq_sauce_and_place_it_in_the_basket",
        "pick up the bbq sauce and place it in the basket",
        "Pick the bbq sauce and place it in the basket", "bbq_sauce_1", "basket_1"),
    task(O, 5, "pick_up_the_tomato_sauce_and_place_it_in_the_basket",
        "pick up the tomato sauce and place it in the basket",
        "Pick the tomato sauce and place it in the basket", "tomato_sauce_1", "basket_1"),
    task(O, 6, "pick_up_the_butter_and_place_it_in_the_basket",
        "pick up the butter and place it in the basket",
        "Pick the butter and place it in the basket", "butter_1", "basket_1"),
    task(O, 7, "pick_up_the_milk_and_place_it_in_the_basket",
        "pick up the milk and place it in the basket",
        "Pick the milk and place it in the basket", "milk_1", "basket_1"),
    task(O, 8, "pick_up_the_chocolate_pudding_and_place_it_in_the_basket",
        "pick up the chocolate pudding and place it in the basket",
        "Pick the chocolate pudding and place it in the basket", "chocolate_pudding_1", "basket_1"),
    task(O, 9, "pick_up_the_orange_juice_and_place_it_in_the_basket",
        "pick up the orange juice and place it in the basket",
        "Pick the orange juice and place it in the basket", "orange_juice_1", "basket_1"),
];

/// The pretraining set (task set `pretrain`): every libero_spatial, libero_object and
/// libero_goal task outside LIBERO-Core ([`PRETRAIN_TASKS`], then [`GOAL_OTHER_TASKS`]), so
/// every Core task's scene is in it. Before the goal tasks had scripted experts it held the
/// spatial and object ones only, and T6-T10 (libero_goal) shared no scene with pretraining.
pub fn pretrain_tasks() -> impl Iterator<Item = &'static Task> {
    PRETRAIN_TASKS.iter().chain(GOAL_OTHER_TASKS.iter())
}

/// The tasks with scripted experts: the ten Core tasks, then the pretraining set (the task set
/// `all`, and the words every run's tokenizer knows).
pub fn all_tasks() -> impl Iterator<Item = &'static Task> {
    CORE_TASKS.iter().map(|c| &c.task).chain(pretrain_tasks())
}

/// Every registered task: [`all_tasks`], then libero_10, libero_90.
pub fn every_task() -> impl Iterator<Item = &'static Task> {
    all_tasks().chain(LIBERO_10_TASKS.iter()).chain(LIBERO_90_TASKS.iter())
}

/// One suite's tasks in LIBERO's order (its task ids 0, 1, ...).
pub fn suite_tasks(suite: Suite) -> Vec<&'static Task> {
    let mut out: Vec<&'static Task> = every_task().filter(|t| t.suite == suite).collect();
    out.sort_by_key(|t| t.suite_index);
    out
}

/// The Core task with the given 1-based Table 1 index.
pub fn core_by_index(index: usize) -> Result<&'static CoreTask> {
    index.checked_sub(1).and_then(|i| CORE_TASKS.get(i)).ok_or(DataError::CoreIndex { index, n: CORE_TASKS.len() })
}

/// The Core entry of a task, if it is one of the ten or a perturbed variant of one (whose base
/// it is).
pub fn core_entry(task: &Task) -> Option<&'static CoreTask> {
    CORE_TASKS.iter().find(|c| c.task.suite == task.suite && c.task.name == task.name)
}

/// Look a task up by `suite/name` or by bare name (which must then be unique; bare names are those
/// of LIBERO's five suites). A perturbed suite's task without a link is refused with the reason.
pub fn find_task(name: &str) -> Result<&'static Task> {
    let name = name.trim().trim_end_matches(".bddl");
    let matches: Vec<&'static Task> = match name.split_once('/') {
        Some((suite, stem)) if Suite::parse(suite).is_none() => {
            if let Some(u) = perturbed::unlinked(suite, stem) {
                return Err(DataError::Unlinked { name: name.to_string(), reason: u.reason.to_string() });
            }
            perturbed::PERTURBED_TASKS.iter().filter(|t| t.scene_suite() == suite && t.name == stem).collect()
        }
        Some((suite, stem)) => {
            let suite = Suite::parse(suite).ok_or_else(|| DataError::UnknownTask { name: name.to_string() })?;
            every_task().filter(|t| t.suite == suite && t.name == stem).collect()
        }
        None => every_task().filter(|t| t.name == name).collect(),
    };
    match matches.as_slice() {
        [one] => Ok(one),
        [] => Err(DataError::UnknownTask { name: name.to_string() }),
        many => Err(DataError::AmbiguousTask {
            name: name.to_string(),
            candidates: many.iter().map(|t| t.id()).collect::<Vec<_>>().join(", "),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn core_counts_match_the_paper_tables() {
        let full: Vec<usize> = CORE_TASKS.iter().map(|c| c.full).collect();
        let lt: Vec<usize> = CORE_TASKS.iter().map(|c| c.lt).collect();
        assert_eq!(full, [46, 47, 45, 42, 47, 39, 47, 39, 45, 38]);
        assert_eq!(lt, [46, 28, 19, 15, 11, 9, 8, 7, 6, 5]);
        let mut shuffled: Vec<(usize, &str)> =
            CORE_TASKS.iter().map(|c| (c.lt_shuffled, c.task.primary_object)).collect();
        shuffled.sort_by_key(|s| std::cmp::Reverse(s.0));
        let counts: Vec<usize> = shuffled.iter().map(|s| s.0).collect();
        assert_eq!(counts, [42, 29, 21, 15, 12, 10, 8, 7, 6, 5]);
        assert_eq!(core_by_index(4).unwrap().lt_shuffled, 42);
        assert_eq!(core_by_index(7).unwrap().lt_shuffled, 5);
        for (i, c) in CORE_TASKS.iter().enumerate() {
            assert_eq!(c.index, i + 1);
            assert!(c.lt <= c.full && c.lt_shuffled <= c.full, "task {}", c.index);
        }
    }

    #[test]
    fn instructions_are_the_names_with_spaces_and_ids_are_unique() {
        let mut ids = HashSet::new();
        let mut names = HashSet::new();
        for t in all_tasks() {
            assert_eq!(t.instruction, t.name.replace('_', " "));
            assert!(ids.insert(t.id()));
            assert!(names.insert(t.name), "bare name {} not unique", t.name);
            // An object instance, or a drawer's region site ("open the middle drawer").
            let p = t.primary_object;
            assert!(p.ends_with("_1") || p.ends_with("_region"), "{p}");
        }
        assert_eq!(ids.len(), 30);
        let pre: Vec<&Task> = pretrain_tasks().collect();
        assert_eq!(pre.iter().filter(|t| t.suite == Suite::LiberoSpatial).count(), 7);
        assert_eq!(pre.iter().filter(|t| t.suite == Suite::LiberoObject).count(), 8);
        assert_eq!(pre.iter().filter(|t| t.suite == Suite::LiberoGoal).count(), 5);
        // Every Core task's suite (scene family) is in the pretraining set.
        assert!(CORE_TASKS.iter().all(|c| pre.iter().any(|t| t.suite == c.task.suite)));
    }

    #[test]
    fn lookups() {
        let t = find_task("libero_goal/put_the_wine_bottle_on_the_rack").unwrap();
        assert_eq!(t.target, "wine_rack_1_top_region");
        assert_eq!(t.bddl_relpath(), "libero_goal/put_the_wine_bottle_on_the_rack.bddl");
        let t = find_task("pick_up_the_ketchup_and_place_it_in_the_basket").unwrap();
        assert_eq!((t.suite, t.suite_index), (Suite::LiberoObject, 4));
        assert_eq!(core_entry(t).unwrap().index, 4);
        assert!(core_entry(&PRETRAIN_TASKS[0]).is_none());
        assert!(matches!(find_task("libero_goal/open_the_microwave"), Err(DataError::UnknownTask { .. })));
        assert!(matches!(find_task("libero_90/put_the_wine_bottle_on_the_rack"), Err(DataError::UnknownTask { .. })));
        let t = find_task("libero_goal/turn_on_the_stove").unwrap();
        assert_eq!((t.suite_index, t.primary_object, t.target), (7, "flat_stove_1", ""));
        let t = find_task("KITCHEN_SCENE3_turn_on_the_stove_and_put_the_moka_pot_on_it").unwrap();
        assert_eq!((t.suite, t.instruction), (Suite::Libero10, "turn on the stove and put the moka pot on it"));
        let t = find_task("libero_90/KITCHEN_SCENE10_close_the_top_drawer_of_the_cabinet").unwrap();
        assert_eq!((t.suite_index, t.instruction), (0, "close the top drawer of the cabinet"));
        assert!(core_entry(t).is_none());
        assert!(matches!(core_by_index(0), Err(DataError::CoreIndex { index: 0, n: 10 })));
        assert!(matches!(core_by_index(11), Err(DataError::CoreIndex { index: 11, .. })));
        assert_eq!(Suite::parse("libero_spatial"), Some(Suite::LiberoSpatial));
        assert_eq!(Suite::parse("libero_10"), Some(Suite::Libero10));
        assert_eq!(serde_json::to_string(&Suite::Libero90).unwrap(), "\"libero_90\"");
    }

    #[test]
    fn every_suite_is_complete_and_in_libero_order() {
        for (suite, n) in SUITES.into_iter().zip([10, 10, 10, 10, 90]) {
            let tasks = suite_tasks(suite);
            let ids: Vec<usize> = tasks.iter().map(|t| t.suite_index).collect();
            assert_eq!(ids, (0..n).collect::<Vec<_>>(), "{suite}");
        }
        let ids: Vec<String> = every_task().map(|t| t.id()).collect();
        let mut unique = ids.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), ids.len(), "a task is registered twice");
    }
}
