//! Readers for KITTI odometry, KITTI raw, TUM RGB-D and 7-Scenes on folders laid out exactly as
//! those datasets are (file names, column layouts, calibration keys), built in a temporary
//! folder with real poses from ../shared/data where they exist.

mod common;

use selectfusion::data::kitti::read_kitti_poses;
use selectfusion::data::{FramePairs, OpenOptions, PairingConfig, SourceFormat, open_sequence};
use std::path::{Path, PathBuf};

fn shared(p: &str) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(p);
    assert!(path.exists(), "expected {}", path.display());
    path
}

fn write_png_rgb(path: &Path, w: u32, h: u32, seed: u8) {
    let img = image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([(x as u8).wrapping_add(seed), y as u8, seed])
    });
    img.save(path).unwrap();
}

fn write_png_depth16(path: &Path, w: u32, h: u32, value: u16) {
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(w, h, |x, _| {
        image::Luma([if x == 0 { 0 } else { value }])
    });
    img.save(path).unwrap();
}

#[test]
fn kitti_odometry_folder_with_real_poses() {
    let dir = tempfile::tempdir().unwrap();
    let seq_dir = dir.path().join("sequences/07");
    std::fs::create_dir_all(seq_dir.join("image_2")).unwrap();
    std::fs::create_dir_all(seq_dir.join("velodyne")).unwrap();
    std::fs::create_dir_all(dir.path().join("poses")).unwrap();
    // First 5 real poses of KITTI 07.
    let all = std::fs::read_to_string(shared("kitti_poses/07.txt")).unwrap();
    let poses: String = all.lines().take(5).map(|l| format!("{l}\n")).collect();
    std::fs::write(dir.path().join("poses/07.txt"), poses).unwrap();
    std::fs::write(
        seq_dir.join("times.txt"),
        "0.000000e+00\n1.036720e-01\n2.073440e-01\n3.110160e-01\n4.146880e-01\n",
    )
    .unwrap();
    // calib.txt of KITTI 07 (P2 and Tr as in the odometry devkit release).
    std::fs::write(seq_dir.join("calib.txt"), common::KITTI_07_CALIB).unwrap();
    for i in 0..5 {
        write_png_rgb(
            &seq_dir.join(format!("image_2/{i:06}.png")),
            62,
            19,
            i as u8,
        );
        let pts: Vec<u8> = [[5.0f32, 1.0, -1.0, 0.3], [10.0, -2.0, 0.5, 0.7]]
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        std::fs::write(seq_dir.join(format!("velodyne/{i:06}.bin")), pts).unwrap();
    }
    let seq = open_sequence(seq_dir.to_str().unwrap(), &OpenOptions::default()).unwrap();
    assert_eq!(seq.info().format, SourceFormat::KittiOdometry);
    assert_eq!(seq.frame_count(), 5);
    assert_eq!(seq.frame_times_ns()[1], 103_672_000);
    let cam = seq.info().calibration.camera.clone().unwrap();
    assert_eq!((cam.fx, cam.cx, cam.cy), (707.0912, 601.8873, 183.1104));
    // P2's baseline: cam0_from_cam2 translation x = -P2[3] / fx = -0.06631 m.
    let t = seq.info().calibration.body_from_camera.translation.vector;
    assert!((t.x - -46.88783 / 707.0912).abs() < 1e-9, "{t}");
    let lidar = seq.info().calibration.body_from_lidar.unwrap();
    assert!((lidar.translation.vector.z - -0.3339968).abs() < 1e-9);
    let real = read_kitti_poses(&dir.path().join("poses/07.txt")).unwrap();
    assert_eq!(seq.ground_truth_all()[4].world_from_body, real[4]);
    let frames: Vec<_> = seq.frames().collect::<Result<_, _>>().unwrap();
    assert_eq!(
        frames[2].lidar.as_ref().unwrap().points_in_lidar[1],
        [10.0, -2.0, 0.5]
    );
    assert_eq!(frames[2].image.as_ref().unwrap().width, 62);
    // Pairs without IMU: relative ground truth only.
    let pairs: Vec<_> = FramePairs::new(seq.as_ref(), PairingConfig::default())
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(pairs.len(), 4);
    assert!(pairs[0].imu_window.is_empty());
    let rel = pairs[0].prev_from_curr().unwrap();
    let expect = real[0].inverse() * real[1];
    assert!((rel.translation.vector - expect.translation.vector).norm() < 1e-12);
}

#[test]
fn kitti_poses_file_with_a_bad_row() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.txt");
    std::fs::write(&p, "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n").unwrap();
    let e = read_kitti_poses(&p).unwrap_err().to_string();
    assert!(e.contains("bad.txt:2") && e.contains("12 values"), "{e}");
}

#[test]
fn kitti_raw_drive_with_oxts() {
    let dir = tempfile::tempdir().unwrap();
    let date = dir.path().join("2011_09_26");
    let drive = date.join("2011_09_26_drive_0001_sync");
    for sub in ["image_02/data", "oxts/data", "velodyne_points/data"] {
        std::fs::create_dir_all(drive.join(sub)).unwrap();
    }
    std::fs::write(
        date.join("calib_cam_to_cam.txt"),
        "calib_time: 09-Jan-2012 13:57:47\nR_rect_00: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01\nP_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03\n",
    )
    .unwrap();
    std::fs::write(
        date.join("calib_imu_to_velo.txt"),
        "calib_time: 25-May-2012 16:47:16\nR: 9.999976e-01 7.553071e-04 -2.035826e-03 -7.854027e-04 9.998898e-01 -1.482298e-02 2.024406e-03 1.482454e-02 9.998881e-01\nT: -8.086759e-01 3.195559e-01 -7.997231e-01\n",
    )
    .unwrap();
    std::fs::write(
        date.join("calib_velo_to_cam.txt"),
        "calib_time: 15-Mar-2012 11:37:16\nR: 7.533745e-03 -9.999714e-01 -6.166020e-04 1.480249e-02 7.280733e-04 -9.998902e-01 9.998621e-01 7.523790e-03 1.480755e-02\nT: -4.069766e-03 -7.631618e-02 -2.717806e-01\n",
    )
    .unwrap();
    let stamps = [
        "2011-09-26 13:02:25.964389445",
        "2011-09-26 13:02:26.068745181",
        "2011-09-26 13:02:26.172990487",
    ];
    std::fs::write(drive.join("image_02/timestamps.txt"), stamps.join("\n")).unwrap();
    std::fs::write(drive.join("oxts/timestamps.txt"), stamps.join("\n")).unwrap();
    for (i, lat) in [49.015003823272, 49.015006423272, 49.015009023272]
        .iter()
        .enumerate()
    {
        write_png_rgb(
            &drive.join(format!("image_02/data/{i:010}.png")),
            40,
            12,
            i as u8,
        );
        // lat lon alt roll pitch yaw vn ve vf vl vu ax ay az af al au wx wy wz wf wl wu + 7 status fields
        let row = format!(
            "{lat} 8.4358689932328 116.43032836914 0.035752 0.00903 -1.4 -2.1 8.0 8.1 0.0 0.0 0.5 0.1 9.8 0.5 0.1 9.8 0.001 0.002 0.05 0.001 0.002 0.05 0.2 0.1 4 10 4 4 4"
        );
        std::fs::write(drive.join(format!("oxts/data/{i:010}.txt")), row).unwrap();
        std::fs::write(
            drive.join(format!("velodyne_points/data/{i:010}.bin")),
            [1.0f32, 2.0, 3.0, 0.5]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect::<Vec<u8>>(),
        )
        .unwrap();
    }
    let seq = open_sequence(drive.to_str().unwrap(), &OpenOptions::default()).unwrap();
    assert_eq!(seq.info().format, SourceFormat::KittiRaw);
    assert_eq!(seq.frame_count(), 3);
    assert_eq!(seq.frame_times_ns()[0], 1_317_042_145_964_389_445);
    assert_eq!(seq.imu_all().len(), 3);
    assert_eq!(seq.imu_all()[0].accel_m_per_s2.z, 9.8);
    assert_eq!(seq.imu_all()[0].gyro_rad_per_s.z, 0.05);
    // The first pose is the origin; the next moves about 0.29 m north (2.6e-6 deg of latitude).
    let gt = seq.ground_truth_all();
    assert!(gt[0].world_from_body.translation.vector.norm() < 1e-9);
    let d = gt[1].world_from_body.translation.vector.norm();
    assert!((d - 0.289).abs() < 0.01, "{d}");
    let cam = seq.info().calibration.camera.clone().unwrap();
    assert_eq!(cam.fx, 721.5377);
    // The camera sits about 1.1 m ahead of and 0.7 m above... the OXTS unit in the KITTI car's
    // calibration: check the composed imu_from_cam2 translation against the devkit's values.
    let t = seq.info().calibration.body_from_camera.translation.vector;
    assert!(t.x > 0.5 && t.x < 1.5 && t.z > 0.5 && t.z < 1.0, "{t}");
}

#[test]
fn tum_rgbd_folder_with_real_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::create_dir_all(d.join("rgb")).unwrap();
    std::fs::create_dir_all(d.join("depth")).unwrap();
    std::fs::copy(
        shared("trajectories/freiburg1_xyz-groundtruth.txt"),
        d.join("groundtruth.txt"),
    )
    .unwrap();
    let rgb_t = [
        "1305031102.175304",
        "1305031102.211214",
        "1305031102.243211",
    ];
    let depth_t = [
        "1305031102.160407",
        "1305031102.226738",
        "1305031102.262886",
    ];
    let mut rgb = String::from("# color images\n# timestamp filename\n");
    let mut depth = String::from("# depth maps\n# timestamp filename\n");
    for (i, (r, dd)) in rgb_t.iter().zip(depth_t).enumerate() {
        write_png_rgb(&d.join(format!("rgb/{r}.png")), 64, 48, i as u8);
        write_png_depth16(
            &d.join(format!("depth/{dd}.png")),
            64,
            48,
            5000 + 1000 * i as u16,
        );
        rgb.push_str(&format!("{r} rgb/{r}.png\n"));
        depth.push_str(&format!("{dd} depth/{dd}.png\n"));
    }
    std::fs::write(d.join("rgb.txt"), rgb).unwrap();
    std::fs::write(d.join("depth.txt"), depth).unwrap();
    std::fs::write(
        d.join("accelerometer.txt"),
        "# accel\n1305031102.10 0.1 -9.7 0.2\n1305031102.30 0.2 -9.8 0.1\n",
    )
    .unwrap();
    let seq = open_sequence(d.to_str().unwrap(), &OpenOptions::default()).unwrap();
    assert_eq!(seq.info().format, SourceFormat::TumRgbd);
    assert_eq!(seq.frame_count(), 3);
    assert_eq!(seq.frame_times_ns()[0], 1_305_031_102_175_304_000);
    assert_eq!(seq.ground_truth_all().len(), 3000);
    assert_eq!(seq.ground_truth_all()[0].t_ns, 1_305_031_098_665_900_000);
    assert!(
        (seq.ground_truth_all()[0]
            .world_from_body
            .translation
            .vector
            .x
            - 1.3563)
            .abs()
            < 1e-12
    );
    assert!(
        seq.ground_truth_at(seq.frame_times_ns()[0], 100_000_000)
            .is_some()
    );
    let frames: Vec<_> = seq.frames().collect::<Result<_, _>>().unwrap();
    // associate.py semantics: rgb 2 (…243211) is nearest to depth 1 (16.5 ms), but depth 1
    // already pairs with rgb 1 (15.5 ms), so rgb 2 takes depth 2 (19.7 ms, within 20 ms).
    let d0 = frames[0].depth.as_ref().unwrap();
    assert_eq!(d0.depth_m[0], 0.0, "0 is invalid");
    assert!((d0.depth_m[1] - 1.0).abs() < 1e-6, "5000 units = 1 m");
    assert!((frames[2].depth.as_ref().unwrap().depth_m[1] - 1.4).abs() < 1e-6);
    assert_eq!(
        seq.info().sensors.imu,
        selectfusion::data::ImuKind::AccelOnly
    );
    assert_eq!(seq.imu_all()[1].accel_m_per_s2.y, -9.8);
}

#[test]
fn seven_scenes_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("seq-01");
    std::fs::create_dir_all(&d).unwrap();
    for i in 0..3 {
        write_png_rgb(&d.join(format!("frame-{i:06}.color.png")), 64, 48, i as u8);
        let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(64, 48, |x, _| {
            image::Luma([if x == 0 { 65535 } else { 1500 }])
        });
        img.save(d.join(format!("frame-{i:06}.depth.png"))).unwrap();
        std::fs::write(
            d.join(format!("frame-{i:06}.pose.txt")),
            format!("9.9935108e-001\t-1.4246981e-002\t-3.3114914e-002\t{}\n1.3917537e-002\t9.9986523e-001\t-1.0180200e-002\t2.0e-001\n3.3253986e-002\t9.7126812e-003\t9.9939996e-001\t-1.0e-001\n0.0\t0.0\t0.0\t1.0\n", 0.1 * i as f64),
        )
        .unwrap();
    }
    let seq = open_sequence(d.to_str().unwrap(), &OpenOptions::default()).unwrap();
    assert_eq!(seq.info().format, SourceFormat::SevenScenes);
    assert_eq!(seq.frame_count(), 3);
    assert_eq!(seq.frame_times_ns()[2], 66_666_666);
    assert!(
        (seq.ground_truth_all()[2]
            .world_from_body
            .translation
            .vector
            .x
            - 0.2)
            .abs()
            < 1e-12
    );
    let f = seq.frames().next().unwrap().unwrap();
    let depth = f.depth.unwrap();
    assert_eq!(depth.depth_m[0], 0.0, "65535 is invalid");
    assert!((depth.depth_m[1] - 1.5).abs() < 1e-6, "millimetres");
    assert_eq!(
        seq.info().calibration.camera.as_ref().unwrap().fx,
        585.0 * 64.0 / 640.0
    );
}

#[test]
fn seven_scenes_real_excerpt_with_jpeg_colour_and_intrinsics_file() {
    let dir = shared("7scenes_redkitchen_excerpt");
    let seq = open_sequence(dir.to_str().unwrap(), &OpenOptions::default()).unwrap();
    assert_eq!(seq.info().format, SourceFormat::SevenScenes);
    assert_eq!(seq.frame_count(), 700);
    assert_eq!(seq.ground_truth_all().len(), 700);
    let cam = seq.info().calibration.camera.clone().unwrap();
    assert_eq!((cam.width, cam.height), (640, 480));
    assert_eq!(
        (cam.fx, cam.fy, cam.cx, cam.cy),
        (585.0, 585.0, 320.0, 240.0)
    );
    // Frame 0's pose as written in frame-000000.pose.txt (row-major 4x4).
    let t = seq.ground_truth_all()[0].world_from_body.translation.vector;
    assert!((t - nalgebra::Vector3::new(-0.34045634, 0.016469818, 0.29656917)).norm() < 1e-7);
    let r = seq.ground_truth_all()[0]
        .world_from_body
        .rotation
        .to_rotation_matrix();
    assert!((r[(0, 1)] - 0.27262229).abs() < 1e-4 && (r[(2, 0)] - 0.31433925).abs() < 1e-4);
    let f = seq.frames_from(650).next().unwrap().unwrap();
    assert_eq!(f.index, 650);
    let image = f.image.unwrap();
    assert_eq!((image.width, image.height), (640, 480));
    let depth = f.depth.unwrap();
    let valid: Vec<f32> = depth.depth_m.iter().copied().filter(|&d| d > 0.0).collect();
    assert!(
        valid.len() > depth.depth_m.len() / 2,
        "mostly valid readings"
    );
    assert!(valid.len() < depth.depth_m.len(), "0 = no reading");
    let mean = valid.iter().sum::<f32>() / valid.len() as f32;
    assert!(
        (0.5..4.0).contains(&mean),
        "millimetres to metres: mean {mean} m"
    );
}

#[test]
fn seven_scenes_intrinsics_file_that_is_not_a_camera_matrix_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_png_rgb(&d.join("frame-000000.color.jpg"), 64, 48, 1);
    std::fs::write(d.join("camera-intrinsics.txt"), "585 0 320\n0 585 240\n").unwrap();
    let err = open_sequence(d.to_str().unwrap(), &OpenOptions::default())
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("camera-intrinsics.txt") && err.contains("9 values"),
        "{err}"
    );
}

#[test]
fn frame_range_of_a_real_sequence_is_reindexed_from_zero() {
    let dir = shared("7scenes_redkitchen_excerpt");
    let whole = open_sequence(dir.to_str().unwrap(), &OpenOptions::default()).unwrap();
    let spec = format!("{}?frames=600-699", dir.display());
    let test = open_sequence(&spec, &OpenOptions::default()).unwrap();
    assert_eq!(test.frame_count(), 100);
    assert!(
        test.info().name.ends_with("[600-699]"),
        "{}",
        test.info().name
    );
    assert_eq!(test.frame_times_ns()[0], whole.frame_times_ns()[600]);
    assert_eq!(
        test.ground_truth_all()[0].t_ns,
        whole.ground_truth_all()[599].t_ns,
        "one pose of margin"
    );
    let f = test.frames_from(1).next().unwrap().unwrap();
    assert_eq!(f.index, 1);
    let g = whole.frames_from(601).next().unwrap().unwrap();
    assert_eq!(f.image, g.image);
    assert_eq!(test.frames().count(), 100);
    for bad in ["?frames=650-700", "?frames=9-3", "?take=3"] {
        let err = open_sequence(&format!("{}{bad}", dir.display()), &OpenOptions::default())
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("frames"), "{bad}: {err}");
    }
}
