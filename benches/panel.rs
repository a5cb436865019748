//! The live panel's throughput (run: `cargo bench --bench panel`): frame pairs per second with
//! three strategies (direct, soft, hard) live in the worker while the UI is drawn headless at
//! 60 Hz (egui_kittest, no renderer), the UI's frame time (time in `PanelApp::show`), and the same
//! models through the plain run loop, measured side by side in one run.

use eframe::egui;
use egui_kittest::Harness;
use selectfusion::app::{PanelApp, PanelSettings};
use selectfusion::data::open_sequence;
use selectfusion::degrade::DegradeConfig;
use selectfusion::pipeline::{ModelRunner, run};
use std::path::PathBuf;
use std::time::{Duration, Instant};

const FRAMES: usize = 300;

fn main() {
    let models: Vec<PathBuf> = ["vio-direct", "vio-soft", "vio-hard"]
        .iter()
        .map(|m| PathBuf::from(format!("assets/models/{m}.safetensors")))
        .collect();
    let sequence =
        format!("synthetic:driving?seed=101&frames={FRAMES}&width=192&height=64&lidar=0");
    let degrade = DegradeConfig::preset("all", 0).expect("preset");

    // Plain run loop.
    let seq = open_sequence(&sequence, &Default::default()).expect("sequence");
    let mut runners: Vec<ModelRunner> = models
        .iter()
        .map(|p| ModelRunner::load(p, 0).expect("model"))
        .collect();
    let start = Instant::now();
    let n = run(seq.as_ref(), &mut runners, degrade.clone(), |_| {})
        .expect("run")
        .len();
    let loop_fps = n as f64 / start.elapsed().as_secs_f64();

    // The panel: worker at full speed, UI drawn continuously.
    let mut settings = PanelSettings {
        sequence,
        models,
        speed_fps: 0.0,
        ..PanelSettings::default()
    };
    for d in settings.degradations.iter_mut() {
        if let Some(s) = degrade.specs.iter().find(|s| s.kind == d.kind) {
            d.enabled = true;
            d.probability = s.probability;
        }
    }
    let mut h = Harness::builder()
        .with_size(egui::vec2(1400.0, 900.0))
        .build_eframe(move |cc| PanelApp::new(settings, None, &cc.egui_ctx));
    assert!(
        h.state_mut()
            .wait_until(Duration::from_secs(60), |a| a.models.len() == 3)
    );
    h.state_mut().ui_seconds.clear();
    h.state_mut().set_playing(true);
    let start = Instant::now();
    // The UI at a 60 Hz display rate (eframe repaints on the worker's requests, vsynced).
    let frame = Duration::from_secs_f64(1.0 / 60.0);
    while !h.state().ended && start.elapsed() < Duration::from_secs(300) {
        let t = Instant::now();
        h.step();
        if let Some(rest) = frame.checked_sub(t.elapsed()) {
            std::thread::sleep(rest);
        }
    }
    let secs = start.elapsed().as_secs_f64();
    let app = h.state();
    let panel_fps = app.frames.len() as f64 / secs;
    let mut ui_ms: Vec<f64> = app.ui_seconds.iter().map(|s| s * 1000.0).collect();
    ui_ms.sort_by(f64::total_cmp);
    let q = |p: f64| ui_ms[((ui_ms.len() - 1) as f64 * p) as usize];
    println!("panel: {FRAMES}-frame drive, vio-direct + vio-soft + vio-hard, `all` degradations");
    println!("  run loop alone:        {loop_fps:6.1} pairs/s");
    println!(
        "  panel (worker + UI):   {panel_fps:6.1} pairs/s  ({:.2}x of the run loop)",
        panel_fps / loop_fps
    );
    println!(
        "  UI frame time:         median {:.2} ms, p95 {:.2} ms, max {:.2} ms over {} frames (final {} points per series)",
        q(0.5),
        q(0.95),
        q(1.0),
        ui_ms.len(),
        app.frames.len()
    );
}
