//! The degradation engine: each type changes exactly what it should, schedules are seeded and
//! independent per type, and the clean stream is untouched.

use selectfusion::data::synthetic::{SyntheticSequence, SyntheticSpec, World};
use selectfusion::data::{FramePairs, PairingConfig, Sequence};
use selectfusion::degrade::{
    BlurModel, Degradation, DegradationSpec, DegradeConfig, DegradedPair, DegradedPairs, Detail,
    SeverityMode, TemporalModel,
};

fn seq(frames: usize) -> SyntheticSequence {
    let mut s = SyntheticSpec::new(World::Driving, 21, frames);
    s.width = 128;
    s.height = 64;
    s.build().unwrap()
}

fn always(kind: Degradation, severity: u8) -> DegradeConfig {
    let mut cfg = DegradeConfig::clean(9);
    cfg.upsert(DegradationSpec {
        kind,
        probability: 1.0,
        severity,
        frames: None,
        severity_mode: SeverityMode::Static,
    });
    cfg
}

fn run(seq: &dyn Sequence, cfg: DegradeConfig) -> Vec<DegradedPair> {
    DegradedPairs::new(seq, cfg, PairingConfig::default())
        .collect::<Result<_, _>>()
        .unwrap()
}

fn clean_pairs(seq: &dyn Sequence) -> Vec<selectfusion::data::FramePair> {
    FramePairs::new(seq, PairingConfig::default())
        .collect::<Result<_, _>>()
        .unwrap()
}

#[test]
fn clean_config_leaves_the_stream_untouched() {
    let s = seq(6);
    let clean = clean_pairs(&s);
    let out = run(&s, DegradeConfig::clean(3));
    assert_eq!(out.len(), clean.len());
    for (a, b) in out.iter().zip(&clean) {
        assert!(a.applied.is_empty());
        assert_eq!(a.pair.curr.image, b.curr.image);
        assert_eq!(a.pair.curr.depth, b.curr.depth);
        assert_eq!(a.pair.curr.lidar, b.curr.lidar);
        assert_eq!(a.pair.imu_window, b.imu_window);
        assert_eq!(a.pair.world_from_curr, b.world_from_curr);
    }
}

#[test]
fn occlusion_zeroes_exactly_the_reported_patch_scaled_with_the_image() {
    let s = seq(3);
    let clean = clean_pairs(&s);
    let out = run(&s, always(Degradation::Occlusion, 3));
    for (a, b) in out.iter().zip(&clean) {
        let Detail::Patch {
            x,
            y,
            width,
            height,
        } = a.applied[0].detail
        else {
            panic!("{:?}", a.applied)
        };
        // 128x128 at 256x512 (H x W) -> 32x32 at 64x128.
        assert_eq!((width, height), (32, 32));
        let (img, orig) = (
            a.pair.curr.image.as_ref().unwrap(),
            b.curr.image.as_ref().unwrap(),
        );
        for py in 0..img.height {
            for px in 0..img.width {
                let i = ((py * img.width + px) * 3) as usize;
                let inside = px >= x && px < x + width && py >= y && py < y + height;
                if inside {
                    assert_eq!(&img.data[i..i + 3], &[0, 0, 0]);
                } else {
                    assert_eq!(
                        img.data[i..i + 3],
                        orig.data[i..i + 3],
                        "pixel ({px}, {py}) outside the patch changed"
                    );
                }
            }
        }
        assert_eq!(
            a.pair.imu_window, b.imu_window,
            "occlusion leaves the IMU alone"
        );
        assert_eq!(a.pair.curr.depth, b.curr.depth);
    }
}

#[test]
fn missing_image_and_missing_imu_are_zeros() {
    let s = seq(3);
    let out = run(&s, always(Degradation::MissingImage, 3));
    assert!(out.iter().all(|p| {
        p.pair
            .curr
            .image
            .as_ref()
            .unwrap()
            .data
            .iter()
            .all(|&v| v == 0)
    }));
    let out = run(&s, always(Degradation::ImuMissing, 3));
    for p in &out {
        assert!(
            p.pair
                .imu_window
                .iter()
                .all(|x| x.gyro_rad_per_s.norm() == 0.0 && x.accel_m_per_s2.norm() == 0.0)
        );
        assert!(
            p.pair
                .curr
                .image
                .as_ref()
                .unwrap()
                .data
                .iter()
                .any(|&v| v != 0)
        );
    }
}

#[test]
fn imu_noise_is_white_on_accel_and_a_fixed_bias_on_gyro() {
    let s = seq(4);
    let clean = clean_pairs(&s);
    let out = run(&s, always(Degradation::ImuNoise, 3));
    for (a, b) in out.iter().zip(&clean) {
        let Detail::GyroBias { bias_rad_per_s } = a.applied[0].detail else {
            panic!()
        };
        for (x, y) in a.pair.imu_window.iter().zip(&b.imu_window) {
            let dg = x.gyro_rad_per_s - y.gyro_rad_per_s;
            for k in 0..3 {
                assert!(
                    (dg[k] - bias_rad_per_s[k]).abs() < 1e-12,
                    "same gyro bias on every sample"
                );
                assert!((0.001..=0.002).contains(&bias_rad_per_s[k]));
                let da = x.accel_m_per_s2[k] - y.accel_m_per_s2[k];
                assert!(
                    (0.1..=0.2).contains(&da),
                    "authors' accel noise U*0.1+0.1, got {da}"
                );
            }
        }
        assert_eq!(a.pair.curr.image, b.curr.image);
    }
}

#[test]
fn spatial_misalignment_rotates_within_the_bound() {
    let s = seq(12);
    let clean = clean_pairs(&s);
    let out = run(&s, always(Degradation::SpatialMisalignment, 3));
    for (a, b) in out.iter().zip(&clean) {
        let Detail::Rotation { angle_deg, .. } = a.applied[0].detail else {
            panic!()
        };
        assert!((0.0..=10.0).contains(&angle_deg));
        for (x, y) in a.pair.imu_window.iter().zip(&b.imu_window) {
            assert!(
                (x.accel_m_per_s2.norm() - y.accel_m_per_s2.norm()).abs() < 1e-9,
                "a rotation keeps norms"
            );
            let angle = x.accel_m_per_s2.angle(&y.accel_m_per_s2).to_degrees();
            assert!(angle <= angle_deg + 1e-6, "{angle} > {angle_deg}");
        }
    }
}

#[test]
fn temporal_misalignment_is_a_real_shift_or_the_authors_zeroing() {
    let s = seq(6);
    let out = run(&s, always(Degradation::TemporalMisalignment, 3));
    let cfg = PairingConfig::default();
    for p in &out[1..] {
        let Detail::TimeShift { shift_ns } = p.applied[0].detail else {
            panic!()
        };
        assert!(
            shift_ns.abs() >= 25_000_000 && shift_ns.abs() <= 50_000_000,
            "{shift_ns}"
        );
        let times: Vec<i64> = cfg
            .imu_window
            .sample_times_ns(p.pair.prev.t_ns, p.pair.curr.t_ns)
            .iter()
            .map(|t| t + shift_ns)
            .collect();
        let expected = selectfusion::data::resample_imu_window(&s.imu_all(), &times).unwrap();
        assert_eq!(p.pair.imu_window, expected);
    }
    let mut zero = always(Degradation::TemporalMisalignment, 3);
    zero.temporal = TemporalModel::ZeroSamples;
    let out = run(&s, zero);
    let zeroed: usize = out
        .iter()
        .map(|p| {
            p.pair
                .imu_window
                .iter()
                .filter(|x| x.accel_m_per_s2.norm() == 0.0)
                .count()
        })
        .sum();
    let total: usize = out.iter().map(|p| p.pair.imu_window.len()).sum();
    assert!(
        zeroed > total / 5 && zeroed < total * 4 / 5,
        "about half zeroed: {zeroed}/{total}"
    );
}

#[test]
fn blur_follows_ego_motion_and_the_box_option_matches_the_authors() {
    let s = seq(4);
    let clean = clean_pairs(&s);
    let out = run(&s, always(Degradation::Blur, 5));
    for (a, b) in out.iter().zip(&clean) {
        let Detail::Exposure { max_shift_px, .. } = a.applied[0].detail else {
            panic!("{:?}", a.applied)
        };
        assert!(max_shift_px > 0.5, "a moving camera blurs: {max_shift_px}");
        let (x, y) = (
            a.pair.curr.image.as_ref().unwrap(),
            b.curr.image.as_ref().unwrap(),
        );
        assert_ne!(x, y);
        // Blur lowers the gradient energy.
        let grad = |im: &selectfusion::sensors::Image| {
            im.data
                .windows(4)
                .map(|w| (w[3] as i32 - w[0] as i32).unsigned_abs() as u64)
                .sum::<u64>()
        };
        assert!(grad(x) < grad(y));
    }
    let mut boxed = always(Degradation::Blur, 3);
    boxed.blur = BlurModel::Box;
    let out = run(&s, boxed);
    let Detail::BoxBlur { side_px } = out[0].applied[0].detail else {
        panic!()
    };
    assert_eq!(
        side_px, 5,
        "15 px at 512 px width is about 4 at 128, made odd"
    );
}

#[test]
fn schedules_are_seeded_and_independent_per_type() {
    let s = seq(40);
    let mut cfg = DegradeConfig::parse_cli("occlusion=0.3,imu-noise=0.3", 5).unwrap();
    let a: Vec<Vec<Degradation>> = run(&s, cfg.clone())
        .iter()
        .map(|p| p.applied.iter().map(|x| x.kind).collect())
        .collect();
    let b: Vec<Vec<Degradation>> = run(&s, cfg.clone())
        .iter()
        .map(|p| p.applied.iter().map(|x| x.kind).collect())
        .collect();
    assert_eq!(a, b, "same seed, same schedule");
    let occl = |v: &Vec<Vec<Degradation>>| {
        v.iter()
            .map(|x| x.contains(&Degradation::Occlusion))
            .collect::<Vec<_>>()
    };
    // Adding another type does not move occlusion's draws.
    cfg.upsert(DegradationSpec {
        kind: Degradation::Blur,
        probability: 0.5,
        severity: 2,
        frames: None,
        severity_mode: SeverityMode::Static,
    });
    let c: Vec<Vec<Degradation>> = run(&s, cfg.clone())
        .iter()
        .map(|p| p.applied.iter().map(|x| x.kind).collect())
        .collect();
    assert_eq!(occl(&a), occl(&c));
    let n = occl(&a).iter().filter(|x| **x).count();
    assert!((4..=22).contains(&n), "about 30% of 39 pairs, got {n}");
    cfg.seed = 6;
    let d: Vec<Vec<Degradation>> = run(&s, cfg)
        .iter()
        .map(|p| p.applied.iter().map(|x| x.kind).collect())
        .collect();
    assert_ne!(occl(&a), occl(&d), "another seed, another schedule");
}

#[test]
fn windows_ramps_and_live_changes() {
    let s = seq(30);
    let cfg = DegradeConfig::parse_cli("missing-image=1@10-19", 1).unwrap();
    let out = run(&s, cfg);
    for p in &out {
        let k = p.pair.curr.index;
        assert_eq!(
            p.has(Degradation::MissingImage),
            (10..=19).contains(&k),
            "frame {k}"
        );
    }
    let mut ramp = DegradeConfig::clean(1);
    ramp.upsert(DegradationSpec {
        kind: Degradation::ImageNoise,
        probability: 1.0,
        severity: 5,
        frames: Some([0, 20]),
        severity_mode: SeverityMode::Ramp,
    });
    let sev: Vec<(usize, u8)> = run(&s, ramp)
        .iter()
        .filter_map(|p| p.applied.first().map(|a| (a.frame, a.severity)))
        .collect();
    assert_eq!(
        sev.len(),
        20,
        "frames 1-20 of the window (frame 0 starts no pair)"
    );
    assert_eq!(sev[0], (1, 1), "the ramp starts low");
    assert_eq!(sev[9], (10, 5), "and peaks mid-window");
    assert_eq!(sev[19], (20, 1));
    // A live change affects the next frame.
    let mut stream = DegradedPairs::new(&s, DegradeConfig::clean(1), PairingConfig::default());
    assert!(stream.next().unwrap().unwrap().applied.is_empty());
    stream.set_config(DegradeConfig::parse_cli("imu-missing=1", 1).unwrap());
    assert!(stream.next().unwrap().unwrap().has(Degradation::ImuMissing));
}

#[test]
fn frame_drop_spans_two_intervals_and_frozen_repeats() {
    let s = seq(12);
    let cfg = DegradeConfig::parse_cli("frame-drop=1@5-5", 2).unwrap();
    let out = run(&s, cfg);
    assert_eq!(out.len(), 10);
    let p = out.iter().find(|p| p.has(Degradation::FrameDrop)).unwrap();
    assert_eq!((p.pair.prev.index, p.pair.curr.index), (4, 6));
    assert_eq!(p.pair.imu_window.len(), 11);
    assert_eq!(
        p.pair.imu_window[10].t_ns - p.pair.imu_window[0].t_ns,
        200_000_000
    );
    let out = run(
        &s,
        DegradeConfig::parse_cli("frozen-frame=1@3-3", 2).unwrap(),
    );
    let p = out
        .iter()
        .find(|p| p.has(Degradation::FrozenFrame))
        .unwrap();
    assert_eq!(p.pair.curr.image, p.pair.prev.image);
}

#[test]
fn lidar_depth_and_other_imu_types_change_their_sensor_only() {
    let s = seq(3);
    let clean = clean_pairs(&s);
    for (kind, check) in [
        (Degradation::LidarPointDropout, "lidar"),
        (Degradation::LidarBeamDropout, "lidar"),
        (Degradation::LidarNoise, "lidar"),
        (Degradation::DepthHoles, "depth"),
        (Degradation::DepthNoise, "depth"),
        (Degradation::ImuScale, "imu"),
        (Degradation::ImuBiasDrift, "imu"),
        (Degradation::ImuBias, "imu"),
        (Degradation::ImuSaturation, "imu"),
        (Degradation::ImuDropout, "imu"),
        (Degradation::ImageNoise, "image"),
        (Degradation::Brightness, "image"),
        (Degradation::Darkness, "image"),
    ] {
        let out = run(&s, always(kind, 4));
        let (a, b) = (&out[1], &clean[1]);
        assert!(a.has(kind), "{kind}");
        assert_eq!(
            a.pair.curr.lidar != b.curr.lidar,
            check == "lidar",
            "{kind} lidar"
        );
        assert_eq!(
            a.pair.curr.depth != b.curr.depth,
            check == "depth",
            "{kind} depth"
        );
        assert_eq!(
            a.pair.imu_window != b.imu_window,
            check == "imu",
            "{kind} imu"
        );
        assert_eq!(
            a.pair.curr.image != b.curr.image,
            check == "image",
            "{kind} image"
        );
    }
    let out = run(&s, always(Degradation::LidarBeamDropout, 3));
    let before = clean[0].curr.lidar.as_ref().unwrap().points_in_lidar.len();
    let after = out[0]
        .pair
        .curr
        .lidar
        .as_ref()
        .unwrap()
        .points_in_lidar
        .len();
    assert!(
        after < before * 85 / 100 && after > before / 2,
        "8 of 32 beams: {after} of {before}"
    );
}

#[test]
fn presets_cli_syntax_files_and_errors() {
    let v = DegradeConfig::preset("vision", 0).unwrap();
    assert_eq!(
        v.specs
            .iter()
            .map(|s| (s.kind, s.probability))
            .collect::<Vec<_>>(),
        vec![
            (Degradation::Occlusion, 0.1),
            (Degradation::Blur, 0.1),
            (Degradation::MissingImage, 0.1)
        ]
    );
    let all = DegradeConfig::preset("all", 0).unwrap();
    assert_eq!(all.specs.len(), 7);
    assert!(
        all.specs
            .iter()
            .all(|s| s.probability == 0.05 && s.severity == 3)
    );
    assert_eq!(
        DegradeConfig::preset("imu-noise", 0).unwrap().specs[0].probability,
        0.3
    );
    let e = DegradeConfig::preset("rain", 0).unwrap_err().to_string();
    assert!(
        e.contains("rain") && e.contains("vision") && e.contains("occlusion"),
        "{e}"
    );
    let c = DegradeConfig::parse_cli("occlusion=0.1,imu-noise=0.05:3", 0).unwrap();
    assert_eq!(c.spec(Degradation::ImuNoise).unwrap().probability, 0.05);
    let e = DegradeConfig::parse_cli("fog=0.1", 0)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("fog") && e.contains("temporal-misalignment") && e.contains("depth-noise"),
        "{e}"
    );
    let e = DegradeConfig::parse_cli("blur=1.5", 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("blur") && e.contains("[0, 1]"), "{e}");
    let e = DegradeConfig::parse_cli("blur=0.5:9", 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("severity 9"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let toml_path = dir.path().join("d.toml");
    std::fs::write(&toml_path, "seed = 4\nblur = \"box\"\n[[degradation]]\nkind = \"occlusion\"\nprobability = 0.2\nframes = [10, 20]\n").unwrap();
    let t = DegradeConfig::from_file(&toml_path).unwrap();
    assert_eq!(
        (t.seed, t.blur, t.specs[0].severity, t.specs[0].frames),
        (4, BlurModel::Box, 3, Some([10, 20]))
    );
    let json_path = dir.path().join("d.json");
    std::fs::write(&json_path, serde_json::to_string(&t).unwrap()).unwrap();
    assert_eq!(DegradeConfig::from_file(&json_path).unwrap(), t);
    std::fs::write(
        &toml_path,
        "[[degradation]]\nkind = \"snow\"\nprobability = 0.2\n",
    )
    .unwrap();
    let e = DegradeConfig::from_file(&toml_path)
        .unwrap_err()
        .to_string();
    assert!(e.contains("d.toml") && e.contains("snow"), "{e}");
}

#[test]
fn imu_bias_adds_one_offset_per_pair_with_the_turn_on_spread() {
    let mut spec = SyntheticSpec::new(World::Driving, 21, 201);
    spec.width = 32;
    spec.height = 16;
    spec.lidar = false;
    let s = spec.build().unwrap();
    let clean = clean_pairs(&s);
    // Severity 3: twice the turn-on standard deviations (2e-3 rad/s, 0.03 m/s^2 per axis).
    let out = run(&s, always(Degradation::ImuBias, 3));
    let mut gyro_sq = 0.0;
    let mut accel_sq = 0.0;
    let mut n = 0.0;
    for (a, b) in out.iter().zip(&clean) {
        let reported = a
            .applied
            .iter()
            .find_map(|x| match x.detail {
                Detail::GyroBias { bias_rad_per_s } if x.kind == Degradation::ImuBias => {
                    Some(bias_rad_per_s)
                }
                _ => None,
            })
            .expect("every pair reports its bias");
        let dg0 = a.pair.imu_window[0].gyro_rad_per_s - b.imu_window[0].gyro_rad_per_s;
        let da0 = a.pair.imu_window[0].accel_m_per_s2 - b.imu_window[0].accel_m_per_s2;
        for (x, y) in a.pair.imu_window.iter().zip(&b.imu_window) {
            assert!((x.gyro_rad_per_s - y.gyro_rad_per_s - dg0).norm() < 1e-12);
            assert!((x.accel_m_per_s2 - y.accel_m_per_s2 - da0).norm() < 1e-12);
        }
        for i in 0..3 {
            assert!((dg0[i] - reported[i]).abs() < 1e-12);
        }
        gyro_sq += dg0.norm_squared();
        accel_sq += da0.norm_squared();
        n += 3.0;
    }
    // 600 draws per sensor: the sample standard deviation within 10% of the model's.
    let gyro_std = (gyro_sq / n).sqrt();
    let accel_std = (accel_sq / n).sqrt();
    assert!((gyro_std / 4e-3 - 1.0).abs() < 0.1, "gyro std {gyro_std}");
    assert!(
        (accel_std / 0.06 - 1.0).abs() < 0.1,
        "accel std {accel_std}"
    );
}
