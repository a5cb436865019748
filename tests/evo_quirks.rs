//! Trajectory files as real tools write them (repeated timestamps, comments anywhere, CRLF,
//! scientific notation, tabs, several spaces, trailing whitespace, EuRoC CSV with spaces after
//! commas) give evo 1.38.1's numbers: tests/evo/golden.json, made by tests/evo/make_golden.py.

use selectfusion::eval::{
    Alignment, EvalConfig, EvalReport, TrajectoryFormat, evaluate, read_trajectory,
    read_trajectory_file,
};
use std::path::PathBuf;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/evo")
        .join(name)
}

fn golden() -> serde_json::Value {
    let text = std::fs::read_to_string(fixture("golden.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn report(case: &serde_json::Value, alignment: Alignment) -> EvalReport {
    let format = match case["format"].as_str().unwrap() {
        "tum" => TrajectoryFormat::Tum,
        "euroc" => TrajectoryFormat::Euroc,
        f => panic!("format {f}"),
    };
    let read = |key: &str| {
        let path = fixture(case[key].as_str().unwrap());
        read_trajectory(&path, format, None).unwrap_or_else(|e| panic!("{}: {e}", case["name"]))
    };
    let cfg = EvalConfig {
        alignment,
        max_diff_ns: 10_000_000,
        ..Default::default()
    };
    evaluate(&read("reference"), &read("estimate"), &cfg).unwrap()
}

/// evo prints six decimals; agree to well below that.
fn close(name: &str, what: &str, ours: f64, evo: &serde_json::Value) {
    let evo = evo.as_f64().unwrap();
    assert!(
        (ours - evo).abs() <= 1e-9 + 1e-7 * evo.abs(),
        "{name}: {what} {ours} vs evo {evo}"
    );
}

#[test]
fn every_quirk_gives_evos_numbers() {
    let g = golden();
    assert_eq!(g["evo"], "1.38.1");
    let cases = g["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 12);
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let none = report(case, Alignment::None);
        assert_eq!(
            none.matched as u64,
            case["matched"].as_u64().unwrap(),
            "{name}"
        );
        close(
            name,
            "ATE none",
            none.ate.translation_m.rmse,
            &case["ate_none_rmse_m"],
        );
        close(
            name,
            "RPE t",
            none.rpe.translation_m.rmse,
            &case["rpe_translation_rmse_m"],
        );
        close(
            name,
            "RPE r",
            none.rpe.rotation_deg.rmse,
            &case["rpe_rotation_rmse_deg"],
        );
        let se3 = report(case, Alignment::Se3);
        close(
            name,
            "ATE se3",
            se3.ate.translation_m.rmse,
            &case["ate_se3_rmse_m"],
        );
        close(
            name,
            "ATE se3 rot",
            se3.ate.rotation_deg.rmse,
            &case["ate_se3_rotation_rmse_deg"],
        );
        let sim3 = report(case, Alignment::Sim3);
        close(
            name,
            "ATE sim3",
            sim3.ate.translation_m.rmse,
            &case["ate_sim3_rmse_m"],
        );
    }
}

#[test]
fn repeated_timestamps_change_the_numbers_and_are_counted() {
    let g = golden();
    let by_name = |n: &str| {
        g["cases"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["name"] == n)
            .unwrap()
            .clone()
    };
    // The repeats carry moved poses, so which one is associated shows in the error.
    assert_ne!(
        by_name("canonical")["ate_se3_rmse_m"],
        by_name("repeated_reference")["ate_se3_rmse_m"]
    );
    let file =
        read_trajectory_file(&fixture("gt_repeats.tum"), TrajectoryFormat::Tum, None).unwrap();
    let r = file.repeated_stamps.unwrap();
    // Repeats after frames 20, 21, 45, 80, 81, 82, 120, 149; line 1 is frame 0.
    assert_eq!((r.count, r.first_line), (8, 22));
    let canonical = read_trajectory_file(&fixture("gt.tum"), TrajectoryFormat::Tum, None).unwrap();
    assert_eq!(canonical.repeated_stamps, None);
}

#[test]
fn timestamps_that_go_back_are_still_refused() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(fixture("est.tum")).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines.swap(10, 11);
    let path = dir.path().join("back.tum");
    std::fs::write(&path, lines.join("\n")).unwrap();
    let err = read_trajectory(&path, TrajectoryFormat::Tum, None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("back.tum") && err.contains("non-monotonic"),
        "{err}"
    );
}
