//! The command line: the same sequence options on every command that opens a sequence.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn selectfusion(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_selectfusion"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap()
}

fn shared(p: &str) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(p);
    assert!(path.exists(), "expected {}", path.display());
    path
}

/// A KITTI odometry folder (`times.txt`, `calib.txt`, `image_2/`, `velodyne/`) of `frames`
/// frames whose ground truth (the first real poses of KITTI 07) lies in `gt/drive.txt`, not
/// where the devkit layout puts it.
fn kitti_folder_with_poses_elsewhere(root: &Path, frames: usize) -> (PathBuf, PathBuf) {
    let seq = root.join("seq");
    std::fs::create_dir_all(seq.join("image_2")).unwrap();
    std::fs::create_dir_all(seq.join("velodyne")).unwrap();
    std::fs::create_dir_all(root.join("gt")).unwrap();
    let all = std::fs::read_to_string(shared("kitti_poses/07.txt")).unwrap();
    let poses: String = all.lines().take(frames).map(|l| format!("{l}\n")).collect();
    let gt = root.join("gt/drive.txt");
    std::fs::write(&gt, poses).unwrap();
    let times: String = (0..frames)
        .map(|i| format!("{:.6e}\n", i as f64 * 0.103672))
        .collect();
    std::fs::write(seq.join("times.txt"), times).unwrap();
    std::fs::write(seq.join("calib.txt"), common::KITTI_07_CALIB).unwrap();
    for i in 0..frames {
        let img = image::RgbImage::from_fn(124, 38, |x, y| {
            image::Rgb([
                (x as u8).wrapping_mul(7).wrapping_add(i as u8),
                y as u8 * 5,
                90,
            ])
        });
        img.save(seq.join(format!("image_2/{i:06}.png"))).unwrap();
        let pts: Vec<u8> = (0..200)
            .flat_map(|k| {
                let a = k as f32 * 0.0314;
                [10.0 * a.cos(), 10.0 * a.sin(), -1.0 + 0.01 * k as f32, 0.5]
            })
            .flat_map(|v| v.to_le_bytes())
            .collect();
        std::fs::write(seq.join(format!("velodyne/{i:06}.bin")), pts).unwrap();
    }
    (seq, gt)
}

#[test]
fn kitti_poses_option_reaches_evaluate_and_run() {
    let dir = tempfile::tempdir().unwrap();
    let (seq, gt) = kitti_folder_with_poses_elsewhere(dir.path(), 12);
    let (seq, gt) = (seq.to_str().unwrap(), gt.to_str().unwrap());
    let model = "assets/models/lvo-vision.safetensors";
    let without = selectfusion(&["evaluate", "--model", model, "--sequence", seq]);
    let with = selectfusion(&[
        "evaluate",
        "--model",
        model,
        "--sequence",
        seq,
        "--kitti-poses",
        gt,
    ]);
    let text = |o: &std::process::Output| {
        format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        )
    };
    assert!(with.status.success(), "{}", text(&with));
    assert!(text(&with).contains("ATE"), "{}", text(&with));
    // Without the poses file the folder has no ground truth: no model rows, no baselines.
    assert!(
        text(&with).contains("lvo-vision  vision"),
        "{}",
        text(&with)
    );
    assert!(text(&with).contains("constant-velocity"), "{}", text(&with));
    assert!(
        !text(&without).contains("lvo-vision  vision"),
        "{}",
        text(&without)
    );
    let rrd = dir.path().join("run.rrd");
    let run = selectfusion(&[
        "run",
        "--model",
        model,
        "--sequence",
        seq,
        "--kitti-poses",
        gt,
        "--save",
        rrd.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    assert!(rrd.is_file());
}

#[test]
fn eval_warns_once_per_file_with_repeated_timestamps() {
    let out = selectfusion(&[
        "eval",
        "tests/evo/gt_repeats.tum",
        "tests/evo/est_repeats.tum",
        "--format",
        "tum",
        "--align",
        "se3",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let warnings: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("warning:"))
        .collect();
    assert_eq!(warnings.len(), 2, "{stderr}");
    assert!(
        warnings[0].contains("gt_repeats.tum: 8 rows repeat") && warnings[0].contains("line 22"),
        "{stderr}"
    );
    assert!(
        warnings[1].contains("est_repeats.tum: 5 rows repeat"),
        "{stderr}"
    );
    // evo 1.38.1 on the same files (tests/evo/golden.json, case repeated_both): 0.018857 m.
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("0.018857"), "{stdout}");
}

#[test]
fn lidar_model_on_kitti_scans_reprojects_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let (seq, gt) = kitti_folder_with_poses_elsewhere(dir.path(), 6);
    let out = selectfusion(&[
        "evaluate",
        "--model",
        "assets/models/lvo-lidar.safetensors",
        "--sequence",
        seq.to_str().unwrap(),
        "--kitti-poses",
        gt.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("lvo-lidar reprojects the sequence's LIDAR scans (64 beams from +2.00 to -24.80 deg, 2048 columns) into its own layout (32 beams from +10.67 to -30.67 deg, 512 columns)"),
        "{stderr}"
    );
}

#[test]
fn a_gpu_device_without_its_feature_is_a_clear_error() {
    let out = selectfusion(&[
        "run",
        "--sequence",
        "synthetic:driving?seed=1&frames=3&width=64&height=32&lidar=0",
        "--model",
        "assets/models/vio-hard.safetensors",
        "--device",
        "cuda:0",
        "--save",
        "/nonexistent-dir/never-written.rrd",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    if cfg!(feature = "cuda") {
        return;
    }
    assert!(
        stderr.contains("device cuda:0") && stderr.contains("--features cuda"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}
