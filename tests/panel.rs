//! The live panel driven headless with egui_kittest: the worker loads, steps, reacts to a
//! degradation toggled in the UI, runs the clean comparison, and the main view matches its
//! image snapshot (`UPDATE_SNAPSHOTS=1 cargo test --release --test panel` rewrites it).

use eframe::egui;
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use selectfusion::app::{COMPARE, PanelApp, PanelSettings, SAVE, STEP};
use selectfusion::data::open_sequence;
use selectfusion::degrade::{Degradation, DegradeConfig};
use selectfusion::pipeline::{ModelRunner, run};
use std::path::PathBuf;
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(60);

const SEQUENCE: &str = "synthetic:driving?seed=104&frames=40&width=192&height=64&lidar=0";

fn model_paths() -> Vec<PathBuf> {
    let models = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/models");
    ["vio-vision", "vio-direct", "vio-soft", "vio-hard"]
        .iter()
        .map(|m| models.join(format!("{m}.safetensors")))
        .collect()
}

fn harness() -> Harness<'static, PanelApp> {
    let settings = PanelSettings {
        sequence: SEQUENCE.into(),
        models: model_paths(),
        ..PanelSettings::default()
    };
    let mut h = Harness::builder()
        .with_size(egui::vec2(1400.0, 900.0))
        .wgpu()
        .build_eframe(move |cc| PanelApp::new(settings, None, &cc.egui_ctx));
    h.state_mut().show_timing = false;
    assert!(h.state_mut().wait_until(WAIT, |a| a.models.len() == 4));
    h.step();
    h
}

fn step_frames(h: &mut Harness<'static, PanelApp>, n: usize) {
    let want = h.state().frames.len() + n;
    for _ in 0..n {
        h.get_by_label(STEP).click();
        h.step();
    }
    assert!(h.state_mut().wait_until(WAIT, |a| a.frames.len() >= want));
    h.step();
    assert_eq!(h.state().frames.len(), want);
}

#[test]
#[ignore = "full tier: needs a Vulkan driver (lavapipe), which .ci/test installs"]
fn panel_steps_toggles_a_degradation_and_compares_with_the_clean_stream() {
    let mut h = harness();
    assert_eq!(h.state().status, "4 models on 40 frames");
    step_frames(&mut h, 3);
    assert!(h.state().frames.iter().all(|f| f.applied.is_empty()));
    assert!(h.state().degraded_windows().is_empty());

    // Toggle missing images in the left panel; make it certain, then step.
    h.get_by_label("missing-image").click();
    h.step();
    let k = Degradation::ALL
        .iter()
        .position(|d| *d == Degradation::MissingImage)
        .unwrap();
    assert!(h.state().settings.degradations[k].enabled);
    h.state_mut().settings.degradations[k].probability = 1.0;
    h.state_mut().degradations_changed();
    // The clean comparison starts from the current state.
    h.get_by_label(COMPARE).click();
    h.step();
    step_frames(&mut h, 4);
    assert!(h.state_mut().wait_until(WAIT, |a| a.clean.len() == 4));
    h.step();
    let app = h.state();
    for f in &app.frames[3..] {
        assert_eq!(f.applied, vec!["missing-image"], "frame {}", f.frame);
    }
    // Only the newest frame keeps its image (the one shown); it is black.
    let (last, earlier) = app.frames.split_last().unwrap();
    let (_, _, rgb) = last.image.as_ref().unwrap();
    assert!(rgb.iter().all(|&v| v == 0), "the image is missing");
    assert!(
        earlier.iter().all(|f| f.image.is_none()),
        "earlier images are let go"
    );
    assert_eq!(app.degraded_windows(), vec![(4.0, 7.0)]);
    // The clean run covers the same frames, undegraded, and its estimates differ.
    assert_eq!(app.clean.len(), 4);
    for (c, f) in app.clean.iter().zip(&app.frames[3..]) {
        assert_eq!(c.frame, f.frame);
        assert!(c.applied.is_empty());
        assert_eq!(c.ground_truth, f.ground_truth);
    }
    // The clean run is exactly the models on the clean stream from the start (the first three
    // pairs were clean, so the comparison resumed the same states a clean run has there).
    let seq = open_sequence(SEQUENCE, &Default::default()).unwrap();
    let mut runners: Vec<ModelRunner> = model_paths()
        .iter()
        .map(|p| ModelRunner::load(p, 0).unwrap())
        .collect();
    let reference = run(seq.as_ref(), &mut runners, DegradeConfig::clean(0), |_| {}).unwrap();
    for (c, r) in app.clean.iter().zip(&reference[3..]) {
        assert_eq!(c.frame, r.pair.curr.index);
        for (m, (view, frame)) in c.models.iter().zip(&r.models).enumerate() {
            let t = frame.world_from_body.translation.vector;
            assert_eq!(
                view.position,
                [t.x, t.y, t.z],
                "model {m}, frame {}",
                c.frame
            );
        }
    }
    let vision = 0;
    assert_ne!(
        app.clean[3].models[vision].position, app.frames[6].models[vision].position,
        "the vision-only model sees the images only on the clean stream"
    );
    // Masked models report rates in [0, 1] for both modalities.
    let hard = 3;
    let rates = app.frames[6].models[hard].rates.as_ref().unwrap();
    assert_eq!(rates.len(), 2);
    assert!(rates.iter().all(|r| (0.0..=1.0).contains(r)));
    // "Save recording" writes what was processed through the run writer.
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("panel.rrd");
    h.state_mut().save_path = rrd.display().to_string();
    h.get_by_label(SAVE).click();
    h.step();
    assert!(
        h.state_mut()
            .wait_until(WAIT, |a| a.status.contains("written")
                || a.status.starts_with("error"))
    );
    assert_eq!(
        h.state().status,
        format!("7 frame pairs written to {}", rrd.display())
    );
    assert!(std::fs::metadata(&rrd).unwrap().len() > 10_000);
    // Fixed texts for the snapshot (the temporary path differs per run).
    h.state_mut().status = "comparing with the clean stream from here".into();
    h.state_mut().save_path = "recordings/panel.rrd".into();
    h.step();
    // A few hundred pixels may differ between Mesa versions (anti-aliased text edges).
    h.snapshot_options(
        "panel_main",
        &egui_kittest::SnapshotOptions::new().max_failed_pixels(400),
    );
}
