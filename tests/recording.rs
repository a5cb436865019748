//! A written recording read back with the Rerun CLI of the pinned version (`pip install
//! rerun-sdk==0.36.3`, done by `.ci/run`): it verifies, and holds the entity paths, timelines'
//! row counts and series the pipeline computed.

use selectfusion::analysis::model_metrics;
use selectfusion::data::open_sequence;
use selectfusion::degrade::DegradeConfig;
use selectfusion::eval::KittiConfig;
use selectfusion::pipeline::{ModelRunner, run};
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

#[test]
fn recording_verifies_and_holds_what_the_pipeline_computed() {
    let models = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/models");
    let mut runners: Vec<ModelRunner> = ["vio-vision", "vio-hard"]
        .iter()
        .map(|m| ModelRunner::load(&models.join(format!("{m}.safetensors")), 0).unwrap())
        .collect();
    let seq = open_sequence(
        "synthetic:driving?seed=103&frames=31&width=192&height=64&lidar=0",
        &Default::default(),
    )
    .unwrap();
    let cfg = DegradeConfig::parse_cli("missing-image=1@10-12", 0).unwrap();
    let results = run(seq.as_ref(), &mut runners, cfg.clone(), |_| {}).unwrap();
    assert_eq!(results.len(), 30);
    let metrics = model_metrics(
        &results,
        &runners,
        &KittiConfig {
            lengths_m: vec![10.0],
            ..Default::default()
        },
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rrd");
    record::write_run(&path, "test", &results, &runners, &cfg, &metrics).unwrap();
    assert!(!dir.path().join("run.rrd.tmp").exists());
    let p = path.to_str().unwrap();
    assert!(rerun_cli(&["rrd", "verify", p]).contains("verified without error"));
    // Rows per entity from `rerun rrd print` ("Chunk(..) with N rows (..) - /entity - data columns: [..]").
    let printed = rerun_cli(&["rrd", "print", p]);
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
}
