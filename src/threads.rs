//! Thread counts, fixed once per process, and work spread over candle's own threads.
//!
//! candle asks for its thread count on every matrix product (`candle_core::utils::get_num_threads`),
//! and unless `RAYON_NUM_THREADS` is set, on a Linux machine whose cores are all alike it
//! answers by parsing `/proc/cpuinfo` (`num_cpus::get_physical`) each time: 7% of a
//! relocalization fusion's training epoch on the 2-core development machine went to the kernel
//! printing that file. [`pin_thread_counts`] asks once and writes the answer into the
//! variable, with every count as it would have been.

/// Pins candle's thread count to the value it would compute (by setting `RAYON_NUM_THREADS`,
/// when unset) and starts rayon's global pool with its own default size (all logical CPUs), so
/// neither changes. Call it first thing in `main`, before any thread starts; a no-op when the
/// variable is set (a global pool already running keeps its size).
pub fn pin_thread_counts() {
    if std::env::var_os("RAYON_NUM_THREADS").is_some() {
        return;
    }
    let candle_threads = candle_core::utils::get_num_threads();
    let rayon_threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    // SAFETY: called before any other thread exists (see above), so nothing reads the
    // environment concurrently.
    unsafe { std::env::set_var("RAYON_NUM_THREADS", candle_threads.to_string()) };
    // Already built (a caller that started rayon first) is fine: its size stays what it was.
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(rayon_threads)
        .build_global();
}

/// Runs `f` on each item, spread over candle's own CPU threads (its barrier pool, which runs
/// candle's element-wise ops): a training step then keeps one set of busy threads instead of
/// candle's and rayon's competing for the cores. Items are handed out in any order; each runs
/// once, on one thread.
pub fn on_candle_threads<T: Send>(items: Vec<T>, f: impl Fn(T) + Sync) {
    let slots: Vec<std::sync::Mutex<Option<T>>> = items
        .into_iter()
        .map(|t| std::sync::Mutex::new(Some(t)))
        .collect();
    candle_core::utils::barrier_pool().execute_chunked(slots.len(), |range| {
        for slot in &slots[range] {
            // Every item runs: a poisoned slot (a panic elsewhere) still gives its item.
            let item = slot
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .take();
            if let Some(item) = item {
                f(item);
            }
        }
    });
}
