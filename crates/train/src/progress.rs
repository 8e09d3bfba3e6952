//! Progress as log lines, beside the indicatif bars: a long job started with `nohup ... > log`
//! has no terminal, so its bar never reaches the log. [`Progress`] logs one `tracing` line every
//! few items (and at the last) with the rate and the time left, measured over this run's items
//! only (items finished by an earlier, resumed run are counted as done but not as speed).
use std::time::{Duration, Instant};

/// Counts finished items of `total` and logs every `every`-th one.
#[derive(Debug)]
pub struct Progress {
    what: &'static str,
    unit: &'static str,
    total: usize,
    done: usize,
    new: usize,
    every: usize,
    started: Instant,
}

impl Progress {
    /// `done_already` of `total` were finished before this run started.
    pub fn new(what: &'static str, unit: &'static str, done_already: usize, total: usize, every: usize) -> Self {
        Self { what, unit, total, done: done_already, new: 0, every: every.max(1), started: Instant::now() }
    }

    /// One more item finished; logs a line (and returns it) every `every` items of this run and
    /// at the last one.
    pub fn inc(&mut self) -> Option<String> {
        self.done += 1;
        self.new += 1;
        if !self.new.is_multiple_of(self.every) && self.done != self.total {
            return None;
        }
        let l = line(self.what, self.unit, self.done, self.total, self.new, self.started.elapsed());
        tracing::info!("{l}");
        Some(l)
    }
}

/// `"datagen: 170/435 demos (39 %), 190.0 demos/h, 1h23m left"`: the rate over the `new` items
/// this run finished in `elapsed`, and the time the remaining items take at that rate.
pub fn line(what: &str, unit: &str, done: usize, total: usize, new: usize, elapsed: Duration) -> String {
    let pct = if total == 0 { 100.0 } else { 100.0 * done as f64 / total as f64 };
    let mut s = format!("{what}: {done}/{total} {unit} ({pct:.0} %)");
    let secs = elapsed.as_secs_f64();
    if new > 0 && secs > 0.0 {
        let per_h = new as f64 * 3600.0 / secs;
        let left = total.saturating_sub(done) as f64 / per_h * 3600.0;
        s += &format!(", {per_h:.1} {unit}/h, {} left", hm(left));
    }
    s
}

/// Whole minutes as `"1h23m"` / `"7m"`; under a minute `"<1m"`.
fn hm(secs: f64) -> String {
    let m = (secs / 60.0).round() as u64;
    match m {
        0 => "<1m".into(),
        m if m < 60 => format!("{m}m"),
        m => format!("{}h{:02}m", m / 60, m % 60),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rate_counts_this_runs_items_only() {
        // 154 done before, 20 more in 6 minutes: 200/h, 261 left = 1h18m.
        let l = line("datagen", "demos", 174, 435, 20, Duration::from_secs(360));
        assert_eq!(l, "datagen: 174/435 demos (40 %), 200.0 demos/h, 1h18m left");
        // Nothing new yet: no rate.
        assert_eq!(line("datagen", "demos", 154, 435, 0, Duration::from_secs(5)), "datagen: 154/435 demos (35 %)");
        // The last item: nothing left.
        assert_eq!(
            line("eval", "episodes", 10, 10, 10, Duration::from_secs(60)),
            "eval: 10/10 episodes (100 %), 600.0 episodes/h, <1m left"
        );
        assert_eq!(hm(7.0 * 60.0), "7m");
        assert_eq!(hm(3600.0 * 2.0 + 5.0 * 60.0), "2h05m");
    }

    #[test]
    fn a_line_every_n_items_and_at_the_last() {
        // 3 of 8 done before: this run's 2nd and 4th items, and the 5th (the last of all).
        let mut p = Progress::new("datagen", "demos", 3, 8, 2);
        let logged: Vec<bool> = (0..5).map(|_| p.inc().is_some()).collect();
        assert_eq!(logged, [false, true, false, true, true]);
        assert_eq!((p.done, p.new), (8, 5));
        assert_eq!(Progress::new("x", "y", 0, 1, 0).every, 1, "every 0 means every item");
    }
}
