//! Thread setup for programs that run the model. Call `configure_threads` once at start-up,
//! before any other thread exists.
//!
//! Why: candle-core 0.11 asks for the thread count on every matmul, and when `RAYON_NUM_THREADS`
//! is unset that query re-reads and parses /proc/cpuinfo (num_cpus::get_physical) each time —
//! measured at ~30% of batch-1 inference time here. Setting the variable makes it a cheap lookup.
//! Candle's elementwise ops also run on their own spinning "barrier pool" (CANDLE_NUM_THREADS - 1
//! extra threads) next to rayon's pool; `candle_elementwise_threads = Some(1)` keeps them on the
//! calling thread, which avoids oversubscribing the two cores (measured: training 80-110 vs
//! 48-77 samples/s with the barrier pool, under load from other jobs).
//!
//! `in_pool` runs a closure on a rayon worker thread: nested parallel loops then start without
//! waking a sleeping worker and blocking the caller on a futex, which in this VM costs tens of
//! microseconds per op (batch-1 inference 2.4-3.4 ms inside vs 4.3-4.8 ms outside the pool).
//! `Vla::predict` uses it; training loops should wrap each step (loss, backward, optimizer step).

/// Sets `RAYON_NUM_THREADS` (to `threads`, else its current value, else the number of CPUs),
/// optionally `CANDLE_NUM_THREADS`, and builds rayon's global pool. Returns the thread count.
pub fn configure_threads(threads: Option<usize>, candle_elementwise_threads: Option<usize>) -> usize {
    let n = threads
        .or_else(|| std::env::var("RAYON_NUM_THREADS").ok().and_then(|s| s.parse().ok()))
        .filter(|&n| n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    std::env::set_var("RAYON_NUM_THREADS", n.to_string());
    if let Some(c) = candle_elementwise_threads.filter(|&c| c > 0) {
        std::env::set_var("CANDLE_NUM_THREADS", c.to_string());
    }
    if rayon::ThreadPoolBuilder::new().num_threads(n).build_global().is_err() {
        tracing::debug!("rayon global pool already initialised");
    }
    rayon::current_num_threads()
}

/// Runs `f` on a worker of rayon's global pool (inline if already on one).
pub fn in_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    rayon::scope(|_| f())
}
