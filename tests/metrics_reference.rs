//! Every reference value in ../shared/data/README.md (evo 1.38.1 and the KITTI odometry
//! devkit's evaluate_odometry.cpp), reproduced to the printed precision from the real files.

use selectfusion::eval::{
    Alignment, EvalConfig, RpeDelta, TrajectoryFormat, evaluate, read_trajectory,
};
use std::path::PathBuf;

fn data(p: &str) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(p);
    assert!(path.is_file(), "expected {}", path.display());
    path
}

fn round_eq(value: f64, printed: f64, decimals: i32) {
    let scale = 10f64.powi(decimals);
    assert_eq!(
        (value * scale).round() / scale,
        printed,
        "{value} does not print as {printed}"
    );
}

fn report(
    gt: &str,
    est: &str,
    format: TrajectoryFormat,
    alignment: Alignment,
) -> selectfusion::eval::EvalReport {
    let gt = read_trajectory(&data(gt), format, None).unwrap();
    let est = read_trajectory(&data(est), format, None).unwrap();
    evaluate(
        &gt,
        &est,
        &EvalConfig {
            alignment,
            ..Default::default()
        },
    )
    .unwrap()
}

fn kitti00(alignment: Alignment) -> selectfusion::eval::EvalReport {
    report(
        "kitti_poses/00.txt",
        "trajectories/KITTI_00_ORB.txt",
        TrajectoryFormat::Kitti,
        alignment,
    )
}

fn tum(alignment: Alignment) -> selectfusion::eval::EvalReport {
    report(
        "trajectories/freiburg1_xyz-groundtruth.txt",
        "trajectories/freiburg1_xyz-rgbdslam_drift.txt",
        TrajectoryFormat::Tum,
        alignment,
    )
}

#[test]
fn kitti00_ate_without_with_se3_and_sim3_alignment() {
    let r = kitti00(Alignment::None);
    assert_eq!(r.matched, 4541);
    round_eq(r.ate.translation_m.rmse, 7.790289, 6);
    round_eq(kitti00(Alignment::Se3).ate.translation_m.rmse, 1.303450, 6);
    round_eq(kitti00(Alignment::Sim3).ate.translation_m.rmse, 0.937709, 6);
}

#[test]
fn kitti00_rpe_one_frame() {
    let r = kitti00(Alignment::None);
    assert_eq!(r.rpe_delta, RpeDelta::Frames(1));
    round_eq(r.rpe.translation_m.rmse, 0.028120, 6);
    round_eq(r.rpe.translation_m.mean, 0.019301, 6);
    round_eq(r.rpe.rotation_deg.rmse, 0.114974, 6);
}

#[test]
fn kitti00_devkit_t_rel_and_r_rel() {
    let k = kitti00(Alignment::None)
        .kitti
        .expect("KITTI 00 is long enough");
    round_eq(k.t_rel_percent, 0.6997, 4);
    round_eq(k.r_rel_deg_per_100m, 0.2533, 4);
    round_eq(k.r_rel_rad_per_m, 0.000044, 6);
    assert_eq!(k.per_length.len(), 8);
}

#[test]
fn tum_fr1_xyz_association_ate_and_rpe() {
    let r = tum(Alignment::Se3);
    assert!(r.matched > 700, "{} matched", r.matched);
    round_eq(r.ate.translation_m.rmse, 0.013470, 6);
    round_eq(r.ate.rotation_deg.rmse, 2.057702, 6);
    round_eq(tum(Alignment::None).ate.translation_m.rmse, 0.134185, 6);
    round_eq(r.rpe.translation_m.rmse, 0.005764, 6);
}

#[test]
fn formats_round_trip_and_alignments_behave() {
    let gt = read_trajectory(
        &data("trajectories/freiburg1_xyz-groundtruth.txt"),
        TrajectoryFormat::Tum,
        None,
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    for fmt in [
        TrajectoryFormat::Tum,
        TrajectoryFormat::Euroc,
        TrajectoryFormat::Kitti,
    ] {
        let p = dir.path().join("t.txt");
        selectfusion::eval::write_trajectory(&p, &gt, fmt).unwrap();
        let back = read_trajectory(&p, fmt, None).unwrap();
        assert_eq!(back.len(), gt.len());
        let r = evaluate(&gt, &back, &EvalConfig::default()).unwrap();
        assert!(
            r.ate.translation_m.max < 1e-6 && r.ate.rotation_deg.max < 1e-4,
            "{fmt:?}"
        );
        if fmt != TrajectoryFormat::Kitti {
            assert_eq!(
                back.times_ns, gt.times_ns,
                "{fmt:?} keeps nanosecond stamps"
            );
        }
    }
    // Origin and 4-DoF alignments never do worse than none on a drifting estimate here; first-N
    // alignment uses only the start.
    let est = read_trajectory(
        &data("trajectories/freiburg1_xyz-rgbdslam_drift.txt"),
        TrajectoryFormat::Tum,
        None,
    )
    .unwrap();
    let none = evaluate(&gt, &est, &EvalConfig::default())
        .unwrap()
        .ate
        .translation_m
        .rmse;
    for a in [Alignment::Origin, Alignment::Posyaw, Alignment::Se3] {
        let v = evaluate(
            &gt,
            &est,
            &EvalConfig {
                alignment: a,
                ..Default::default()
            },
        )
        .unwrap()
        .ate
        .translation_m
        .rmse;
        assert!(v < none, "{a:?}: {v} vs {none}");
    }
    let first = evaluate(
        &gt,
        &est,
        &EvalConfig {
            alignment: Alignment::Se3,
            first_n: Some(50),
            ..Default::default()
        },
    )
    .unwrap();
    assert!(first.ate.translation_m.rmse > 0.013470);
    // RPE by distance: pairs one metre apart along the reference.
    let d = evaluate(
        &gt,
        &est,
        &EvalConfig {
            rpe_delta: RpeDelta::Metres(0.5),
            ..Default::default()
        },
    )
    .unwrap();
    assert!(d.rpe.translation_values.len() > 10);
}

#[test]
fn relocalization_medians_and_bad_inputs() {
    use selectfusion::eval::relocalization_errors;
    use selectfusion::geometry::{Pose, pose_from_translation_euler};
    let gt: Vec<Pose> = (0..5)
        .map(|i| Pose::translation(i as f64, 0.0, 0.0))
        .collect();
    let est: Vec<Pose> = (0..5)
        .map(|i| {
            pose_from_translation_euler(&[
                i as f64 + 0.1 * i as f64,
                0.0,
                0.0,
                0.0,
                0.0,
                (i as f64).to_radians(),
            ])
        })
        .collect();
    let r = relocalization_errors(&gt, &est);
    assert!((r.median_position_m - 0.2).abs() < 1e-12);
    assert!((r.median_orientation_deg - 2.0).abs() < 1e-9);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.txt");
    std::fs::write(&p, "1.0 0 0 0 0 0 0 1\n2.0 0 0 nan 0 0 0 1\n").unwrap();
    let e = read_trajectory(&p, TrajectoryFormat::Tum, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.txt:2") && e.contains("not finite"), "{e}");
    // No overlap in time is a clear error.
    let a = selectfusion::eval::Trajectory {
        times_ns: Some(vec![0, 1, 2]),
        poses: vec![Pose::identity(); 3],
    };
    let b = selectfusion::eval::Trajectory {
        times_ns: Some(vec![10_000_000_000, 10_000_000_001]),
        poses: vec![Pose::identity(); 2],
    };
    let e = evaluate(&a, &b, &EvalConfig::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("0 pose pairs matched"), "{e}");
}
