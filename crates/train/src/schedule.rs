//! Learning-rate schedules as pure functions of the step: linear warm-up then cosine decay to
//! `min_lr`, or constant (the paper fine-tunes with a constant 1e-5).
use crate::config::{OptimSection, Schedule};

/// Learning rate for optimizer step `step` (0-based) of `total`.
pub fn lr_at(o: &OptimSection, step: usize, total: usize) -> f64 {
    if o.warmup_steps > 0 && step < o.warmup_steps {
        return o.lr * (step + 1) as f64 / o.warmup_steps as f64;
    }
    match o.schedule {
        Schedule::Constant => o.lr,
        Schedule::Cosine => {
            let span = total.saturating_sub(o.warmup_steps).max(1) as f64;
            let t = ((step.saturating_sub(o.warmup_steps)) as f64 / span).min(1.0);
            o.min_lr + 0.5 * (o.lr - o.min_lr) * (1.0 + (std::f64::consts::PI * t).cos())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warmup_then_cosine() {
        let o =
            OptimSection { lr: 1.0, min_lr: 0.1, warmup_steps: 10, schedule: Schedule::Cosine, ..Default::default() };
        assert!((lr_at(&o, 0, 110) - 0.1).abs() < 1e-12);
        assert!((lr_at(&o, 9, 110) - 1.0).abs() < 1e-12);
        assert!((lr_at(&o, 10, 110) - 1.0).abs() < 1e-12);
        assert!((lr_at(&o, 60, 110) - 0.55).abs() < 1e-12);
        assert!((lr_at(&o, 110, 110) - 0.1).abs() < 1e-12);
        assert!((lr_at(&o, 500, 110) - 0.1).abs() < 1e-12);
        for s in 10..110 {
            assert!(lr_at(&o, s + 1, 110) <= lr_at(&o, s, 110) + 1e-15);
        }
    }

    #[test]
    fn constant_is_constant_after_warmup() {
        let o = OptimSection { lr: 1e-5, warmup_steps: 0, schedule: Schedule::Constant, ..Default::default() };
        for s in [0, 1, 100, 10_000] {
            assert_eq!(lr_at(&o, s, 100), 1e-5);
        }
    }
}
