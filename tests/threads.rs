//! `threads::pin_thread_counts` keeps every thread count as it was and pins candle's, so that
//! candle stops re-deriving it. Runs as its own process (no test harness, no other threads):
//! the function sets an environment variable.

fn main() {
    if std::env::var_os("RAYON_NUM_THREADS").is_some() {
        println!("threads: RAYON_NUM_THREADS is set by the caller; nothing to pin (skipped)");
        return;
    }
    // What candle and rayon would use without the pin.
    let candle_before = candle_core::utils::get_num_threads();
    let logical = std::thread::available_parallelism().map_or(1, |n| n.get());
    selectfusion::threads::pin_thread_counts();
    let pinned = std::env::var("RAYON_NUM_THREADS").expect("RAYON_NUM_THREADS pinned");
    assert_eq!(
        pinned,
        candle_before.to_string(),
        "candle's count is pinned as it was"
    );
    assert_eq!(candle_core::utils::get_num_threads(), candle_before);
    assert_eq!(
        rayon::current_num_threads(),
        logical,
        "rayon's global pool keeps its default size"
    );
    // A second call changes nothing.
    selectfusion::threads::pin_thread_counts();
    assert_eq!(std::env::var("RAYON_NUM_THREADS").unwrap(), pinned);
    println!("threads: candle {candle_before}, rayon {logical}: ok");
}
