//! Synthetic rendering and sequence generation speed (run: `cargo bench --bench synthetic`).
//! Prints one table; docs/performance.md quotes it with the machine it ran on.

use selectfusion::data::Sequence;
use selectfusion::data::mcap::{McapTopics, write_sequence_mcap};
use selectfusion::data::synthetic::{SyntheticSpec, World};
use std::time::Instant;

fn frames_per_second(world: World, width: u32, height: u32, lidar: bool, frames: usize) -> f64 {
    let mut spec = SyntheticSpec::new(world, 7, frames + 1);
    spec.width = width;
    spec.height = height;
    spec.lidar = lidar;
    let seq = spec.build().expect("world builds");
    // Frames as a run reads them (the road field's window carried from frame to frame); the
    // first warms up (pages in the scene, makes the first window), then the rest are timed.
    let mut stream = seq.frames_from(0);
    let _ = stream.next();
    let start = Instant::now();
    for frame in stream.take(frames) {
        std::hint::black_box(frame.expect("synthetic frames render"));
    }
    frames as f64 / start.elapsed().as_secs_f64()
}

fn main() {
    let threads = rayon::current_num_threads();
    println!("selectfusion synthetic benchmark ({threads} threads)\n");
    println!("| what | rate | x real time |");
    println!("|---|---|---|");
    let cases = [
        (
            "driving camera RGB+depth 192x64 (compact model input)",
            World::Driving,
            192,
            64,
            10.0,
        ),
        (
            "driving camera RGB+depth 416x128 (generate default)",
            World::Driving,
            416,
            128,
            10.0,
        ),
        (
            "driving camera RGB+depth 512x256 (paper model input)",
            World::Driving,
            512,
            256,
            10.0,
        ),
        (
            "room camera RGB+depth 320x240 (generate default)",
            World::Room,
            320,
            240,
            30.0,
        ),
    ];
    for (name, world, w, h, rate_hz) in cases {
        let fps = frames_per_second(world, w, h, false, 200);
        println!("| {name} | {fps:.0} frames/s | {:.0}x |", fps / rate_hz);
    }
    let mut spec = SyntheticSpec::new(World::Driving, 7, 101);
    spec.width = 32;
    spec.height = 16;
    let seq = spec.build().expect("world builds");
    let _ = seq.lidar_scan(0);
    let start = Instant::now();
    for i in 1..=100 {
        std::hint::black_box(seq.lidar_scan(i));
    }
    let scans = 100.0 / start.elapsed().as_secs_f64();
    println!(
        "| driving LIDAR, 32 beams x 512 columns (HDL-32 layout) | {scans:.0} scans/s | {:.0}x |",
        scans / 10.0
    );

    let dir = std::env::temp_dir().join(format!("selectfusion-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("bench.mcap");
    let start = Instant::now();
    let seq = SyntheticSpec::new(World::Driving, 7, 1000)
        .build()
        .expect("world builds");
    let built = start.elapsed().as_secs_f64();
    let stats = write_sequence_mcap(&seq, &path, &McapTopics::default(), |_| {}).expect("writes");
    let total = start.elapsed().as_secs_f64();
    println!(
        "| 1,000-frame driving sequence, all sensors (416x128 RGB+depth, LIDAR, IMU) to MCAP | {total:.1} s ({built:.1} s world build), {:.0} MB | {:.0}x |",
        stats.bytes as f64 / 1e6,
        100.0 / total
    );
    let _ = std::fs::remove_dir_all(&dir);
}
