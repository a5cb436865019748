//! `train --check` on recipes that point at the real samples in ../shared/data and on broken
//! ones: every problem names the sequence and what was expected, and nothing is trained.

use selectfusion::train::Recipe;
use selectfusion::train::check::check;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The shipped real-data recipe with its data entries replaced.
fn recipe_with(train: &[&str], validation: &[&str]) -> Recipe {
    let mut r = Recipe::from_file(&root().join("assets/recipes/reloc7s-rgb-frames.toml")).unwrap();
    r.data.train = train.iter().map(|s| s.to_string()).collect();
    r.data.validation = validation.iter().map(|s| s.to_string()).collect();
    r
}

fn in_root<T>(f: impl FnOnce() -> T) -> T {
    // Recipes name ../shared/data relative to the project root.
    std::env::set_current_dir(root()).unwrap();
    f()
}

#[test]
fn real_7scenes_recipe_passes_with_one_step() {
    let r =
        in_root(|| Recipe::from_file(Path::new("assets/recipes/reloc7s-rgb-frames.toml")).unwrap());
    let report = in_root(|| check(&r)).unwrap();
    assert!(report.problems.is_empty(), "{:?}", report.problems);
    assert_eq!(report.sequences.len(), 2);
    assert!(
        report.sequences[0].contains("500 frames, 640x480"),
        "{:?}",
        report.sequences
    );
    let loss = report.step_loss.unwrap();
    assert!(loss.is_finite() && loss > 0.0, "{loss}");
}

#[test]
fn real_euroc_excerpt_for_vio_is_checked() {
    let mut r = recipe_with(
        &["../shared/data/euroc_v1_01_micro?frames=30-70"],
        &["../shared/data/euroc_v1_01_micro?frames=71-94"],
    );
    r.task = selectfusion::model::Task::Vio;
    r.kind = selectfusion::model::ModelKind::Fused(selectfusion::model::Fusion::Hard);
    r.init_from = None;
    r.sequence_length = 3;
    let report = in_root(|| check(&r)).unwrap();
    assert!(report.problems.is_empty(), "{:?}", report.problems);
    assert!(
        report.sequences[0].contains("41 frames, 752x480"),
        "{:?}",
        report.sequences
    );
    assert!(report.step_loss.unwrap().is_finite());
}

#[test]
fn broken_recipes_name_each_problem() {
    let r = recipe_with(
        &[
            "../shared/data/no_such_folder",
            "../shared/data/7scenes_redkitchen_excerpt?frames=600-800",
            "../shared/data/7scenes_redkitchen_excerpt?frames=0-99",
        ],
        &["synthetic:room?seed=1&take=20&frames=20&width=64&height=64"],
    );
    let report = in_root(|| check(&r)).unwrap();
    let all = report.problems.join("\n");
    assert_eq!(report.problems.len(), 3, "{all}");
    assert!(all.contains("no_such_folder"), "{all}");
    assert!(
        all.contains("frames 600-800") && all.contains("700 frames"),
        "{all}"
    );
    assert!(
        all.contains("images are 64x64") && all.contains("640x480"),
        "{all}"
    );
    assert_eq!(report.step_loss, None, "nothing trained");
}

#[test]
fn paper_recipes_need_their_dataset_roots() {
    let path = root().join("assets/recipes/paper/vio-kitti-hard.toml");
    // SAFETY: the tests of this file set no other variable and read none of these.
    unsafe { std::env::remove_var("KITTI_RAW") };
    let err = Recipe::from_file(&path).unwrap_err().to_string();
    assert!(
        err.contains("${KITTI_RAW} is not set") && err.contains("data.train[0]"),
        "{err}"
    );
    for (file, var) in [
        ("vio-kitti-hard.toml", "KITTI_RAW"),
        ("lvo-kitti-hard.toml", "KITTI_ODOMETRY"),
        ("vio-euroc-hard.toml", "EUROC"),
        ("reloc-7scenes-hard.toml", "SEVEN_SCENES"),
    ] {
        unsafe { std::env::set_var(var, "/nonexistent/datasets") };
        let r = Recipe::from_file(&root().join("assets/recipes/paper").join(file)).unwrap();
        assert_eq!(r.preset, selectfusion::model::Preset::Paper);
        let report = check(&r).unwrap();
        assert!(!report.problems.is_empty(), "{file}");
        assert!(
            report
                .problems
                .iter()
                .all(|p| p.contains("/nonexistent/datasets")),
            "{file}: {:?}",
            report.problems
        );
    }
}
