//! The live panel (`selectfusion app`): toggle degradations while models run side by side on
//! the same degraded stream, and watch trajectories, selection rates, errors, the motion
//! correlation and the masks change. The models run in [`worker`]; this module only draws.

mod error;
pub mod settings;
pub mod spool;
pub mod worker;

use crate::pipeline::ModelDescriptor;
use eframe::egui;
use egui::{Color32, Id};
use egui_plot::{Legend, Line, LineStyle, MarkerShape, Plot, PlotPoints, Points, Span};
pub use error::AppError;
pub use settings::{DegradationToggle, PanelSettings};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use worker::{Command, FrameView, Update, WorkerHandle};

/// Colour of the `i`-th strategy: the recordings' palette.
pub fn strategy_colour(i: usize) -> Color32 {
    let [r, g, b] = crate::record::COLOURS[i % crate::record::COLOURS.len()];
    Color32::from_rgb(r, g, b)
}

/// Label of the play/pause button when paused.
pub const PLAY: &str = "Play";
/// Label of the play/pause button when playing.
pub const PAUSE: &str = "Pause";
/// Label of the step button.
pub const STEP: &str = "Step";
/// Label of the clean-comparison button.
pub const COMPARE: &str = "Re-run from here: clean vs degraded";
/// Label of the save button.
pub const SAVE: &str = "Save recording";
/// Label of the stream button.
pub const STREAM: &str = "Stream to Rerun";
/// Label of the apply button (sequence / models).
pub const APPLY: &str = "Load sequence and models";

/// The panel's state.
pub struct PanelApp {
    /// What the user chose.
    pub settings: PanelSettings,
    settings_path: Option<PathBuf>,
    saved_settings: PanelSettings,
    worker: Option<WorkerHandle>,
    /// Loaded models.
    pub models: Vec<ModelDescriptor>,
    /// Frames of the sequence.
    pub total_frames: usize,
    /// Pairs of the live run, in order.
    pub frames: Vec<FrameView>,
    /// Pairs of the clean comparison run (after "re-run from here").
    pub clean: Vec<FrameView>,
    /// Whether the worker is playing.
    pub playing: bool,
    /// Whether the sequence has ended.
    pub ended: bool,
    /// Status line (last info or error).
    pub status: String,
    /// Where "Save recording" writes.
    pub save_path: String,
    /// Where "Stream to Rerun" connects.
    pub stream_url: String,
    texture: Option<egui::TextureHandle>,
    texture_frame: Option<usize>,
    available_models: Vec<PathBuf>,
    /// Recent UI frame times (seconds spent in `ui`), for the status line and the benchmark.
    pub ui_seconds: Vec<f64>,
    /// Whether the status line shows the measured rates (off for image snapshots).
    pub show_timing: bool,
    arrivals: Vec<Instant>,
}

impl PanelApp {
    /// A panel with `settings`, saving them to `settings_path` when they change; starts the
    /// worker at once.
    pub fn new(
        settings: PanelSettings,
        settings_path: Option<PathBuf>,
        ctx: &egui::Context,
    ) -> Self {
        // The shipped models, with the chosen ones under the names the settings use.
        let mut available_models = crate::shipped::available_models();
        for m in &settings.models {
            let canonical = std::fs::canonicalize(m).ok();
            match available_models.iter_mut().find(|a| {
                canonical.is_some() && std::fs::canonicalize(a.as_path()).ok() == canonical
            }) {
                Some(a) => *a = m.clone(),
                None => available_models.push(m.clone()),
            }
        }
        let mut app = Self {
            saved_settings: settings.clone(),
            settings,
            settings_path,
            worker: None,
            models: Vec::new(),
            total_frames: 0,
            frames: Vec::new(),
            clean: Vec::new(),
            playing: false,
            ended: false,
            status: String::new(),
            save_path: "recordings/panel.rrd".into(),
            stream_url: crate::record::RecordSink::DEFAULT_URL.into(),
            texture: None,
            texture_frame: None,
            available_models,
            ui_seconds: Vec::new(),
            show_timing: true,
            arrivals: Vec::new(),
        };
        app.restart(ctx);
        app
    }

    /// (Re)starts the worker with the current sequence, models and degradations.
    pub fn restart(&mut self, ctx: &egui::Context) {
        self.worker = None;
        self.frames.clear();
        self.clean.clear();
        self.models.clear();
        self.playing = false;
        self.ended = false;
        self.texture_frame = None;
        let ctx = ctx.clone();
        let w = worker::spawn(
            worker::WorkerInput {
                sequence: self.settings.sequence.clone(),
                open: self.settings.open.clone(),
                models: self.settings.models.clone(),
                degrade: self.settings.degrade_config(),
                seed: self.settings.seed,
                device: self.settings.device,
            },
            move || ctx.request_repaint(),
        );
        w.send(Command::SetSpeed(self.settings.speed_fps));
        self.worker = Some(w);
        self.status = format!("loading {}", self.settings.sequence);
    }

    fn send(&self, c: Command) {
        if let Some(w) = &self.worker {
            w.send(c);
        }
    }

    fn apply(&mut self, u: Update) {
        match u {
            Update::Loaded { models, frames } => {
                self.status = format!("{} models on {frames} frames", models.len());
                self.models = models;
                self.total_frames = frames;
            }
            Update::Frame(f) => {
                self.arrivals.push(Instant::now());
                // Only the newest frame's image is shown: earlier ones are let go, so the
                // panel's memory grows by per-frame numbers only.
                if let Some(prev) = self.frames.last_mut() {
                    prev.image = None;
                }
                self.frames.push(*f);
            }
            Update::Clean(mut f) => {
                f.image = None;
                self.clean.push(*f);
            }
            Update::Ended => {
                self.ended = true;
                self.playing = false;
                self.status = "end of sequence".into();
            }
            Update::Info(s) => self.status = s,
            Update::Error(e) => {
                self.playing = false;
                self.status = format!("error: {e}");
            }
        }
    }

    /// Takes every update that has arrived (never blocks).
    pub fn poll(&mut self) {
        let mut got = Vec::new();
        if let Some(w) = &self.worker {
            while let Ok(u) = w.updates.try_recv() {
                got.push(u);
            }
        }
        for u in got {
            self.apply(u);
        }
    }

    /// Blocks until `done(self)` holds or `timeout` passes (tests and benchmarks); `false` on
    /// timeout.
    pub fn wait_until(&mut self, timeout: Duration, done: impl Fn(&Self) -> bool) -> bool {
        let end = Instant::now() + timeout;
        while !done(self) {
            let Some(left) = end.checked_duration_since(Instant::now()) else {
                return false;
            };
            let u = match &self.worker {
                Some(w) => w.updates.recv_timeout(left),
                None => return false,
            };
            match u {
                Ok(u) => self.apply(u),
                Err(_) => return done(self),
            }
        }
        true
    }

    /// Frame pairs processed per second over the last 2 seconds of arrivals.
    pub fn frames_per_second(&self) -> f64 {
        let now = Instant::now();
        let recent: Vec<&Instant> = self
            .arrivals
            .iter()
            .filter(|t| now.duration_since(**t) < Duration::from_secs(2))
            .collect();
        match (recent.first(), recent.len()) {
            (Some(first), n) if n > 1 => {
                (n - 1) as f64 / now.duration_since(**first).as_secs_f64().max(1e-3)
            }
            _ => 0.0,
        }
    }

    /// Sends the current degradation toggles to the worker (the next pair uses them).
    pub fn degradations_changed(&mut self) {
        self.send(Command::SetDegradation(self.settings.degrade_config()));
    }

    fn save_settings_if_changed(&mut self) {
        if self.settings == self.saved_settings {
            return;
        }
        self.saved_settings = self.settings.clone();
        if let Some(p) = &self.settings_path
            && let Err(e) = self.settings.save(p)
        {
            self.status = format!("error: settings: {e}");
        }
    }

    /// Play or pause.
    pub fn set_playing(&mut self, playing: bool) {
        self.playing = playing && !self.ended;
        self.send(if self.playing {
            Command::Play
        } else {
            Command::Pause
        });
    }

    /// Process one more pair.
    pub fn step(&self) {
        self.send(Command::Step);
    }

    fn controls(&mut self, ui: &mut egui::Ui) {
        ui.heading("selectfusion");
        self.chooser_ui(ui);
        ui.separator();
        self.playback_ui(ui);
        ui.separator();
        self.degradations_ui(ui);
        ui.separator();
        self.outputs_ui(ui);
    }

    /// The sequence and model chooser (collapsed), applied with a restart.
    fn chooser_ui(&mut self, ui: &mut egui::Ui) {
        egui::CollapsingHeader::new("Sequence and models")
            .default_open(false)
            .show(ui, |ui| {
                let label = ui.label("Sequence (path or synthetic spec)");
                ui.text_edit_singleline(&mut self.settings.sequence)
                    .labelled_by(label.id);
                ui.label("Models");
                for m in self.available_models.clone() {
                    let mut on = self.settings.models.contains(&m);
                    let name = m
                        .file_stem()
                        .map(|s| s.to_string_lossy().into_owned())
                        .unwrap_or_default();
                    if ui.checkbox(&mut on, name).changed() {
                        if on {
                            self.settings.models.push(m.clone());
                        } else {
                            self.settings.models.retain(|x| x != &m);
                        }
                    }
                }
                if ui.button(APPLY).clicked() {
                    let ctx = ui.ctx().clone();
                    self.restart(&ctx);
                }
            });
    }

    /// Play / pause, step, the rate, the frame counter.
    fn playback_ui(&mut self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            let label = if self.playing { PAUSE } else { PLAY };
            if ui.button(label).clicked() {
                let p = !self.playing;
                self.set_playing(p);
            }
            if ui.button(STEP).clicked() {
                self.step();
            }
        });
        if ui
            .add(
                egui::Slider::new(&mut self.settings.speed_fps, 0.0..=60.0)
                    .text("pairs/s (0: max)"),
            )
            .changed()
        {
            self.send(Command::SetSpeed(self.settings.speed_fps));
        }
        ui.label(format!(
            "{} / {} frames",
            self.frames.last().map(|f| f.frame).unwrap_or(0),
            self.total_frames
        ));
    }

    /// Every degradation with its toggle, probability and severity.
    fn degradations_ui(&mut self, ui: &mut egui::Ui) {
        ui.label("Degradations (take effect on the next pair)");
        let mut changed = false;
        egui::ScrollArea::vertical()
            .max_height(ui.available_height() - 150.0)
            .show(ui, |ui| {
                for d in self.settings.degradations.iter_mut() {
                    ui.horizontal(|ui| {
                        changed |= ui.checkbox(&mut d.enabled, d.kind.name()).changed();
                    });
                    if d.enabled {
                        ui.horizontal(|ui| {
                            changed |= ui
                                .add(egui::Slider::new(&mut d.probability, 0.0..=1.0).text("p"))
                                .changed();
                            changed |= ui
                                .add(egui::Slider::new(&mut d.severity, 1..=5).text("severity"))
                                .changed();
                        });
                    }
                }
            });
        if changed {
            self.degradations_changed();
        }
    }

    /// The clean comparison, saving a recording and streaming to a viewer.
    fn outputs_ui(&mut self, ui: &mut egui::Ui) {
        if ui
            .button(COMPARE)
            .on_hover_text(
                "From the next pair on, every model also runs on the clean stream, starting from \
                 its current state; plots show the clean run dashed.",
            )
            .clicked()
        {
            self.clean.clear();
            self.send(Command::CompareCleanFromHere);
            self.status = "comparing with the clean stream from here".into();
        }
        ui.horizontal(|ui| {
            if ui.button(SAVE).clicked() {
                self.send(Command::Save(PathBuf::from(&self.save_path)));
            }
            let label = ui.label("to");
            ui.text_edit_singleline(&mut self.save_path)
                .labelled_by(label.id);
        });
        ui.horizontal(|ui| {
            if ui.button(STREAM).clicked() {
                self.send(Command::Stream(self.stream_url.clone()));
            }
            let label = ui.label("at");
            ui.text_edit_singleline(&mut self.stream_url)
                .labelled_by(label.id);
        });
    }

    /// Frame ranges `[first, last]` where any degradation was applied.
    pub fn degraded_windows(&self) -> Vec<(f64, f64)> {
        let mut out: Vec<(f64, f64)> = Vec::new();
        for f in self.frames.iter().filter(|f| !f.applied.is_empty()) {
            let x = f.frame as f64;
            match out.last_mut() {
                Some(last) if x - last.1 <= 1.0 => last.1 = x,
                _ => out.push((x, x)),
            }
        }
        out
    }

    fn shade(&self, plot: &mut egui_plot::PlotUi) {
        for (a, b) in self.degraded_windows() {
            plot.span(
                Span::new("degraded", (a - 0.5)..=(b + 0.5))
                    .fill(Color32::from_rgba_unmultiplied(255, 80, 80, 40)),
            );
        }
    }

    /// `[x(frame), rate]` of model `i`'s modality `k` over the live run.
    fn rate_points(&self, i: usize, k: usize, x: impl Fn(&FrameView) -> f64) -> Vec<[f64; 2]> {
        self.frames
            .iter()
            .filter_map(|f| {
                let r = f.models.get(i)?.rates.as_ref()?;
                Some([x(f), r[k] as f64])
            })
            .collect()
    }

    fn masked(&self) -> Vec<usize> {
        (0..self.models.len())
            .filter(|&i| self.models[i].masked)
            .collect()
    }

    fn plots(&mut self, ui: &mut egui::Ui) {
        let time = Id::unique("time-axis");
        let h = ((ui.available_height() - 40.0) / 3.0).max(80.0);
        ui.columns(2, |cols| {
            self.trajectories_ui(&mut cols[0], h);
            self.image_and_masks(&mut cols[1], h);
        });
        ui.columns(2, |cols| {
            self.rates_ui(&mut cols[0], h, time);
            self.errors_ui(&mut cols[1], h, time);
        });
        ui.columns(2, |cols| {
            for (col, (name, motion)) in [
                ("rate vs rotation (deg/frame)", true),
                ("rate vs translation (m/frame)", false),
            ]
            .into_iter()
            .enumerate()
            {
                self.rate_vs_motion_ui(&mut cols[col], h, name, motion);
            }
        });
    }

    /// Top-down trajectories: ground truth, each strategy, and its clean run dashed.
    fn trajectories_ui(&self, ui: &mut egui::Ui, h: f32) {
        Plot::new("trajectories")
            .height(h)
            .data_aspect(1.0)
            .x_axis_label("x (m), top-down")
            .y_axis_label("y (m)")
            .legend(Legend::default())
            .show(ui, |p| {
                let gt: Vec<[f64; 2]> = self
                    .frames
                    .iter()
                    .filter_map(|f| f.ground_truth.map(|g| [g[0], g[1]]))
                    .collect();
                p.line(Line::new("ground truth", PlotPoints::from(gt)).color(Color32::LIGHT_GRAY));
                for (i, m) in self.models.iter().enumerate() {
                    let c = strategy_colour(i);
                    let pts: Vec<[f64; 2]> = self
                        .frames
                        .iter()
                        .filter_map(|f| f.models.get(i).map(|v| [v.position[0], v.position[1]]))
                        .collect();
                    p.line(Line::new(m.name.clone(), PlotPoints::from(pts)).color(c));
                    let clean: Vec<[f64; 2]> = self
                        .clean
                        .iter()
                        .filter_map(|f| f.models.get(i).map(|v| [v.position[0], v.position[1]]))
                        .collect();
                    if !clean.is_empty() {
                        p.line(
                            Line::new(format!("{} (clean)", m.name), PlotPoints::from(clean))
                                .color(c)
                                .style(LineStyle::dashed_loose()),
                        );
                    }
                }
            });
    }

    /// Selection rates per modality and strategy over the frames, degraded pairs shaded.
    fn rates_ui(&self, ui: &mut egui::Ui, h: f32, time: Id) {
        Plot::new("selection rates")
            .height(h)
            .x_axis_label("frame (degraded pairs shaded)")
            .y_axis_label("selection rate")
            .include_y(0.0)
            .include_y(1.0)
            .legend(Legend::default())
            .link_axis(time, [true, false])
            .link_cursor(time, [true, false])
            .show(ui, |p| {
                self.shade(p);
                for i in self.masked() {
                    let m = &self.models[i];
                    for (k, md) in m.modalities.iter().enumerate() {
                        let pts = self.rate_points(i, k, |f| f.frame as f64);
                        let style = if k == 0 {
                            LineStyle::Solid
                        } else {
                            LineStyle::dotted_dense()
                        };
                        p.line(
                            Line::new(format!("{} {md}", m.name), PlotPoints::from(pts))
                                .color(strategy_colour(i))
                                .style(style),
                        );
                    }
                }
            });
    }

    /// Position errors over the frames, the clean comparison dashed.
    fn errors_ui(&self, ui: &mut egui::Ui, h: f32, time: Id) {
        Plot::new("errors")
            .height(h)
            .x_axis_label("frame (clean comparison dashed)")
            .y_axis_label("position error (m)")
            .legend(Legend::default())
            .link_axis(time, [true, false])
            .link_cursor(time, [true, false])
            .show(ui, |p| {
                self.shade(p);
                for (i, m) in self.models.iter().enumerate() {
                    let c = strategy_colour(i);
                    let pts = error_points(&self.frames, i);
                    p.line(
                        Line::new(
                            format!("{} position error m", m.name),
                            PlotPoints::from(pts),
                        )
                        .color(c),
                    );
                    let clean = error_points(&self.clean, i);
                    if !clean.is_empty() {
                        p.line(
                            Line::new(format!("{} (clean)", m.name), PlotPoints::from(clean))
                                .color(c)
                                .style(LineStyle::dashed_loose()),
                        );
                    }
                }
            });
    }

    /// Selection rates against the rotation (`motion`) or translation per frame.
    fn rate_vs_motion_ui(&self, ui: &mut egui::Ui, h: f32, name: &str, motion: bool) {
        Plot::new(name)
            .height(h)
            .x_axis_label(name)
            .y_axis_label("selection rate")
            .include_y(0.0)
            .include_y(1.0)
            .legend(Legend::default())
            .show(ui, |p| {
                for i in self.masked() {
                    let m = &self.models[i];
                    for (k, md) in m.modalities.iter().enumerate() {
                        let pts = self.rate_points(i, k, |f| {
                            if motion {
                                f.rotation_deg
                            } else {
                                f.translation_m
                            }
                        });
                        // Model colour; the shape tells the modality.
                        let shape = [MarkerShape::Circle, MarkerShape::Cross][k % 2];
                        p.points(
                            Points::new(format!("{} {md}", m.name), PlotPoints::from(pts))
                                .color(strategy_colour(i))
                                .shape(shape)
                                .radius(2.0),
                        );
                    }
                }
            });
    }

    fn image_and_masks(&mut self, ui: &mut egui::Ui, height: f32) {
        let Some(last) = self.frames.last() else {
            ui.label("press Play or Step");
            return;
        };
        if self.texture_frame != Some(last.frame)
            && let Some((w, h, rgb)) = &last.image
        {
            let img = egui::ColorImage::from_rgb([*w as usize, *h as usize], rgb);
            match &mut self.texture {
                Some(t) => t.set(img, egui::TextureOptions::NEAREST),
                None => {
                    self.texture = Some(ui.ctx().load_texture(
                        "camera",
                        img,
                        egui::TextureOptions::NEAREST,
                    ))
                }
            }
            self.texture_frame = Some(last.frame);
        }
        ui.label(format!(
            "frame {} ({:.1} s){}",
            last.frame,
            last.t_s,
            if last.applied.is_empty() {
                String::new()
            } else {
                format!(": {}", last.applied.join(", "))
            }
        ));
        if let Some(t) = &self.texture {
            let size = t.size_vec2();
            let w = ui.available_width();
            let scale = (w / size.x).min((height * 0.55) / size.y).max(0.1);
            ui.add(egui::Image::from_texture((t.id(), size * scale)));
        }
        // The current mask of each masked model: one stripe per feature (bright = kept).
        for i in self.masked() {
            let Some(mv) = last.models.get(i) else {
                continue;
            };
            let Some(mask) = &mv.mask else { continue };
            let rates = mv
                .rates
                .as_ref()
                .map(|r| {
                    self.models[i]
                        .modalities
                        .iter()
                        .zip(r)
                        .map(|(m, v)| format!("{m} {v:.2}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                })
                .unwrap_or_default();
            ui.label(format!("{} mask: {rates}", self.models[i].name));
            let (rect, _) = ui
                .allocate_exact_size(egui::vec2(ui.available_width(), 10.0), egui::Sense::hover());
            let n = mask.len().max(1) as f32;
            let painter = ui.painter_at(rect);
            for (k, &g) in mask.iter().enumerate() {
                let x0 = rect.left() + rect.width() * k as f32 / n;
                let x1 = rect.left() + rect.width() * (k + 1) as f32 / n;
                painter.rect_filled(
                    egui::Rect::from_min_max(
                        egui::pos2(x0, rect.top()),
                        egui::pos2(x1, rect.bottom()),
                    ),
                    0.0,
                    Color32::from_rgb(g, g, g),
                );
            }
        }
    }

    /// Draws the whole panel (also what the tests drive).
    pub fn show(&mut self, ui: &mut egui::Ui) {
        let start = Instant::now();
        self.poll();
        egui::Panel::left("controls")
            .resizable(true)
            .default_size(300.0)
            .show(ui, |ui| self.controls(ui));
        egui::Panel::bottom("status").show(ui, |ui| {
            let ui_ms = self.ui_seconds.iter().rev().take(60).sum::<f64>() * 1000.0
                / self.ui_seconds.len().clamp(1, 60) as f64;
            if self.show_timing {
                ui.label(format!(
                    "{} | {:.1} pairs/s | UI {ui_ms:.2} ms/frame",
                    self.status,
                    self.frames_per_second()
                ));
            } else {
                ui.label(&self.status);
            }
        });
        egui::CentralPanel::default().show(ui, |ui| self.plots(ui));
        self.save_settings_if_changed();
        self.ui_seconds.push(start.elapsed().as_secs_f64());
        if self.ui_seconds.len() > 10_000 {
            self.ui_seconds.drain(..5_000);
        }
    }
}

/// `[frame, position error]` of model `i` over `frames`.
fn error_points(frames: &[FrameView], i: usize) -> Vec<[f64; 2]> {
    frames
        .iter()
        .filter_map(|f| Some([f.frame as f64, f.models.get(i)?.translation_error_m]))
        .collect()
}

impl eframe::App for PanelApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
    }
}

/// Opens the panel window.
pub fn run_app(settings: PanelSettings, settings_path: Option<PathBuf>) -> Result<(), AppError> {
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_inner_size([1400.0, 900.0])
            .with_title("selectfusion"),
        ..Default::default()
    };
    eframe::run_native(
        "selectfusion",
        options,
        Box::new(move |cc| {
            Ok(Box::new(PanelApp::new(
                settings,
                settings_path,
                &cc.egui_ctx,
            )))
        }),
    )
    .map_err(|e| AppError::Window(e.to_string()))
}
