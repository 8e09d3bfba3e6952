//! DART-style noise injection for the scripted experts (Laskey et al. 2017, "DART: Noise
//! Injection for Robust Imitation Learning").
//!
//! A policy trained on clean expert demos never sees a state off the expert's path, so once it
//! is a few centimetres off (measured: a trained T1 policy descends 3 cm beside the bowl's rim
//! and pushes on it for 300 steps, never closing the gripper) nothing in its data says how to
//! get back. With DART the simulator executes the expert's action plus noise while the demo
//! records the expert's own (clean) action as the label: the expert is closed loop, so the next
//! frames show it correcting from wherever the noise pushed the arm, and those corrections are
//! what the policy learns.
//!
//! The noise is Gaussian on the three translation components only, scaled by phase: full in free
//! space (approach, hover, lift, carry, ...), a quarter where the hand closes in on a grasp or a
//! placement (descend, lower, insert) or pushes, pulls or turns something (push-x, push-y, pull,
//! turn), none while the gripper opens or closes. Rotation and the gripper are never perturbed. Pure functions over a caller-owned random source.
use rand::Rng;
use rand_distr::StandardNormal;

/// How much of the noise a phase gets (0 = none).
pub fn phase_scale(phase: &str) -> f64 {
    match phase {
        "close" | "open" | "done" => 0.0,
        // In contact the noise moves the object too, and the expert's next waypoint follows it:
        // at full noise T6 left the plate 10-20 cm short in 10+ rollouts in a row.
        // Likewise while the fingers close in on a drawer handle, pull it or turn the stove knob.
        "descend" | "lower" | "push-x" | "push-y" | "insert" | "pull" | "turn" => 0.25,
        _ => 1.0,
    }
}

/// The action to execute: `label` with Gaussian noise of standard deviation `sigma` (action
/// units; 1 unit = 5 cm per step) times [`phase_scale`] on each translation component, clipped
/// to [-1, 1]. `sigma = 0` returns `label` unchanged and draws nothing.
pub fn perturb(label: [f32; 7], phase: &str, sigma: f64, rng: &mut impl Rng) -> [f32; 7] {
    let s = sigma * phase_scale(phase);
    if s <= 0.0 {
        return label;
    }
    let mut a = label;
    for v in a.iter_mut().take(3) {
        let n: f64 = rng.sample(StandardNormal);
        *v = (f64::from(*v) + s * n).clamp(-1.0, 1.0) as f32;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn zero_sigma_and_gripper_phases_leave_the_action_alone() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let a = [0.3, -0.2, 0.1, 0.01, 0.02, 0.03, -1.0];
        assert_eq!(perturb(a, "approach", 0.0, &mut rng), a);
        assert_eq!(perturb(a, "close", 0.5, &mut rng), a);
        assert_eq!(perturb(a, "open", 0.5, &mut rng), a);
    }

    #[test]
    fn contact_phases_get_a_quarter_of_the_noise() {
        for p in ["descend", "lower", "push-x", "push-y"] {
            assert_eq!(phase_scale(p), 0.25, "{p}");
        }
        assert_eq!(phase_scale("approach"), 1.0);
    }

    #[test]
    fn noise_moves_translation_only_with_the_phase_scale() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let a = [0.0, 0.0, 0.0, 0.01, 0.02, 0.03, 1.0];
        let n = 4000;
        let (mut free, mut fine) = (0.0, 0.0);
        for _ in 0..n {
            let p = perturb(a, "approach", 0.2, &mut rng);
            assert_eq!(&p[3..], &a[3..]);
            free += f64::from(p[0]).powi(2);
            fine += f64::from(perturb(a, "descend", 0.2, &mut rng)[1]).powi(2);
        }
        let (sd_free, sd_fine) = ((free / n as f64).sqrt(), (fine / n as f64).sqrt());
        assert!((sd_free - 0.2).abs() < 0.01, "{sd_free}");
        assert!((sd_fine - 0.05).abs() < 0.003, "{sd_fine}");
    }

    #[test]
    fn perturbed_actions_stay_in_range() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..1000 {
            let p = perturb([0.99, -0.99, 0.0, 0.0, 0.0, 0.0, -1.0], "carry", 0.8, &mut rng);
            assert!(p.iter().all(|v| (-1.0..=1.0).contains(v)), "{p:?}");
        }
    }
}
