//! LIDAR layouts come from the data: readers say which sensor the scans are from, models
//! remember the layout they learned, and a model fed scans of another layout reprojects them or
//! fails naming both layouts.

use selectfusion::data::{OpenOptions, open_sequence};
use selectfusion::pipeline::{LidarLayoutUse, ModelRunner, PipelineError, check_lidar_layout};
use selectfusion::sensors::{Calibration, RangeProjection};
use std::path::PathBuf;

fn shipped(name: &str) -> ModelRunner {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("assets/models")
        .join(format!("{name}.safetensors"));
    ModelRunner::load(&path, 0).unwrap()
}

fn with_layout(layout: Option<RangeProjection>) -> Calibration {
    Calibration {
        body_from_lidar: Some(selectfusion::geometry::Pose::identity()),
        lidar_layout: layout,
        ..Calibration::default()
    }
}

#[test]
fn shipped_lidar_models_read_the_synthetic_32_beam_layout() {
    let m = shipped("lvo-hard");
    assert_eq!(m.config().lidar_layout, RangeProjection::HDL32);
    let seq = open_sequence(
        "synthetic:driving?seed=5&frames=3&width=64&height=24",
        &OpenOptions::default(),
    )
    .unwrap();
    assert_eq!(
        seq.info().calibration.lidar_layout,
        Some(RangeProjection::HDL32)
    );
    assert_eq!(
        check_lidar_layout(&seq.info().calibration, &m).unwrap(),
        LidarLayoutUse::Same
    );
    // Camera-only models do not care.
    assert_eq!(
        check_lidar_layout(
            &with_layout(Some(RangeProjection::HDL64)),
            &shipped("vio-hard")
        )
        .unwrap(),
        LidarLayoutUse::NotUsed
    );
}

#[test]
fn other_layouts_are_reprojected_or_refused_by_name() {
    let m = shipped("lvo-lidar");
    assert_eq!(
        check_lidar_layout(&with_layout(Some(RangeProjection::HDL64)), &m).unwrap(),
        LidarLayoutUse::Reprojected {
            from: RangeProjection::HDL64,
            to: RangeProjection::HDL32
        }
    );
    assert_eq!(
        check_lidar_layout(&with_layout(None), &m).unwrap(),
        LidarLayoutUse::Unknown
    );
    // A 16-beam sensor looking at +2..-8 degrees sees a quarter of the model's field of view.
    let narrow = RangeProjection {
        rows: 16,
        cols: 1024,
        elevation_max_deg: 2.0,
        elevation_min_deg: -8.0,
    };
    let err = check_lidar_layout(&with_layout(Some(narrow)), &m).unwrap_err();
    assert!(matches!(err, PipelineError::LidarLayout(_)));
    let text = err.to_string();
    assert!(
        text.contains("lvo-lidar")
            && text.contains("32 beams from +10.67 to -30.67 deg, 512 columns")
            && text.contains("16 beams from +2.00 to -8.00 deg, 1024 columns")
            && text.contains("24%"),
        "{text}"
    );
}
