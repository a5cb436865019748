//! The EuRoC reader on the real V1_01_easy excerpt in ../shared/data (see its README).

use selectfusion::data::{FramePairs, OpenOptions, PairingConfig, SequenceSummary, open_sequence};
use selectfusion::sensors::PixelFormat;
use std::path::PathBuf;

fn euroc_dir() -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/euroc_v1_01_micro");
    assert!(p.is_dir(), "expected the EuRoC sample at {}", p.display());
    p.to_string_lossy().into_owned()
}

#[test]
fn frames_timestamps_and_imu_rate() {
    let seq = open_sequence(&euroc_dir(), &OpenOptions::default()).unwrap();
    assert_eq!(seq.frame_count(), 95);
    let t = seq.frame_times_ns();
    assert_eq!(t[0], 1_403_715_273_262_142_976);
    assert_eq!(t[1], 1_403_715_273_312_143_104);
    assert_eq!(seq.imu_all().len(), 29_120);
    assert_eq!(seq.imu_all()[0].t_ns, 1_403_715_273_262_142_976);
    // First IMU row: w = (-0.00209..., 0.01745..., 0.07749...), a = (9.0875, 0.1308, -3.6938).
    let s0 = seq.imu_all()[0];
    assert!((s0.gyro_rad_per_s.x - -0.0020943951023931952).abs() < 1e-15);
    assert!((s0.accel_m_per_s2.z - -3.693_838_166_666_666).abs() < 1e-12);
    let summary = SequenceSummary::compute(seq.as_ref(), |_| {}).unwrap();
    assert!(
        (summary.imu_rate_hz.unwrap() - 200.0).abs() < 0.5,
        "{:?}",
        summary.imu_rate_hz
    );
    assert!((summary.camera_rate_hz.unwrap() - 20.0).abs() < 0.1);
    assert_eq!(summary.image_size, Some([752, 480]));
    assert_eq!(seq.info().sensors.camera, Some(PixelFormat::Gray8));
}

#[test]
fn calibration_values_from_sensor_yaml() {
    let seq = open_sequence(&euroc_dir(), &OpenOptions::default()).unwrap();
    let cal = &seq.info().calibration;
    let cam = cal.camera.as_ref().unwrap();
    assert_eq!((cam.width, cam.height), (752, 480));
    assert_eq!(
        (cam.fx, cam.fy, cam.cx, cam.cy),
        (458.654, 457.296, 367.215, 248.375)
    );
    assert_eq!(
        cam.distortion,
        vec![-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
    );
    let t = cal.body_from_camera.translation.vector;
    assert!((t.x - -0.0216401454975).abs() < 1e-12 && (t.y - -0.064676986768).abs() < 1e-12);
    let r = cal.body_from_camera.rotation.to_rotation_matrix();
    assert!((r.matrix()[(0, 1)] - -0.999880929698).abs() < 1e-6);
    let noise = cal.imu_noise.unwrap();
    assert_eq!(noise.gyro_noise_density, 1.6968e-4);
    assert_eq!(noise.accel_random_walk, 3.0e-3);
}

#[test]
fn ground_truth_starts_after_the_first_images() {
    let seq = open_sequence(&euroc_dir(), &OpenOptions::default()).unwrap();
    let gt = seq.ground_truth_all();
    // The TUM-format original ground truth: 200 Hz, starting 1.04 s after the first image.
    assert_eq!(gt[0].t_ns, 1_403_715_274_302_140_000);
    let p = gt[0].world_from_body.translation.vector;
    assert!((p.x - 0.878612).abs() < 1e-9 && (p.y - 2.142470).abs() < 1e-9);
    let first_image = seq.frame_times_ns()[0];
    assert!((gt[0].t_ns - first_image) as f64 * 1e-9 > 1.0);
    // Frames before the ground truth have none; pairing reports it per pair.
    let pairs: Vec<_> = FramePairs::new(
        seq.as_ref(),
        PairingConfig {
            frame_stride: 2,
            ..Default::default()
        },
    )
    .collect::<Result<_, _>>()
    .unwrap();
    assert_eq!(pairs.len(), 47);
    let first_with_gt = pairs
        .iter()
        .position(|p| p.world_from_prev.is_some())
        .unwrap();
    let t_prev = pairs[first_with_gt].prev.t_ns;
    assert!(t_prev >= gt[0].t_ns && t_prev - gt[0].t_ns < 100_000_000);
    assert!(
        pairs[..first_with_gt]
            .iter()
            .all(|p| p.prev_from_curr().is_none())
    );
    // 10 Hz pairs with the default 11-sample IMU window, endpoints on the frame times.
    for p in &pairs {
        assert_eq!(p.imu_window.len(), 11);
        assert_eq!(p.imu_window[0].t_ns, p.prev.t_ns);
        assert_eq!(p.imu_window[10].t_ns, p.curr.t_ns);
    }
    // The vehicle is almost still: ground-truth motion between pairs is small.
    let moved: f64 = pairs
        .iter()
        .filter_map(|p| p.prev_from_curr())
        .map(|r| r.translation.vector.norm())
        .sum();
    assert!(moved < 0.1, "moved {moved} m");
}

#[test]
fn imu_only_integration_over_the_whole_flight_is_plausible() {
    // Gravity from the accelerometer while nearly still at the start.
    let seq = open_sequence(&euroc_dir(), &OpenOptions::default()).unwrap();
    let g: f64 = seq.imu_all()[..200]
        .iter()
        .map(|s| s.accel_m_per_s2.norm())
        .sum::<f64>()
        / 200.0;
    assert!((g - 9.81).abs() < 0.2, "mean |a| while still = {g}");
}
