//! Object layouts for refusing look-alikes of the official init states: a `vla datagen` demo and
//! a `vla select` episode must not replay one of a task's 50 official init states (held out for
//! the reported evaluation), so each sampled layout is compared, object by object in the
//! horizontal plane, with every official one.
use sim::{Env, Frames, Result};

/// A sampled layout whose movable objects all lie within this distance (m) of one official
/// init state's is a look-alike (`vla datagen --official-tolerance`; why 2 mm: cmd/datagen.rs).
pub const OFFICIAL_TOLERANCE_M: f64 = 0.002;

/// Horizontal positions of the movable objects, one layout.
pub type Layout = Vec<[f64; 2]>;

/// Horizontal positions of every movable object in the current scene.
pub fn object_xy(env: &mut dyn Env) -> Result<Layout> {
    let names = env.info().movable_objects.clone();
    names.iter().map(|n| env.object_pose(n).map(|p| [p.pos[0], p.pos[1]])).collect()
}

/// Object layouts of the official init states, for refusing look-alikes.
pub fn official_layouts(env: &mut dyn Env) -> Result<Vec<Layout>> {
    let states = env.init_states()?;
    let mut out = Vec::with_capacity(states.len());
    for s in &states {
        env.set_state_with(s, Frames::Skip)?;
        out.push(object_xy(env)?);
    }
    Ok(out)
}

/// How close a layout comes to an official one: the minimum over official layouts (with the same
/// objects) of the largest per-object xy distance; infinity when none is comparable.
pub fn distance_to_official(layout: &[[f64; 2]], official: &[Layout]) -> f64 {
    official
        .iter()
        .filter(|o| o.len() == layout.len())
        .map(|o| o.iter().zip(layout).map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1])).fold(0.0, f64::max))
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::distance_to_official;

    #[test]
    fn distance_to_official_is_the_worst_object_of_the_closest_layout() {
        let official = vec![vec![[0.0, 0.0], [1.0, 1.0]], vec![[0.1, 0.0], [1.0, 1.003]]];
        // Closest layout is the second one: its worst object is 3 mm away.
        assert!((distance_to_official(&[[0.1, 0.0], [1.0, 1.0]], &official) - 0.003).abs() < 1e-12);
        assert_eq!(distance_to_official(&[[0.0, 0.0], [1.0, 1.0]], &official), 0.0);
        // One object far away makes the layout far, however close the others are.
        assert!(distance_to_official(&[[0.0, 0.0], [1.5, 1.0]], &official) > 0.4);
        // Layouts with other objects are not comparable.
        assert_eq!(distance_to_official(&[[0.0, 0.0]], &official), f64::INFINITY);
        assert_eq!(distance_to_official(&[[0.0, 0.0]], &[]), f64::INFINITY);
    }
}
