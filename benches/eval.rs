//! Trajectory evaluation speed against evo on the same files (run: `cargo bench --bench eval`;
//! needs `pip install evo`). Both sides are timed as whole commands, side by side in one run:
//! ours computes ATE (SE(3)), RPE, the KITTI devkit segments and relocalization errors; evo
//! runs `evo_ape kitti -a` and `evo_rpe kitti` (it has no devkit t_rel).

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

fn time_cmd(program: &str, args: &[&str], runs: usize) -> Option<f64> {
    let mut best = f64::INFINITY;
    for _ in 0..runs {
        let start = Instant::now();
        let out = Command::new(program).args(args).output().ok()?;
        if !out.status.success() {
            eprintln!("{program} failed: {}", String::from_utf8_lossy(&out.stderr));
            return None;
        }
        best = best.min(start.elapsed().as_secs_f64());
    }
    Some(best)
}

fn main() {
    let data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    let gt = data.join("kitti_poses/00.txt");
    let est = data.join("trajectories/KITTI_00_ORB.txt");
    let (gt, est) = (
        gt.to_str().unwrap_or_default().to_string(),
        est.to_str().unwrap_or_default().to_string(),
    );
    let ours_bin = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/release/selectfusion");
    let ours_bin = ours_bin.to_str().unwrap_or_default().to_string();
    println!("KITTI 00 (4,541 poses) vs ORB-SLAM2, best of 5 runs, whole commands\n");
    let ours = time_cmd(&ours_bin, &["eval", &gt, &est, "--align", "se3"], 5);
    let ape = time_cmd("evo_ape", &["kitti", &gt, &est, "-a"], 5);
    let rpe = time_cmd("evo_rpe", &["kitti", &gt, &est], 5);
    match (ours, ape, rpe) {
        (Some(o), Some(a), Some(r)) => {
            println!("| tool | what | seconds |");
            println!("|---|---|---|");
            println!("| selectfusion eval | ATE + RPE + KITTI devkit + reloc | {o:.3} |");
            println!("| evo_ape + evo_rpe | ATE + RPE | {:.3} |", a + r);
            println!("\nratio: {:.0}x faster", (a + r) / o);
        }
        (Some(o), _, _) => {
            println!("selectfusion eval: {o:.3} s; evo not found (pip install evo) or failed")
        }
        _ => println!("build first: cargo build --release"),
    }
}
