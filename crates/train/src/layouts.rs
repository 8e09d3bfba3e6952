//! Object layouts for `vla datagen`'s refusal of look-alikes: a demo must not replay one of a
//! task's 50 official init states (held out for evaluation), so each sampled layout is compared,
//! object by object in the horizontal plane, with every official one.
use anyhow::Result;
use sim::Env;

/// Horizontal positions of every movable object in the current scene.
pub(super) fn object_xy(env: &mut dyn Env) -> Result<Vec<[f64; 2]>> {
    let names = env.info().movable_objects.clone();
    names.iter().map(|n| env.object_pose(n).map(|p| [p.pos[0], p.pos[1]]).map_err(Into::into)).collect()
}

/// Object layouts of the official init states, for refusing look-alikes.
pub(super) fn official_layouts(env: &mut dyn Env) -> Result<Vec<Vec<[f64; 2]>>> {
    let states = env.init_states()?;
    let mut out = Vec::with_capacity(states.len());
    for s in &states {
        env.set_state(s)?;
        out.push(object_xy(env)?);
    }
    Ok(out)
}

/// How close a layout comes to an official one: the minimum over official layouts (with the same
/// objects) of the largest per-object xy distance; infinity when none is comparable.
pub(super) fn distance_to_official(layout: &[[f64; 2]], official: &[Vec<[f64; 2]>]) -> f64 {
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
