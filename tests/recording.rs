//! A written recording read back with the Rerun CLI of the pinned version (`pip install
//! rerun-sdk==0.36.3`, done by `.ci/run`): it verifies, and holds the entity paths, timelines'
//! row counts and series the pipeline computed.

use selectfusion::analysis::{ModelMetrics, model_metrics};
use selectfusion::data::{Sequence, open_sequence};
use selectfusion::degrade::DegradeConfig;
use selectfusion::eval::KittiConfig;
use selectfusion::pipeline::{FrameRecord, ModelRunner, run, run_into};
use selectfusion::record;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Command;

fn rerun_cli(args: &[&str]) -> String {
    let out = Command::new("rerun")
        .args(args)
        .output()
        .expect("the rerun CLI must be installed: pip install rerun-sdk==0.36.3");
    assert!(
        out.status.success(),
        "rerun {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr)
}

/// A run of the shipped `models` over `spec` under `cfg`, ready to be recorded.
struct Run {
    seq: Box<dyn Sequence>,
    model_paths: Vec<PathBuf>,
    runners: Vec<ModelRunner>,
    results: Vec<FrameRecord>,
    cfg: DegradeConfig,
}

impl Run {
    fn new(models: &[&str], spec: &str, cfg: DegradeConfig) -> Self {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/models");
        let model_paths: Vec<PathBuf> = models
            .iter()
            .map(|m| dir.join(format!("{m}.safetensors")))
            .collect();
        let mut runners = load(&model_paths);
        let seq = open_sequence(spec, &Default::default()).unwrap();
        let results = run(seq.as_ref(), &mut runners, cfg.clone(), |_| {}).unwrap();
        Self {
            seq,
            model_paths,
            runners,
            results,
            cfg,
        }
    }

    /// Runs again (fresh models, the same seeds), recording each frame to `sink` as it passes.
    fn write(
        &self,
        sink: record::RecordSink,
        metrics: &[ModelMetrics],
    ) -> Result<(), record::RecordError> {
        self.write_with(sink, metrics, record::ImageOptions::default())
    }

    fn write_with(
        &self,
        sink: record::RecordSink,
        metrics: &[ModelMetrics],
        images: record::ImageOptions,
    ) -> Result<(), record::RecordError> {
        let mut runners = load(&self.model_paths);
        let ctx = record::RunContext {
            sequence_name: "test",
            calibration: &self.seq.info().calibration,
            degrade: &self.cfg,
            inference_seed: 0,
            images,
            kitti: selectfusion::eval::KittiConfig {
                lengths_m: vec![10.0],
                ..Default::default()
            },
        };
        let mut recorder = record::RunRecorder::start(&sink, &ctx, &runners)?;
        let results = run_into(
            self.seq.as_ref(),
            &mut runners,
            self.cfg.clone(),
            &mut recorder,
        )
        .expect("the run itself");
        assert_eq!(results.len(), self.results.len(), "a rerun is the same run");
        recorder.finish(&results, &runners, metrics)
    }
}

fn load(paths: &[PathBuf]) -> Vec<ModelRunner> {
    paths
        .iter()
        .map(|p| ModelRunner::load(p, 0).unwrap())
        .collect()
}

#[test]
#[ignore = "full tier: needs the Rerun CLI 0.36.3, which .ci/test installs"]
fn recording_verifies_and_holds_what_the_pipeline_computed() {
    let recorded = Run::new(
        &["vio-vision", "vio-hard"],
        "synthetic:driving?seed=103&frames=31&width=192&height=64&lidar=0",
        DegradeConfig::parse_cli("missing-image=1@10-12", 0).unwrap(),
    );
    let results = &recorded.results;
    assert_eq!(results.len(), 30);
    let metrics = model_metrics(
        results,
        &recorded.runners,
        &KittiConfig {
            lengths_m: vec![10.0],
            ..Default::default()
        },
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rrd");
    recorded
        .write(record::RecordSink::File(path.clone()), &metrics)
        .unwrap();
    assert!(!dir.path().join("run.rrd.tmp").exists());
    let p = path.to_str().unwrap();
    assert!(rerun_cli(&["rrd", "verify", p]).contains("verified without error"));
    // Rows per entity from `rerun rrd print` ("Chunk(..) with N rows (..) - /entity - data columns: [..]").
    let printed = rerun_cli(&["rrd", "print", p]);
    let rows = rows_per_entity(&printed);
    let expect = |entity: &str| {
        *rows
            .get(entity)
            .unwrap_or_else(|| panic!("missing {entity} in {:?}", rows.keys().collect::<Vec<_>>()))
    };
    assert_eq!(expect(&format!("/{}", record::CAMERA_IMAGE)), 30);
    assert_eq!(
        expect(&format!("/{}", record::WORLD_GROUND_TRUTH)),
        1,
        "static trajectory"
    );
    assert_eq!(expect(&format!("/{}", record::WORLD_GROUND_TRUTH_POSE)), 30);
    for m in ["vio-vision", "vio-hard"] {
        assert_eq!(expect(&format!("/{}", record::strategy_trajectory(m))), 1);
        // Static: the error-coloured trajectory and the KITTI errors per segment length.
        assert_eq!(
            expect(&format!("/{}", record::local_error_trajectory(m))),
            1
        );
        assert_eq!(
            expect(&format!("/{}", record::segment_errors(m, "t_rel"))),
            1
        );
        assert_eq!(
            expect(&format!("/{}", record::segment_errors(m, "r_rel"))),
            1
        );
        assert_eq!(expect(&format!("/{}", record::strategy_pose(m))), 30);
        assert_eq!(
            expect(&format!("/{}", record::error_series(m, "translation"))),
            30
        );
    }
    assert_eq!(
        expect(&format!("/{}", record::mask_rate("vio-hard", "visual"))),
        30
    );
    assert_eq!(
        expect(&format!("/{}", record::mask_rate("vio-hard", "inertial"))),
        30
    );
    assert!(
        !rows.contains_key(&format!("/{}", record::mask_rate("vio-vision", "visual"))),
        "single-modality models have no masks"
    );
    assert_eq!(
        expect(&format!("/{}", record::degradation_lane("missing-image"))),
        30
    );
    assert_eq!(
        expect(&format!("/{}", record::DEGRADATION_EVENTS)),
        3,
        "frames 10-12"
    );
    assert_eq!(expect(&format!("/{}", record::ANALYSIS_METRICS)), 1);
    // The camera frustum: a static pinhole plus one pose per frame.
    assert_eq!(expect(&format!("/{}", record::WORLD_CAMERA)), 31);
    assert_eq!(expect(&format!("/{}", record::mask_heatmap("vio-hard"))), 1);
    assert!(!rows.contains_key(&format!("/{}", record::mask_heatmap("vio-vision"))));
    for motion in ["rotation", "translation"] {
        for md in ["visual", "inertial"] {
            assert_eq!(
                expect(&format!(
                    "/{}",
                    record::correlation_scatter("vio-hard", motion, md)
                )),
                1
            );
            assert_eq!(
                expect(&format!(
                    "/{}",
                    record::correlation_binned("vio-hard", motion, md)
                )),
                1
            );
        }
    }
    assert!(
        rows.contains_key("/viewport"),
        "the default blueprint is stored"
    );

    // Values: the logged series are the pipeline's numbers.
    let full = rerun_cli(&["rrd", "print", "-vvv", p]);
    let hard = 1;
    let terr = scalar_series(&full, &record::error_series("vio-hard", "translation"));
    let inertial = scalar_series(&full, &record::mask_rate("vio-hard", "inertial"));
    let lane = scalar_series(&full, &record::degradation_lane("missing-image"));
    assert_eq!((terr.len(), inertial.len(), lane.len()), (30, 30, 30));
    // Series carry all three timelines (frame, sensor time, travelled distance).
    for tl in [record::TIMELINE_TIME, record::TIMELINE_DISTANCE] {
        assert!(full.contains(&format!("index_name: {tl}")), "timeline {tl}");
    }
    for (k, r) in results.iter().enumerate() {
        let frame = r.pair.curr.index as i64;
        let e = r.pair.world_from_curr.unwrap().inverse() * r.models[hard].world_from_body;
        assert_eq!(terr[k].0, frame);
        assert!(
            (terr[k].1 - e.translation.vector.norm()).abs() < 1e-9,
            "frame {frame}"
        );
        let rate = r.models[hard].selection_rates.as_ref().unwrap()[1] as f64;
        assert!((inertial[k].1 - rate).abs() < 1e-6, "frame {frame}");
        let degraded = (10..=12).contains(&frame);
        assert_eq!(lane[k].1, degraded as u8 as f64, "frame {frame}");
    }
}

#[test]
#[ignore = "full tier: needs the Rerun CLI 0.36.3, which .ci/test installs"]
fn lidar_runs_record_point_clouds_every_other_frame() {
    let recorded = Run::new(
        &["lvo-hard"],
        "synthetic:driving?seed=103&frames=11&width=192&height=64",
        DegradeConfig::clean(0),
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lvo.rrd");
    recorded
        .write(record::RecordSink::File(path.clone()), &[])
        .unwrap();
    let p = path.to_str().unwrap();
    assert!(rerun_cli(&["rrd", "verify", p]).contains("verified without error"));
    let rows = rows_per_entity(&rerun_cli(&["rrd", "print", p]));
    // Frames 1..=10 logged; LIDAR on the even ones.
    assert_eq!(
        rows.get(&format!("/{}", record::WORLD_LIDAR_POINTS)),
        Some(&5)
    );
    assert_eq!(rows.get(&format!("/{}", record::WORLD_LIDAR)), Some(&5));
}

/// Rows per entity from `rerun rrd print` ("Chunk(..) with N rows (..) - /entity - data
/// columns: [..]").
fn rows_per_entity(printed: &str) -> BTreeMap<String, usize> {
    let mut rows: BTreeMap<String, usize> = BTreeMap::new();
    for line in printed.lines().filter(|l| l.starts_with("Chunk(")) {
        let n: usize = line
            .split(" with ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or(0);
        if let Some(entity) = line.split(" - ").nth(1) {
            *rows.entry(entity.trim().to_string()).or_default() += n;
        }
    }
    rows
}

/// `(frame, value)` rows of a scalar series from `rerun rrd print -vvv`: under the entity's
/// chunk header, the column header row names the columns (`RowId ┆ distance_cm ┆ frame ┆ time ┆
/// Scalars:scalars`), data rows start with `row_`.
fn scalar_series(printed: &str, entity: &str) -> Vec<(i64, f64)> {
    let header = format!(" - /{entity} - ");
    let cells = |line: &str| -> Vec<String> {
        line.split('┆')
            .map(|c| {
                c.trim_matches(|ch: char| ch.is_whitespace() || ch == '│')
                    .to_string()
            })
            .collect()
    };
    let mut out = Vec::new();
    let (mut inside, mut frame_col, mut value_col) = (false, None, None);
    for line in printed.lines() {
        if line.starts_with("Chunk(") {
            inside = line.contains(&header);
            (frame_col, value_col) = (None, None);
            continue;
        }
        if !inside {
            continue;
        }
        let c = cells(line);
        if c.first().is_some_and(|x| x == "RowId") {
            frame_col = c.iter().position(|x| x == "frame");
            value_col = c.iter().position(|x| x == "Scalars:scalars");
        } else if c.first().is_some_and(|x| x.starts_with("row_"))
            && let (Some(f), Some(v)) = (frame_col, value_col)
        {
            let v = c[v].trim_start_matches('[').trim_end_matches(']');
            out.push((c[f].parse().unwrap(), v.parse().unwrap()));
        }
    }
    out
}

#[test]
#[ignore = "full tier: needs the Rerun CLI 0.36.3, which .ci/test installs"]
fn streams_to_a_running_viewer() {
    // A headless Rerun gRPC server of the pinned version on a free local port.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut server = Command::new("rerun")
        .args([
            "--serve-grpc",
            "--bind",
            "127.0.0.1",
            "--port",
            &port.to_string(),
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("the rerun CLI must be installed: pip install rerun-sdk==0.36.3");
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    // Wait until it listens.
    for _ in 0..100 {
        if std::net::TcpStream::connect(("127.0.0.1", port)).is_ok() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let recorded = Run::new(
        &["vio-hard"],
        "synthetic:driving?seed=103&frames=6&width=192&height=64&lidar=0",
        DegradeConfig::clean(0),
    );
    let sent = recorded.write(record::RecordSink::Connect(url), &[]);
    let _ = server.kill();
    let _ = server.wait();
    sent.unwrap();
}
