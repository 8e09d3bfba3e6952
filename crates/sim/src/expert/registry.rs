//! Which expert solves which LIBERO task, with its per-object grasp parameters.
//!
//! Core: the 10 LIBERO-Core tasks of the paper's long-tail construction. Pretrain: the other
//! libero_spatial / libero_object / libero_goal tasks (other objects, layouts and goals: the
//! goal kitchen's drawers and stove knob), used as a pretraining set that covers every Core
//! scene. Figures (offsets in metres, world frame, from the object's origin)
//! were measured in the simulator; see measured-facts.md, "Scripted experts".
use super::articulated::{DrawerPull, KnobTurn, WOODEN_CABINET_MIDDLE_HANDLE, WOODEN_CABINET_TOP_HANDLE};
use super::pick_place::{PickNoise, PickPlace};
use super::push::Push;
use super::rack::RackPlace;
use std::f64::consts::FRAC_PI_2;

/// The group a supported task belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TaskSet {
    Core,
    Pretrain,
}

/// The skill and parameters for one task.
#[derive(Debug, Clone)]
pub enum Recipe {
    PickPlace(PickPlace),
    Push(Push),
    /// Pull a drawer open by its handle.
    Drawer(DrawerPull),
    /// Turn a knob.
    Knob(KnobTurn),
    /// Several recipes one after the other (e.g. clear the way, open a drawer, fill it).
    Chain(Vec<Recipe>),
}

pub struct Entry {
    pub suite: &'static str,
    pub task: &'static str,
    pub set: TaskSet,
    pub recipe: fn() -> Recipe,
}

/// Which side of a bowl's rim the fingers straddle. ±Y close along world y (yaw 0); ±X need the
/// wrist turned 90° so the fingers close along x.
#[derive(Debug, Clone, Copy)]
enum Rim {
    PlusY,
    PlusX,
    MinusX,
    /// The rim at this angle (radians, world frame, from +x), fingers closing radially.
    Angle(f64),
}

/// The rim's distance from the bowl's origin and the grasp height above it.
const RIM_R: f64 = 0.055;
const RIM_DZ: f64 = 0.02;

fn bowl(target: &str, rim: Rim, carry_z: f64, release_dz: f64) -> PickPlace {
    let mut p = PickPlace::new("akita_black_bowl_1", target);
    let (offset, yaw) = match rim {
        Rim::PlusY => ([0.0, RIM_R, RIM_DZ], 0.0),
        Rim::PlusX => ([RIM_R, 0.0, RIM_DZ], FRAC_PI_2),
        Rim::MinusX => ([-RIM_R, 0.0, RIM_DZ], FRAC_PI_2),
        Rim::Angle(a) => ([RIM_R * a.cos(), RIM_R * a.sin(), RIM_DZ], a - FRAC_PI_2),
    };
    p.grasp_offset = offset;
    p.grasp_yaw = yaw;
    p.hover = 0.08;
    p.carry_z = carry_z;
    p.release_offset = [0.0, 0.0, release_dz];
    p.noise = PickNoise {
        grasp_xy: 0.003,
        grasp_z: 0.003,
        release_xy: 0.005,
        release_z: 0.005,
        height: 0.02,
        speed_spread: 0.3,
    };
    p
}

/// Bowl onto the plate (libero_spatial): release with the bowl's origin ~3 cm above the plate's.
fn bowl_on_plate(rim: Rim) -> Recipe {
    Recipe::PickPlace(bowl("plate_1", rim, 1.05, 0.03))
}

/// A libero_object grocery item into the basket: centre grasp at `grasp_dz` above the origin,
/// carried at eef z 0.30 (the basket is 0.15 m tall), released with the origin `release_h` above
/// the basket's origin.
fn basket(object: &str, grasp_dz: f64, release_h: f64) -> Recipe {
    let mut p = PickPlace::new(object, "basket_1");
    p.grasp_offset = [0.0, 0.0, grasp_dz];
    p.hover = 0.08;
    p.approach_z = 0.22;
    p.carry_z = 0.30;
    p.release_offset = [0.0, 0.0, release_h];
    p.clear_after_release = true;
    p.rise = 0.10;
    p.noise = PickNoise {
        grasp_xy: 0.003,
        grasp_z: 0.002,
        release_xy: 0.01,
        release_z: 0.01,
        height: 0.02,
        speed_spread: 0.3,
    };
    Recipe::PickPlace(p)
}

fn core_spatial_next_to_plate() -> Recipe {
    bowl_on_plate(Rim::PlusY)
}
fn core_spatial_next_to_cookie_box() -> Recipe {
    // The +y rim catches the cookie box's edge, the −y rim the cabinet, and the +x rim is at the
    // edge of the arm's reach (x ≈ 0.19): grasp the −x rim, fingers closing along x.
    bowl_on_plate(Rim::MinusX)
}
fn core_spatial_on_cookie_box() -> Recipe {
    bowl_on_plate(Rim::PlusY)
}
fn core_object_ketchup() -> Recipe {
    basket("ketchup_1", 0.03, 0.10)
}
fn core_object_alphabet_soup() -> Recipe {
    basket("alphabet_soup_1", 0.005, 0.09)
}
fn core_goal_push_plate() -> Recipe {
    let mut p = Push::new("plate_1", "main_table_stove_front_region");
    p.avoid = Some(("cream_cheese_1".to_string(), 0.12));
    Recipe::Push(p)
}
fn core_goal_bowl_on_cabinet() -> Recipe {
    Recipe::PickPlace(bowl("wooden_cabinet_1_top_side", Rim::PlusY, 1.25, 0.03))
}
fn core_goal_cheese_in_bowl() -> Recipe {
    let mut p = PickPlace::new("cream_cheese_1", "akita_black_bowl_1");
    p.grasp_offset = [0.0, 0.0, 0.003];
    p.hover = 0.08;
    p.carry_z = 1.06;
    p.release_offset = [0.0, 0.0, 0.07];
    p.noise = PickNoise {
        grasp_xy: 0.002,
        grasp_z: 0.001,
        release_xy: 0.005,
        release_z: 0.005,
        height: 0.02,
        speed_spread: 0.3,
    };
    Recipe::PickPlace(p)
}
fn core_goal_wine_on_cabinet() -> Recipe {
    let mut p = PickPlace::new("wine_bottle_1", "wooden_cabinet_1_top_side");
    p.grasp_offset = [0.0, 0.0, 0.12];
    p.hover = 0.08;
    p.carry_z = 1.35;
    p.release_offset = [0.0, 0.0, 0.02];
    p.noise = PickNoise {
        grasp_xy: 0.002,
        grasp_z: 0.005,
        release_xy: 0.005,
        release_z: 0.004,
        height: 0.02,
        speed_spread: 0.3,
    };
    Recipe::PickPlace(p)
}
fn core_goal_wine_on_rack() -> Recipe {
    Recipe::PickPlace(RackPlace::new("wine_bottle_1", "wine_rack_1_top_region").to_pick_place())
}

fn spatial_between_plate_and_ramekin() -> Recipe {
    bowl_on_plate(Rim::PlusY)
}
fn spatial_next_to_ramekin() -> Recipe {
    bowl_on_plate(Rim::PlusX)
}
fn spatial_table_center() -> Recipe {
    bowl_on_plate(Rim::PlusY)
}
fn spatial_on_ramekin() -> Recipe {
    bowl_on_plate(Rim::PlusY)
}
fn spatial_on_stove() -> Recipe {
    bowl_on_plate(Rim::PlusY)
}
fn spatial_on_cabinet() -> Recipe {
    Recipe::PickPlace(bowl("plate_1", Rim::PlusY, 1.25, 0.03))
}
fn spatial_in_top_drawer() -> Recipe {
    // The bowl sits in the open top drawer (its floor 0.3 cm below the bowl's origin, walls 6 cm
    // high, 2.6 cm from the rim at the front and 4.5 cm at the sides), which points along
    // ~63° in the world. A rim grasp from the front or the back leaves the fingers no room
    // against the walls (0 of 4 episodes at 63° and 90°); from the side at 153° they fit, 0.5 cm
    // higher than on the table, clear of the drawer floor: 16 of 26 from official init states
    // 0-25 (4 of 6 on 0-5, where the table's grasp height made 2 of 4 and 1 cm above it 2 of
    // 6). Below the 90 % of the other experts; pretrain.sh gives datagen 12 attempts per demo.
    let mut p = bowl("plate_1", Rim::Angle(153f64.to_radians()), 1.25, 0.03);
    p.grasp_offset[2] = RIM_DZ + 0.005;
    Recipe::PickPlace(p)
}

fn object_cream_cheese() -> Recipe {
    basket("cream_cheese_1", 0.003, 0.06)
}
fn object_salad_dressing() -> Recipe {
    basket("salad_dressing_1", 0.03, 0.10)
}
fn object_bbq_sauce() -> Recipe {
    basket("bbq_sauce_1", 0.01, 0.09)
}
fn object_tomato_sauce() -> Recipe {
    basket("tomato_sauce_1", 0.005, 0.09)
}
fn object_butter() -> Recipe {
    basket("butter_1", 0.003, 0.06)
}
fn object_milk() -> Recipe {
    basket("milk_1", 0.02, 0.085)
}
fn object_chocolate_pudding() -> Recipe {
    basket("chocolate_pudding_1", 0.003, 0.06)
}
fn object_orange_juice() -> Recipe {
    basket("orange_juice_1", 0.02, 0.085)
}

fn goal_open_middle_drawer() -> Recipe {
    Recipe::Drawer(DrawerPull::new("wooden_cabinet_1", "wooden_cabinet_1_middle_region", WOODEN_CABINET_MIDDLE_HANDLE))
}
fn goal_bowl_on_stove() -> Recipe {
    Recipe::PickPlace(bowl("flat_stove_1_cook_region", Rim::PlusY, 1.05, 0.03))
}
fn goal_top_drawer_bowl_inside() -> Recipe {
    // The bowl starts just in front of the top drawer's front panel, and the hand (its body
    // 21 cm long along the finger axis, 7 cm across, from 2.4 to 12.6 cm above the grip point)
    // cannot reach the bowl's rim past the panel of the opened drawer (measured: stuck at eef z
    // 0.947 under the panel, or on top of it on the way down, 2 of 6 episodes). So: first move
    // the bowl 7 cm toward -x and 5 cm toward +y (clear of the wine bottle and the cream
    // cheese), then pull the drawer open, then put the bowl into it.
    let mut stage = bowl("main_table_akita_black_bowl_region", Rim::PlusY, 0.99, 0.015);
    stage.release_offset = [-0.07, 0.05, 0.015];
    let mut d = DrawerPull::new("wooden_cabinet_1", "wooden_cabinet_1_top_region", WOODEN_CABINET_TOP_HANDLE);
    d.rise = 0.05;
    // The open drawer's floor is 2.7 cm below its region site: release the bowl's origin 1.2 cm
    // below the site, over the part of the drawer outside the cabinet.
    let place = bowl("wooden_cabinet_1_top_region", Rim::PlusY, 1.25, -0.012);
    Recipe::Chain(vec![Recipe::PickPlace(stage), Recipe::Drawer(d), Recipe::PickPlace(place)])
}
fn goal_turn_on_stove() -> Recipe {
    Recipe::Knob(KnobTurn::new("flat_stove_1"))
}
fn goal_bowl_on_plate() -> Recipe {
    bowl_on_plate(Rim::PlusY)
}

const fn e(suite: &'static str, task: &'static str, set: TaskSet, recipe: fn() -> Recipe) -> Entry {
    Entry { suite, task, set, recipe }
}

use TaskSet::{Core, Pretrain};

/// Every supported task, core first.
pub static ENTRIES: &[Entry] = &[
    e(
        "libero_spatial",
        "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate",
        Core,
        core_spatial_next_to_plate,
    ),
    e(
        "libero_spatial",
        "pick_up_the_black_bowl_next_to_the_cookie_box_and_place_it_on_the_plate",
        Core,
        core_spatial_next_to_cookie_box,
    ),
    e(
        "libero_spatial",
        "pick_up_the_black_bowl_on_the_cookie_box_and_place_it_on_the_plate",
        Core,
        core_spatial_on_cookie_box,
    ),
    e("libero_object", "pick_up_the_ketchup_and_place_it_in_the_basket", Core, core_object_ketchup),
    e("libero_object", "pick_up_the_alphabet_soup_and_place_it_in_the_basket", Core, core_object_alphabet_soup),
    e("libero_goal", "push_the_plate_to_the_front_of_the_stove", Core, core_goal_push_plate),
    e("libero_goal", "put_the_bowl_on_top_of_the_cabinet", Core, core_goal_bowl_on_cabinet),
    e("libero_goal", "put_the_cream_cheese_in_the_bowl", Core, core_goal_cheese_in_bowl),
    e("libero_goal", "put_the_wine_bottle_on_top_of_the_cabinet", Core, core_goal_wine_on_cabinet),
    e("libero_goal", "put_the_wine_bottle_on_the_rack", Core, core_goal_wine_on_rack),
    e(
        "libero_spatial",
        "pick_up_the_black_bowl_between_the_plate_and_the_ramekin_and_place_it_on_the_plate",
        Pretrain,
        spatial_between_plate_and_ramekin,
    ),
    e(
        "libero_spatial",
        "pick_up_the_black_bowl_next_to_the_ramekin_and_place_it_on_the_plate",
        Pretrain,
        spatial_next_to_ramekin,
    ),
    e(
        "libero_spatial",
        "pick_up_the_black_bowl_from_table_center_and_place_it_on_the_plate",
        Pretrain,
        spatial_table_center,
    ),
    e(
        "libero_spatial",
        "pick_up_the_black_bowl_on_the_ramekin_and_place_it_on_the_plate",
        Pretrain,
        spatial_on_ramekin,
    ),
    e("libero_spatial", "pick_up_the_black_bowl_on_the_stove_and_place_it_on_the_plate", Pretrain, spatial_on_stove),
    e(
        "libero_spatial",
        "pick_up_the_black_bowl_on_the_wooden_cabinet_and_place_it_on_the_plate",
        Pretrain,
        spatial_on_cabinet,
    ),
    e(
        "libero_spatial",
        "pick_up_the_black_bowl_in_the_top_drawer_of_the_wooden_cabinet_and_place_it_on_the_plate",
        Pretrain,
        spatial_in_top_drawer,
    ),
    e("libero_object", "pick_up_the_cream_cheese_and_place_it_in_the_basket", Pretrain, object_cream_cheese),
    e("libero_object", "pick_up_the_salad_dressing_and_place_it_in_the_basket", Pretrain, object_salad_dressing),
    e("libero_object", "pick_up_the_bbq_sauce_and_place_it_in_the_basket", Pretrain, object_bbq_sauce),
    e("libero_object", "pick_up_the_tomato_sauce_and_place_it_in_the_basket", Pretrain, object_tomato_sauce),
    e("libero_object", "pick_up_the_butter_and_place_it_in_the_basket", Pretrain, object_butter),
    e("libero_object", "pick_up_the_milk_and_place_it_in_the_basket", Pretrain, object_milk),
    e("libero_object", "pick_up_the_chocolate_pudding_and_place_it_in_the_basket", Pretrain, object_chocolate_pudding),
    e("libero_object", "pick_up_the_orange_juice_and_place_it_in_the_basket", Pretrain, object_orange_juice),
    e("libero_goal", "open_the_middle_drawer_of_the_cabinet", Pretrain, goal_open_middle_drawer),
    e("libero_goal", "put_the_bowl_on_the_stove", Pretrain, goal_bowl_on_stove),
    e("libero_goal", "open_the_top_drawer_and_put_the_bowl_inside", Pretrain, goal_top_drawer_bowl_inside),
    e("libero_goal", "turn_on_the_stove", Pretrain, goal_turn_on_stove),
    e("libero_goal", "put_the_bowl_on_the_plate", Pretrain, goal_bowl_on_plate),
];

/// The registry entry of a task, if it is supported.
pub fn find(suite: &str, task: &str) -> Option<&'static Entry> {
    ENTRIES.iter().find(|e| e.suite == suite && e.task == task)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ten_core_tasks_and_no_duplicates() {
        assert_eq!(ENTRIES.iter().filter(|e| e.set == Core).count(), 10);
        for (i, a) in ENTRIES.iter().enumerate() {
            for b in &ENTRIES[i + 1..] {
                assert!(!(a.suite == b.suite && a.task == b.task), "{}/{} listed twice", a.suite, a.task);
            }
        }
    }

    #[test]
    fn recipes_name_the_task_objects() {
        for e in ENTRIES {
            match (e.recipe)() {
                Recipe::PickPlace(p) => {
                    assert!(!p.object.is_empty() && !p.target.is_empty(), "{}", e.task);
                    assert!(p.carry_z > p.grasp_offset[2], "{}", e.task);
                }
                Recipe::Push(p) => assert!(!p.object.is_empty() && !p.region.is_empty(), "{}", e.task),
                Recipe::Drawer(d) => assert!(!d.cabinet.is_empty() && !d.drawer_site.is_empty(), "{}", e.task),
                Recipe::Knob(k) => assert!(!k.fixture.is_empty() && k.turn > 0.5, "{}", e.task),
                Recipe::Chain(steps) => assert!(steps.len() >= 2, "{}", e.task),
            }
        }
        assert!(find("libero_goal", "put_the_wine_bottle_on_the_rack").is_some());
        assert!(find("libero_goal", "turn_on_the_stove").is_some());
        assert!(find("libero_10", "KITCHEN_SCENE3_turn_on_the_stove_and_put_the_moka_pot_on_it").is_none());
    }
}
