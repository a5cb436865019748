//! Generated sequences written as ROS 2 MCAP, read back by our reader and checked by an
//! independent reader (Python `mcap` + `mcap-ros2-support`, installed by `.ci/run`).

use selectfusion::data::Sequence;
use selectfusion::data::mcap::{McapSequence, McapTopics, write_sequence_mcap};
use selectfusion::data::synthetic::{SyntheticSpec, World};
use std::process::Command;

fn small_driving() -> selectfusion::data::synthetic::SyntheticSequence {
    let mut spec = SyntheticSpec::new(World::Driving, 11, 6);
    spec.width = 64;
    spec.height = 24;
    spec.build().unwrap()
}

#[test]
fn write_then_read_back_everything() {
    let seq = small_driving();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("seq.mcap");
    let stats = write_sequence_mcap(&seq, &path, &McapTopics::default(), |_| {}).unwrap();
    assert_eq!(stats.frames, 6);
    assert_eq!(stats.imu, seq.imu_all().len());
    assert!(
        !dir.path().join("seq.mcap.tmp").exists(),
        "no temporary file is left"
    );
    let back = McapSequence::open(&path, &McapTopics::default()).unwrap();
    assert_eq!(back.frame_times_ns(), seq.frame_times_ns());
    assert_eq!(back.imu_all(), seq.imu_all());
    assert_eq!(back.ground_truth_all().len(), seq.ground_truth_all().len());
    for (a, b) in back
        .ground_truth_all()
        .iter()
        .zip(seq.ground_truth_all().iter())
    {
        assert_eq!(a.t_ns, b.t_ns);
        assert!(
            (a.world_from_body.translation.vector - b.world_from_body.translation.vector).norm()
                < 1e-12
        );
        assert!(
            a.world_from_body
                .rotation
                .angle_to(&b.world_from_body.rotation)
                < 1e-9
        );
    }
    let cal_a = &back.info().calibration;
    let cal_b = &seq.info().calibration;
    assert_eq!(cal_a.camera, cal_b.camera);
    assert!(
        (cal_a.body_from_camera.translation.vector - cal_b.body_from_camera.translation.vector)
            .norm()
            < 1e-12
    );
    assert!(cal_a.body_from_lidar.is_some());
    assert_eq!(
        cal_a.lidar_layout,
        Some(selectfusion::sensors::RangeProjection::HDL32),
        "the layout travels as the LIDAR channel's metadata"
    );
    assert_eq!(cal_a.imu_noise, cal_b.imu_noise);
    let frames_a: Vec<_> = back.frames().collect::<Result<_, _>>().unwrap();
    let frames_b: Vec<_> = seq.frames().collect::<Result<_, _>>().unwrap();
    assert_eq!(frames_a.len(), 6);
    for (a, b) in frames_a.iter().zip(&frames_b) {
        assert_eq!(a.image, b.image, "frame {}", a.index);
        assert_eq!(a.depth, b.depth);
        let (la, lb) = (a.lidar.as_ref().unwrap(), b.lidar.as_ref().unwrap());
        assert_eq!(la.points_in_lidar, lb.points_in_lidar);
    }
    // Streaming from the middle yields the same frames.
    let from3: Vec<_> = back.frames_from(3).collect::<Result<_, _>>().unwrap();
    assert_eq!(from3.len(), 3);
    assert_eq!(from3[0].image, frames_b[3].image);
}

#[test]
fn configured_topics_and_fallback_to_the_only_topic_of_a_type() {
    let seq = small_driving();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("custom.mcap");
    let topics = McapTopics {
        image: "/kitti/camera_color_left/image_raw".into(),
        imu: "/kitti/oxts/imu".into(),
        ..McapTopics::default()
    };
    write_sequence_mcap(&seq, &path, &topics, |_| {}).unwrap();
    // Exact names.
    let a = McapSequence::open(&path, &topics).unwrap();
    assert_eq!(a.frame_count(), 6);
    assert_eq!(a.imu_all().len(), seq.imu_all().len());
    // Default names are absent: the only Image (besides depth) and Imu topics are used.
    let b = McapSequence::open(&path, &McapTopics::default()).unwrap();
    assert_eq!(b.frame_count(), 6);
    assert_eq!(b.imu_all().len(), seq.imu_all().len());
    let summary = b.topic_summary();
    assert!(summary.contains(&("image", Some("/kitti/camera_color_left/image_raw".into()))));
}

#[test]
#[ignore = "full tier: needs the Python mcap packages, which .ci/test installs"]
fn independent_reader_decodes_our_messages() {
    let seq = small_driving();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("check.mcap");
    write_sequence_mcap(&seq, &path, &McapTopics::default(), |_| {}).unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/scripts/read_mcap.py");
    let out = Command::new("python3")
        .arg(script)
        .arg(&path)
        .output()
        .expect("python3 must be installed");
    assert!(
        out.status.success(),
        "the independent reader failed (pip install mcap mcap-ros2-support): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let t = McapTopics::default();
    assert_eq!(v[&t.image]["schema"], "sensor_msgs/msg/Image");
    assert_eq!(v[&t.image]["count"], 6);
    assert_eq!(v[&t.depth]["count"], 6);
    assert_eq!(v[&t.lidar]["count"], 6);
    assert_eq!(v[&t.imu]["count"], seq.imu_all().len());
    assert_eq!(v[&t.pose]["count"], seq.ground_truth_all().len());
    let frame0 = seq.frames().next().unwrap().unwrap();
    let img = frame0.image.unwrap();
    assert_eq!(v[&t.image]["first"]["width"], img.width);
    assert_eq!(v[&t.image]["first"]["encoding"], "rgb8");
    let sum: u64 = img.data.iter().map(|&b| b as u64).sum();
    assert_eq!(v[&t.image]["first"]["sum"], sum);
    assert_eq!(v[&t.depth]["first"]["encoding"], "32FC1");
    assert_eq!(
        v[&t.lidar]["first"]["points"],
        frame0.lidar.unwrap().points_in_lidar.len()
    );
    let imu0 = seq.imu_all()[0];
    let first: Vec<f64> = serde_json::from_value(v[&t.imu]["first"].clone()).unwrap();
    assert_eq!(first[0], imu0.gyro_rad_per_s.x);
    assert_eq!(first[5], imu0.accel_m_per_s2.z);
    let pose: Vec<f64> = serde_json::from_value(v[&t.pose]["first"].clone()).unwrap();
    let p0 = seq.ground_truth_all()[0].world_from_body.translation.vector;
    assert_eq!(pose[0], p0.x);
    let k: Vec<f64> = serde_json::from_value(v["/camera/camera_info"]["first"].clone()).unwrap();
    assert_eq!(k[0], seq.info().calibration.camera.as_ref().unwrap().fx);
    let tf = &v["/tf_static"]["first"];
    assert_eq!(tf[0][0], "body");
    assert_eq!(tf[0][1], "camera");
    assert_eq!(tf[0][3], 0.72);
}

#[test]
fn compressed_images_and_16bit_depth_from_another_writer() {
    use selectfusion::data::mcap::messages::*;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("compressed.mcap");
    let file = std::fs::File::create(&path).unwrap();
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(Some(mcap::Compression::Lz4))
        .create(std::io::BufWriter::new(file))
        .unwrap();
    let mut channel = |topic: &str, ty: RosType| {
        let s = w
            .add_schema(ty.schema_name(), "ros2msg", ty.schema_text().as_bytes())
            .unwrap();
        w.add_channel(s, topic, "cdr", &Default::default()).unwrap()
    };
    let cam = channel("/cam/compressed", RosType::CompressedImage);
    let depth = channel("/camera/depth/image_raw", RosType::Image);
    let img = image::RgbImage::from_fn(8, 4, |x, y| image::Rgb([x as u8 * 30, y as u8 * 60, 7]));
    let mut png = Vec::new();
    image::DynamicImage::ImageRgb8(img.clone())
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    for k in 0..3i64 {
        let t = 1_000_000_000 + k * 100_000_000;
        let header = Header {
            stamp: Time::from_nanos(t),
            frame_id: "camera".into(),
        };
        let c = RosCompressedImage {
            header: header.clone(),
            format: "png".into(),
            data: png.clone(),
        };
        let mm: Vec<u8> = (0..32u16).flat_map(|i| (1000 + i).to_le_bytes()).collect();
        let d = RosImage {
            header,
            height: 4,
            width: 8,
            encoding: "16UC1".into(),
            is_bigendian: 0,
            step: 16,
            data: mm,
        };
        for (ch, bytes) in [(cam, to_cdr(&c).unwrap()), (depth, to_cdr(&d).unwrap())] {
            let h = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: 0,
                log_time: t as u64,
                publish_time: t as u64,
            };
            w.write_to_known_channel(&h, &bytes).unwrap();
        }
    }
    w.finish().unwrap();
    drop(w);
    let seq = McapSequence::open(&path, &McapTopics::default()).unwrap();
    assert_eq!(seq.frame_count(), 3);
    let frames: Vec<_> = seq.frames().collect::<Result<_, _>>().unwrap();
    let im = frames[1].image.as_ref().unwrap();
    assert_eq!(im.data, img.into_raw());
    let d = frames[2].depth.as_ref().unwrap();
    assert!((d.depth_m[0] - 1.0).abs() < 1e-6 && (d.depth_m[31] - 1.031).abs() < 1e-6);
}
