//! robosuite's observable sampling clocks (`Observable.update`), replayed in Rust.
//!
//! robosuite calls every observable's `update(model_timestep)` after each substep; an observable
//! samples its sensor at the first substep after its clock wrapped (not at the end of the control
//! step), so which physics state an observation shows depends on the clock's float history. The
//! Rust loop advances the same clocks with the same float operations and asks Python to sample
//! exactly the observables robosuite would have sampled, at the same substep, in the same order.

/// One observable's clock, as robosuite keeps it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clock {
    pub enabled: bool,
    /// `_time_since_last_sample`.
    pub time: f64,
    /// `_sampled`.
    pub sampled: bool,
    /// `_sampling_timestep`.
    pub period: f64,
    /// `_current_delay`.
    pub delay: f64,
}

impl Clock {
    /// Advances by one substep of `dt`; true when the observable samples its sensor during it.
    /// The caller sets the new delay (`_delayer()`) after a sample.
    pub fn tick(&mut self, dt: f64) -> bool {
        if !self.enabled {
            return false;
        }
        self.time += dt;
        let mut sample = false;
        if !self.sampled && self.period - self.delay >= self.time {
            sample = true;
            self.sampled = true;
        }
        if self.time >= self.period {
            // robosuite samples here too (with a warning) when the window was missed.
            sample |= !self.sampled;
            // Python's float `%` with a positive divisor: fmod, then the divisor's sign.
            let r = self.time % self.period;
            self.time = if r < 0.0 { r + self.period } else { r };
            self.sampled = false;
        }
        sample
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_once_per_period_right_after_the_wrap() {
        let mut c = Clock { enabled: true, time: 0.0, sampled: false, period: 0.05, delay: 0.0 };
        let mut at = Vec::new();
        for i in 0..100 {
            if c.tick(0.002) {
                at.push(i);
            }
        }
        // Four periods of 25 substeps: one sample in each, at the first substep after a wrap.
        assert_eq!(at.len(), 4, "{at:?}");
        assert_eq!(at[0], 0);
        for w in at.windows(2) {
            assert!((24..=26).contains(&(w[1] - w[0])), "{at:?}");
        }
    }

    #[test]
    fn a_disabled_clock_stands_still() {
        let mut c = Clock { enabled: false, time: 0.01, sampled: true, period: 0.05, delay: 0.0 };
        assert!(!c.tick(0.002));
        assert_eq!(c.time, 0.01);
    }

    #[test]
    fn a_missed_window_still_samples_at_the_wrap() {
        // A delay longer than the period: the first branch never fires, the wrap samples.
        let mut c = Clock { enabled: true, time: 0.049, sampled: false, period: 0.05, delay: 0.06 };
        assert!(c.tick(0.002));
        assert!(!c.sampled);
        assert!((c.time - 0.001).abs() < 1e-12);
    }
}
