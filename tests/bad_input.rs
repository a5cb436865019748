//! Bad input gets a clear error naming the file, line, topic or frame: never a panic.

use selectfusion::data::mcap::{McapSequence, McapTopics, write_sequence_mcap};
use selectfusion::data::synthetic::{SyntheticSpec, World};
use selectfusion::data::{OpenOptions, Sequence, open_sequence};
use std::path::{Path, PathBuf};

fn euroc_src() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/euroc_v1_01_micro")
}

/// Copies the EuRoC sample's text files (and links its images) into a temporary folder.
fn euroc_copy() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let src = euroc_src().join("mav0");
    let dst = dir.path().join("mav0");
    for sub in ["cam0", "imu0", "state_groundtruth_estimate0"] {
        std::fs::create_dir_all(dst.join(sub)).unwrap();
        for e in std::fs::read_dir(src.join(sub)).unwrap() {
            let e = e.unwrap();
            if e.file_type().unwrap().is_file() {
                std::fs::copy(e.path(), dst.join(sub).join(e.file_name())).unwrap();
            }
        }
    }
    std::fs::create_dir_all(dst.join("cam0/data")).unwrap();
    for e in std::fs::read_dir(src.join("cam0/data")).unwrap() {
        let e = e.unwrap();
        std::os::unix::fs::symlink(e.path(), dst.join("cam0/data").join(e.file_name())).unwrap();
    }
    dir
}

fn open_err(path: &Path) -> String {
    match open_sequence(path.to_str().unwrap(), &OpenOptions::default()) {
        Ok(_) => panic!("expected an error for {}", path.display()),
        Err(e) => e.to_string(),
    }
}

fn edit_line(path: &Path, line_1based: usize, new: &str) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[line_1based - 1] = new.to_string();
    std::fs::write(path, lines.join("\n") + "\n").unwrap();
}

#[test]
fn missing_folder_and_missing_image() {
    let e = open_err(Path::new("/nonexistent/sequence"));
    assert!(
        e.contains("/nonexistent/sequence") && e.contains("missing"),
        "{e}"
    );
    let dir = euroc_copy();
    std::fs::remove_file(dir.path().join("mav0/cam0/data/1403715273262142976.png")).unwrap();
    let e = open_err(dir.path());
    assert!(
        e.contains("1403715273262142976.png") && e.contains("data.csv:2"),
        "{e}"
    );
}

#[test]
fn malformed_csv_row_names_file_and_line() {
    let dir = euroc_copy();
    let imu = dir.path().join("mav0/imu0/data.csv");
    edit_line(&imu, 5, "1403715273282142976,0.1,0.2");
    let e = open_err(dir.path());
    assert!(
        e.contains("imu0/data.csv:5") && e.contains("expected 7 fields"),
        "{e}"
    );
}

#[test]
fn nan_value_names_file_and_line() {
    let dir = euroc_copy();
    let imu = dir.path().join("mav0/imu0/data.csv");
    edit_line(&imu, 7, "1403715273292142976,nan,0.1,0.1,9.8,0.1,0.1");
    let e = open_err(dir.path());
    assert!(
        e.contains("imu0/data.csv:7") && e.contains("not finite"),
        "{e}"
    );
}

#[test]
fn non_monotonic_and_duplicated_timestamps() {
    let dir = euroc_copy();
    let cam = dir.path().join("mav0/cam0/data.csv");
    let text = std::fs::read_to_string(&cam).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    // Swap two rows: time goes backwards at line 4.
    let mut swapped: Vec<&str> = lines.clone();
    swapped.swap(2, 3);
    std::fs::write(&cam, swapped.join("\n")).unwrap();
    let e = open_err(dir.path());
    assert!(e.contains("non-monotonic") && e.contains("line 4"), "{e}");
    // Duplicate a row.
    let mut dup: Vec<&str> = lines.clone();
    dup[3] = lines[2];
    std::fs::write(&cam, dup.join("\n")).unwrap();
    let e = open_err(dir.path());
    assert!(e.contains("duplicated") && e.contains("line 4"), "{e}");
}

#[test]
fn corrupt_image_names_the_file() {
    let dir = euroc_copy();
    let img = dir.path().join("mav0/cam0/data/1403715273312143104.png");
    std::fs::remove_file(&img).unwrap();
    std::fs::write(&img, b"not a png").unwrap();
    let seq = open_sequence(dir.path().to_str().unwrap(), &OpenOptions::default()).unwrap();
    let err = seq
        .frames()
        .find_map(|f| f.err())
        .expect("the corrupt frame fails");
    assert!(err.to_string().contains("1403715273312143104.png"), "{err}");
}

fn small_mcap(dir: &Path) -> PathBuf {
    let mut spec = SyntheticSpec::new(World::Driving, 3, 4);
    spec.width = 32;
    spec.height = 16;
    spec.lidar = false;
    let seq = spec.build().unwrap();
    let path = dir.join("s.mcap");
    write_sequence_mcap(&seq, &path, &McapTopics::default(), |_| {}).unwrap();
    path
}

#[test]
fn truncated_and_corrupt_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let path = small_mcap(dir.path());
    let bytes = std::fs::read(&path).unwrap();
    let truncated = dir.path().join("truncated.mcap");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let e = McapSequence::open(&truncated, &McapTopics::default())
        .err()
        .expect("truncated fails")
        .to_string();
    assert!(e.contains("truncated.mcap") && e.contains("MCAP"), "{e}");
    let corrupt = dir.path().join("corrupt.mcap");
    let mut c = bytes.clone();
    for b in c.iter_mut().skip(200).take(400) {
        *b ^= 0x5a;
    }
    std::fs::write(&corrupt, &c).unwrap();
    let e = McapSequence::open(&corrupt, &McapTopics::default())
        .err()
        .expect("corrupt fails")
        .to_string();
    assert!(e.contains("corrupt.mcap"), "{e}");
    let garbage = dir.path().join("garbage.mcap");
    std::fs::write(&garbage, b"hello world, not an mcap file at all").unwrap();
    let e = McapSequence::open(&garbage, &McapTopics::default())
        .err()
        .expect("garbage fails")
        .to_string();
    assert!(e.contains("garbage.mcap"), "{e}");
}

#[test]
fn unknown_image_encoding_names_topic_and_message() {
    use selectfusion::data::mcap::messages::*;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("enc.mcap");
    let file = std::fs::File::create(&path).unwrap();
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(std::io::BufWriter::new(file))
        .unwrap();
    let ty = RosType::Image;
    let schema = w
        .add_schema(ty.schema_name(), "ros2msg", ty.schema_text().as_bytes())
        .unwrap();
    let ch = w
        .add_channel(schema, "/camera/image_raw", "cdr", &Default::default())
        .unwrap();
    for (i, enc) in ["mono8", "yuv422_weird"].iter().enumerate() {
        let msg = RosImage {
            header: Header {
                stamp: Time::from_nanos(i as i64 * 100_000_000),
                frame_id: "camera".into(),
            },
            height: 2,
            width: 2,
            encoding: (*enc).into(),
            is_bigendian: 0,
            step: 2,
            data: vec![1, 2, 3, 4],
        };
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: i as u32,
            log_time: i as u64 * 100_000_000,
            publish_time: 0,
        };
        w.write_to_known_channel(&header, &to_cdr(&msg).unwrap())
            .unwrap();
    }
    w.finish().unwrap();
    drop(w);
    let seq = McapSequence::open(&path, &McapTopics::default()).unwrap();
    let frames: Vec<_> = seq.frames().collect();
    assert!(frames[0].is_ok());
    let e = frames[1]
        .as_ref()
        .expect_err("second frame fails")
        .to_string();
    assert!(
        e.contains("/camera/image_raw") && e.contains("message 1") && e.contains("yuv422_weird"),
        "{e}"
    );
}

#[test]
fn bad_synthetic_spec_lists_valid_names() {
    let e = open_err(Path::new("synthetic:forest?seed=1"));
    assert!(e.contains("forest") && e.contains("driving, room"), "{e}");
    let e = open_err(Path::new("synthetic:driving?sede=1"));
    assert!(e.contains("sede") && e.contains("valid: seed"), "{e}");
}

#[test]
fn frame_without_imu_coverage_names_the_frame() {
    use selectfusion::data::{FramePairs, PairingConfig};
    let dir = euroc_copy();
    let imu = dir.path().join("mav0/imu0/data.csv");
    // Keep only the IMU header and rows from the 40th image on.
    let text = std::fs::read_to_string(&imu).unwrap();
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| {
            l.starts_with('#')
                || l.split(',')
                    .next()
                    .and_then(|t| t.parse::<i64>().ok())
                    .is_some_and(|t| t > 1_403_715_275_262_142_976)
        })
        .collect();
    std::fs::write(&imu, kept.join("\n")).unwrap();
    let seq = open_sequence(dir.path().to_str().unwrap(), &OpenOptions::default()).unwrap();
    let err = FramePairs::new(seq.as_ref(), PairingConfig::default())
        .find_map(|p| p.err())
        .unwrap()
        .to_string();
    assert!(
        err.contains("frame 0") && err.contains("does not cover"),
        "{err}"
    );
}

/// A trajectory file read in the wrong format gets a message about the format, naming the
/// line, not a symptom further on: a KITTI 3x4 file read as TUM, a TUM file read as KITTI, a
/// EuRoC CSV read as TUM.
#[test]
fn trajectory_in_the_wrong_format_names_the_format() {
    use selectfusion::eval::{TrajectoryFormat, read_trajectory};
    let dir = tempfile::tempdir().unwrap();
    let kitti = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/kitti_poses/07.txt");
    let err = |path: &Path, format| read_trajectory(path, format, None).unwrap_err().to_string();
    let e = err(&kitti, TrajectoryFormat::Tum);
    assert!(
        e.contains("07.txt:1:")
            && e.contains("has 12 columns; a TUM line has 8")
            && e.contains("try --format kitti"),
        "{e}"
    );
    let tum = dir.path().join("est.tum");
    std::fs::write(
        &tum,
        "# t x y z qx qy qz qw\n0.0 0 0 0 0 0 0 1\n0.1 1 0 0 0 0 0 1\n",
    )
    .unwrap();
    let e = err(&tum, TrajectoryFormat::Kitti);
    assert!(
        e.contains("est.tum:2:") && e.contains("has 8 values") && e.contains("try --format tum"),
        "{e}"
    );
    let csv = dir.path().join("est.csv");
    std::fs::write(
        &csv,
        "1403636579758555392,4.688,-1.786,0.783,0.534,-0.153,-0.827,-0.082\n",
    )
    .unwrap();
    let e = err(&csv, TrajectoryFormat::Tum);
    assert!(
        e.contains("est.csv:1:") && e.contains("try --format euroc"),
        "{e}"
    );
    // Lines with extra columns are not TUM lines either (evo refuses them too).
    std::fs::write(&tum, "0.0 0 0 0 0 0 0 1 7\n").unwrap();
    let e = err(&tum, TrajectoryFormat::Tum);
    assert!(e.contains("has 9 columns"), "{e}");
}
