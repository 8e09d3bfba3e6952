//! Tests that drive the real LIBERO simulator through the bridge (they need scripts/setup.sh).
use sim::{Env, EnvOptions, LocalEnv, Reset, SimError};

const CORE: [(&str, &str); 10] = [
    ("libero_spatial", "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate"),
    ("libero_spatial", "pick_up_the_black_bowl_next_to_the_cookie_box_and_place_it_on_the_plate"),
    ("libero_spatial", "pick_up_the_black_bowl_on_the_cookie_box_and_place_it_on_the_plate"),
    ("libero_object", "pick_up_the_ketchup_and_place_it_in_the_basket"),
    ("libero_object", "pick_up_the_alphabet_soup_and_place_it_in_the_basket"),
    ("libero_goal", "push_the_plate_to_the_front_of_the_stove"),
    ("libero_goal", "put_the_bowl_on_top_of_the_cabinet"),
    ("libero_goal", "put_the_cream_cheese_in_the_bowl"),
    ("libero_goal", "put_the_wine_bottle_on_top_of_the_cabinet"),
    ("libero_goal", "put_the_wine_bottle_on_the_rack"),
];

const NOOP: [f32; 7] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];

use test_support::venv;

/// The tests of this file share one embedded interpreter, and with it numpy's global RNG, which
/// every reset draws from (LIBERO places fixtures and sampled layouts with it; the bridge seeds it
/// from the state first). Side by side, one test's reset could draw between another's seed and its
/// draws and move that test's fixtures (seen: 580 of 4,096 pixels of an init state differing),
/// so each test holds this lock. Eval and datagen workers are one scene per process: unaffected.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// 64 px, fast render; checks first that the venv is there.
fn fast() -> EnvOptions {
    venv::require();
    EnvOptions { image_size: 64, fast_render: true, ..Default::default() }
}

fn row_mean(img: &[u8], size: usize, rows: std::ops::Range<usize>) -> f64 {
    let n = rows.len() * size * 3;
    let s: u64 = rows.flat_map(|r| img[r * size * 3..(r + 1) * size * 3].iter()).map(|&v| u64::from(v)).sum();
    s as f64 / n as f64
}

/// `img` (`size` x `size` x 3) turned by 180 degrees: both axes flipped.
fn flipped_both_axes(img: &[u8], size: usize) -> Vec<u8> {
    let mut out = vec![0u8; img.len()];
    for r in 0..size {
        for c in 0..size {
            let src = ((size - 1 - r) * size + (size - 1 - c)) * 3;
            let dst = (r * size + c) * 3;
            out[dst..dst + 3].copy_from_slice(&img[src..src + 3]);
        }
    }
    out
}

fn mean_abs_diff(a: &[u8], b: &[u8]) -> f64 {
    a.iter().zip(b).map(|(&x, &y)| f64::from(x.abs_diff(y))).sum::<f64>() / a.len() as f64
}

/// robosuite's own agentview frame of `state`, as its renderer returns it (no flip): a second
/// scene of the same task and options, set to `state` through LIBERO's `set_init_state`, its
/// observation read before the bridge packs it.
fn raw_renderer_frame(suite: &str, task: &str, opts: &EnvOptions, state: &[f64]) -> Vec<u8> {
    use pyo3::prelude::*;
    use pyo3::types::PyDict;
    sim::python::with_bridge(|py, m| {
        let run = || -> PyResult<Vec<u8>> {
            let kw = PyDict::new(py);
            kw.set_item("image_size", opts.image_size)?;
            kw.set_item("fast_render", opts.fast_render)?;
            let b = m.getattr("Bridge")?.call((suite, task), Some(&kw))?;
            b.call_method1("set_state", (state.to_vec(),))?;
            let raw = b.getattr("_last_obs")?.get_item("agentview_image")?;
            let bytes: Vec<u8> =
                py.import("numpy")?.call_method1("ascontiguousarray", (raw,))?.call_method0("tobytes")?.extract()?;
            b.call_method0("close")?;
            Ok(bytes)
        };
        sim::python::ctx(py, run(), "the raw renderer frame")
    })
    .unwrap()
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn libero_core_tasks_open_reset_step_and_measure_the_primary_object() {
    let _serial = serial();
    for (suite, task) in CORE {
        let mut env = LocalEnv::open(suite, task, &fast()).unwrap_or_else(|e| panic!("{suite}/{task}: {e}"));
        assert_eq!(env.info().num_init_states, 50, "{task}");
        assert!(env.info().primary_object().is_some(), "{task}: no object of interest");
        let first = env.reset(&Reset::Init(0)).unwrap();
        let mut last = first.clone();
        for _ in 0..20 {
            last = env.step(&NOOP).unwrap().obs;
        }
        let img = &last.agentview;
        assert_eq!(img.len(), 64 * 64 * 3);
        let (lo, hi) = (img.iter().min().copied().unwrap_or(0), img.iter().max().copied().unwrap_or(0));
        assert!(hi - lo > 50, "{task}: image nearly constant ({lo}..{hi})");
        // Upright: in LIBERO's agentview the table (bright) fills the bottom of the frame and the
        // far wall / floor the top, so the bottom rows are brighter than the top rows.
        let (top, bottom) = (row_mean(img, 64, 0..8), row_mean(img, 64, 56..64));
        assert!(bottom > top, "{task}: image looks upside down (top {top:.1}, bottom {bottom:.1})");
        assert!(!env.check_success().unwrap(), "{task}: success after no-ops");
        assert_eq!(env.get_state().unwrap().len(), env.init_states().unwrap()[0].len());
        // The primary object's collision box (the approach rule's vicinity): around its origin
        // horizontally, 1-20 cm tall, and the objects' known sizes.
        let obj = env.info().primary_object().unwrap_or_default().to_string();
        let x = env.object_extent(&obj).unwrap();
        let size: Vec<f64> = (0..3).map(|i| x.hi[i] - x.lo[i]).collect();
        assert!((0..2).all(|i| x.lo[i] < 0.0 && x.hi[i] > 0.0), "{task}: {obj} box {x:?}");
        assert!(size.iter().all(|s| (0.01..0.2).contains(s)), "{task}: {obj} box {x:?}");
        match obj.as_str() {
            "cream_cheese_1" => assert!(size[2] < 0.03, "{x:?}"),
            "wine_bottle_1" => assert!(size[2] > 0.12 && size[0] < 0.06, "{x:?}"),
            "akita_black_bowl_1" => assert!(size[0] > 0.09 && size[2] < 0.07, "{x:?}"),
            _ => {}
        }
        assert!(env.object_extent("no_such_object").is_err());
    }
}

/// The bridge's frames are robosuite's renderer output turned upright (both axes flipped), not a
/// copy of it: compared with the raw frame of the same state rendered by a second scene.
#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn frames_are_the_raw_renderer_output_flipped_in_both_axes() {
    let _serial = serial();
    let (suite, task) = CORE[0];
    let opts = fast();
    let (img, state) = {
        let mut env = LocalEnv::open(suite, task, &opts).unwrap();
        env.reset(&Reset::Init(0)).unwrap();
        let img = env.step(&NOOP).unwrap().obs.agentview;
        (img, env.get_state().unwrap())
    };
    let raw = raw_renderer_frame(suite, task, &opts, &state);
    assert_eq!(raw.len(), img.len());
    let (upright, as_is) = (mean_abs_diff(&img, &flipped_both_axes(&raw, 64)), mean_abs_diff(&img, &raw));
    // The second scene renders the same state a few levels apart (mean 5 of 255 seen), so the
    // check is which orientation of the raw frame the bridge frame is: the flipped one, by far.
    assert!(
        upright < 10.0 && as_is > 3.0 * upright,
        "the bridge frame is not the raw frame flipped: mean difference {upright:.2} flipped, {as_is:.2} as rendered"
    );
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn commanding_plus_x_moves_the_end_effector_in_plus_x() {
    let _serial = serial();
    let (suite, task) = CORE[0];
    let mut env = LocalEnv::open(suite, task, &fast()).unwrap();
    let start = env.reset(&Reset::Init(0)).unwrap().ee_pos;
    let mut end = start;
    for _ in 0..10 {
        end = env.step(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]).unwrap().obs.ee_pos;
    }
    let (dx, dy, dz) = (end[0] - start[0], end[1] - start[1], end[2] - start[2]);
    assert!(dx > 0.05, "ee moved only {dx:.4} m in x");
    assert!(dy.abs() < dx / 3.0 && dz.abs() < dx / 3.0, "motion not along x: {dx:.3} {dy:.3} {dz:.3}");
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn sampled_layouts_are_seeded_and_differ_from_official_init_states() {
    let _serial = serial();
    let (suite, task) = CORE[3];
    let mut env = LocalEnv::open(suite, task, &fast()).unwrap();
    let dist = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    env.reset(&Reset::Sampled(7)).unwrap();
    let a = env.get_state().unwrap();
    env.reset(&Reset::Sampled(8)).unwrap();
    let b = env.get_state().unwrap();
    env.reset(&Reset::Sampled(7)).unwrap();
    let c = env.get_state().unwrap();
    assert!(dist(&a[1..], &c[1..]) < 1e-9, "same seed, different layout");
    assert!(dist(&a[1..], &b[1..]) > 1e-3, "different seeds, same layout");
    let official = env.init_states().unwrap();
    let nearest = official.iter().map(|o| dist(&o[1..], &a[1..])).fold(f64::INFINITY, f64::min);
    assert!(nearest > 1e-3, "a sampled layout equals an official init state");
    // Round trip of the flattened state, value by value, into a scene in another layout.
    env.reset(&Reset::Sampled(8)).unwrap();
    env.set_state(&a).unwrap();
    let back = env.get_state().unwrap();
    assert_eq!(a.len(), back.len());
    let worst = dist(&a, &back);
    assert!(worst < 1e-9, "set_state then get_state moved the state by {worst:e}");
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn bad_input_gives_clear_errors() {
    let _serial = serial();
    let err = LocalEnv::open("libero_spatial", "no_such_task", &fast()).err().expect("unknown task accepted");
    assert!(matches!(err, SimError::Invalid(_)), "{err}");
    assert!(err.to_string().contains("no_such_task"), "{err}");
    let err = LocalEnv::open("libero_nope", "x", &fast()).err().expect("unknown suite accepted");
    assert!(err.to_string().contains("libero_nope"), "{err}");

    let (suite, task) = CORE[0];
    let mut env = LocalEnv::open(suite, task, &fast()).unwrap();
    let err = env.reset(&Reset::Init(50)).unwrap_err();
    assert!(err.to_string().contains("50"), "{err}");
    env.reset(&Reset::Init(0)).unwrap();
    let err = env.step(&[0.0; 6]).unwrap_err();
    assert!(err.to_string().contains("6 values"), "{err}");
    let err = env.step(&[0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0, -1.0]).unwrap_err();
    assert!(err.to_string().contains("finite"), "{err}");
    let err = env.reset(&Reset::State(vec![0.0; 5])).unwrap_err();
    assert!(err.to_string().contains("length 5"), "{err}");
    let err = env.object_pose("no_such_object").unwrap_err();
    assert!(err.to_string().contains("no_such_object"), "{err}");
    // The environment still works after all that.
    env.step(&NOOP).unwrap();
}

/// An official init state gives the same scene whatever the process did before: the fixtures
/// (T8's cabinet, stove and rack have no free joint, so they are outside the flattened state) are
/// re-placed from numpy's RNG on every reset, which the bridge seeds from the state. Without it
/// the same init state showed fixtures up to 1.7 cm apart after a sampled reset in between.
#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn an_official_init_state_looks_the_same_after_any_history() {
    let _serial = serial();
    let (suite, task) = CORE[7];
    let mut env = LocalEnv::open(suite, task, &fast()).unwrap();
    let first = env.reset(&Reset::Init(3)).unwrap();
    env.reset(&Reset::Sampled(11)).unwrap();
    env.reset(&Reset::Init(4)).unwrap();
    let again = env.reset(&Reset::Init(3)).unwrap();
    let differing = first.agentview.chunks(3).zip(again.agentview.chunks(3)).filter(|(a, b)| a != b).count();
    assert_eq!(differing, 0, "{task}: init state 3 rendered {differing} different pixels after other resets");
    assert_eq!(first.ee_pos, again.ee_pos);
}

/// A sampled layout is a function of its seed alone, after any history, and the same after a soft
/// reset (fast render) as after LIBERO's hard reset (`reference_render`).
/// LIBERO places the objects that stand on regions from site positions computed before it
/// re-places the fixtures; a soft reset (the kept scene) kept the previous reset's fixtures, so on
/// T3 the same seed put an object up to 1.1 cm apart depending on the reset before it (and APA
/// could not re-run 21 of 45 DART demos). The bridge restores the fixtures' XML poses first.
/// Measured: 5.1e-3 with the old bridge, exactly 0 with the fix; the bar is 1e-9.
#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn a_sampled_layout_is_the_same_after_any_history_and_in_both_render_modes() {
    let _serial = serial();
    let (suite, task) = CORE[2];
    let mut fast = LocalEnv::open(suite, task, &fast()).unwrap();
    fast.reset(&Reset::Sampled(5)).unwrap();
    let first = fast.get_state().unwrap();
    for other in [Reset::Sampled(9), Reset::Init(3), Reset::Sampled(123)] {
        fast.reset(&other).unwrap();
        fast.reset(&Reset::Sampled(5)).unwrap();
        let again = fast.get_state().unwrap();
        let moved = first.iter().zip(&again).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(moved < 1e-9, "{task}: seed 5's layout moved by {moved:.3e} after {other:?}");
    }
    drop(fast);
    let opts = EnvOptions { image_size: 64, fast_render: false, reference_render: true, ..Default::default() };
    let mut default = LocalEnv::open(suite, task, &opts).unwrap();
    default.reset(&Reset::Sampled(5)).unwrap();
    let hard = default.get_state().unwrap();
    let apart = first.iter().zip(&hard).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(apart < 1e-9, "{task}: seed 5's layout differs by {apart:.3e} between the render modes");
}

/// LIBERO's hard reset (`reference_render`: the sim and its render context rebuilt on every reset)
/// with scenes opened one after another in one process: every frame is a real, upright picture,
/// and an init state draws the same pixels on its second reset. robosuite used to free a replaced
/// render context whenever the garbage collector got to it, deleting GL objects by id in the next
/// scene's context: frames came out black (mean ~1 of 255) after a hard reset, and a scene opened
/// after another could draw into a deleted framebuffer (seen in CI: a T2 frame upside down).
#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn default_render_frames_stay_real_across_hard_resets_and_scenes() {
    let _serial = serial();
    venv::require();
    // LIBERO's own hard reset (the default mode keeps its scene, `tests/render_profiles.rs`).
    let opts = EnvOptions { image_size: 64, fast_render: false, reference_render: true, ..Default::default() };
    for (suite, task) in [CORE[0], CORE[1], CORE[0]] {
        let mut env = LocalEnv::open(suite, task, &opts).unwrap_or_else(|e| panic!("{task}: {e}"));
        let first = env.reset(&Reset::Init(0)).unwrap().agentview;
        env.reset(&Reset::Sampled(5)).unwrap();
        let again = env.reset(&Reset::Init(0)).unwrap().agentview;
        for img in [&first, &again] {
            let mean = row_mean(img, 64, 0..64);
            let (top, bottom) = (row_mean(img, 64, 0..8), row_mean(img, 64, 56..64));
            assert!(mean > 50.0, "{task}: frame nearly black after a hard reset (mean {mean:.1})");
            assert!(bottom > top, "{task}: frame looks upside down (top {top:.1}, bottom {bottom:.1})");
        }
        let differing = first.chunks(3).zip(again.chunks(3)).filter(|(a, b)| a != b).count();
        assert_eq!(differing, 0, "{task}: init state 0 drew {differing} different pixels on its second hard reset");
    }
}
