//! The panel's background worker: the shared run loop ([`crate::pipeline::Stepper`]) on a
//! named thread. The UI sends commands; the worker sends light per-frame views through a
//! bounded channel and asks for a repaint, so the UI never waits on a model.

use super::AppError;
use crate::analysis::model_metrics;
use crate::data::{OpenOptions, Sequence, open_sequence};
use crate::degrade::DegradeConfig;
use crate::eval::KittiConfig;
use crate::geometry::Pose;
use crate::pipeline::{FrameRecord, FrameResult, ModelDescriptor, ModelRunner, Stepper};
use crate::record::{ImageOptions, RecordSink, RecordedImage, RunContext, RunRecorder};
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, Sender, SyncSender, TryRecvError, channel, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Frame views buffered between the worker and the UI.
pub const CHANNEL_CAPACITY: usize = 16;

/// What the UI asks for.
#[derive(Debug, Clone)]
pub enum Command {
    /// Run continuously.
    Play,
    /// Stop after the current pair.
    Pause,
    /// Process one pair.
    Step,
    /// Pairs per second (0: as fast as possible).
    SetSpeed(f32),
    /// New degradations for the next pair.
    SetDegradation(DegradeConfig),
    /// From the next pair on, also run every model on the clean stream from the current state.
    CompareCleanFromHere,
    /// Write everything processed so far as an `.rrd`.
    Save(PathBuf),
    /// Send everything processed so far to a viewer.
    Stream(String),
}

/// One model on one pair, as the panel draws it.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelView {
    /// Estimated position (world x, y, z).
    pub position: [f64; 3],
    /// Selection rate per modality (masked models).
    pub rates: Option<Vec<f32>>,
    /// The whole mask in levels 0-255 (masked models).
    pub mask: Option<Vec<u8>>,
    /// Position error against ground truth, metres.
    pub translation_error_m: f64,
    /// Orientation error, degrees.
    pub rotation_error_deg: f64,
}

/// One pair, as the panel draws it.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameView {
    /// Later frame's index.
    pub frame: usize,
    /// Seconds since the first frame.
    pub t_s: f64,
    /// Ground-truth position.
    pub ground_truth: Option<[f64; 3]>,
    /// Ground-truth rotation over the pair, degrees.
    pub rotation_deg: f64,
    /// Ground-truth translation over the pair, metres.
    pub translation_m: f64,
    /// Degradations applied.
    pub applied: Vec<&'static str>,
    /// The degraded image `(width, height, rgb bytes)`.
    pub image: Option<(u32, u32, Vec<u8>)>,
    /// Per model, in the panel's order.
    pub models: Vec<ModelView>,
}

/// What the worker reports.
#[derive(Debug, Clone)]
pub enum Update {
    /// Loaded: the models and the number of frames.
    Loaded {
        /// Models.
        models: Vec<ModelDescriptor>,
        /// Frames of the sequence.
        frames: usize,
    },
    /// A pair of the live (degraded) run.
    Frame(Box<FrameView>),
    /// The same pair on the clean stream (after [`Command::CompareCleanFromHere`]).
    Clean(Box<FrameView>),
    /// The sequence ended.
    Ended,
    /// A message for the status line (saved, streamed).
    Info(String),
    /// Something failed.
    Error(String),
}

/// The UI's end of a worker.
pub struct WorkerHandle {
    commands: Sender<Command>,
    /// Updates, in order.
    pub updates: Receiver<Update>,
    thread: Option<JoinHandle<()>>,
}

impl WorkerHandle {
    /// Sends a command (ignored when the worker has stopped).
    pub fn send(&self, c: Command) {
        let _ = self.commands.send(c);
    }
}

impl Drop for WorkerHandle {
    fn drop(&mut self) {
        // Closing the command channel ends the worker's loop; a worker blocked on a full
        // update channel is released by dropping the receiver first.
        let (tx, _) = channel();
        self.commands = tx;
        let (_, rx) = channel();
        self.updates = rx;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// What a worker runs: the sequence and how it is opened, the models and their device, the
/// degradations and the seed.
#[derive(Debug, Clone)]
pub struct WorkerInput {
    /// Path or synthetic spec.
    pub sequence: String,
    /// How the sequence is opened.
    pub open: OpenOptions,
    /// Model weights files.
    pub models: Vec<PathBuf>,
    /// Degradations at the start.
    pub degrade: DegradeConfig,
    /// Seed of degradations and hard-mask noise.
    pub seed: u64,
    /// Where the models run.
    pub device: crate::device::DeviceSpec,
}

/// Starts a worker for `input`; `repaint` is called after every update (the UI's
/// `request_repaint`).
pub fn spawn(input: WorkerInput, repaint: impl Fn() + Send + 'static) -> WorkerHandle {
    let (ctx, crx) = channel();
    let (utx, urx) = sync_channel(CHANNEL_CAPACITY);
    let thread = std::thread::Builder::new()
        .name("selectfusion-worker".into())
        .spawn(move || {
            if let Err(e) = work(input, crx, &utx, &repaint) {
                let _ = utx.send(Update::Error(e.to_string()));
                repaint();
            }
        })
        .ok();
    WorkerHandle {
        commands: ctx,
        updates: urx,
        thread,
    }
}

fn load(
    models: &[PathBuf],
    seed: u64,
    device: &candle_core::Device,
) -> Result<Vec<ModelRunner>, AppError> {
    models
        .iter()
        .map(|p| {
            ModelRunner::load_on(p, seed, device).map_err(|source| AppError::LoadModel {
                path: p.clone(),
                source,
            })
        })
        .collect()
}

fn view(r: &FrameResult, t0_ns: i64) -> FrameView {
    let p = |pose: &Pose| {
        let t = pose.translation.vector;
        [t.x, t.y, t.z]
    };
    let motion = r.pair.motion();
    FrameView {
        frame: r.pair.curr.index,
        t_s: (r.pair.curr.t_ns - t0_ns) as f64 * 1e-9,
        ground_truth: r.pair.world_from_curr.as_ref().map(p),
        rotation_deg: motion.map_or(0.0, |m| m.rotation_deg),
        translation_m: motion.map_or(0.0, |m| m.translation_m),
        applied: r.applied.iter().map(|a| a.kind.name()).collect(),
        image: r.pair.curr.image.as_ref().map(|i| {
            let rgb = i.to_rgb();
            (rgb.width, rgb.height, rgb.data)
        }),
        models: r
            .models
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let (translation_error_m, rotation_error_deg) = r.pose_error(i);
                ModelView {
                    position: p(&m.world_from_body),
                    rates: m.selection_rates.clone(),
                    mask: m.mask.as_ref().map(|m| m.to_levels()),
                    translation_error_m,
                    rotation_error_deg,
                }
            })
            .collect(),
    }
}

/// The clean comparison run: its own models (restored from the live ones' state) on its own
/// clean stream; it steps whenever the live run steps.
struct CleanBranch<'a> {
    stepper: Stepper<'a>,
    runners: Vec<ModelRunner>,
}

fn work(
    input: WorkerInput,
    commands: Receiver<Command>,
    updates: &SyncSender<Update>,
    repaint: &dyn Fn(),
) -> Result<(), AppError> {
    let WorkerInput {
        sequence,
        open,
        models: model_paths,
        degrade,
        seed,
        device,
    } = input;
    let seq: Box<dyn Sequence> =
        open_sequence(&sequence, &open).map_err(|source| AppError::OpenSequence {
            sequence: sequence.clone(),
            source,
        })?;
    let device = device.open().map_err(|e| AppError::Run(e.into()))?;
    let runners = load(&model_paths, seed, &device)?;
    let send = |u: Update| -> bool {
        let ok = updates.send(u).is_ok();
        repaint();
        ok
    };
    if !send(Update::Loaded {
        models: runners.iter().map(ModelRunner::descriptor).collect(),
        frames: seq.frame_count(),
    }) {
        return Ok(());
    }
    let mut state = WorkerState {
        t0_ns: seq.frame_times_ns().first().copied().unwrap_or(0),
        stepper: Stepper::new(seq.as_ref(), &runners, degrade.clone())?,
        seq: seq.as_ref(),
        model_paths: &model_paths,
        device,
        seed,
        runners,
        current: degrade,
        results: Vec::new(),
        images: super::spool::ImageSpool::new().map_err(AppError::Spool)?,
        clean: None,
        playing: false,
        pending_steps: 0,
        speed: 10.0,
        ended: false,
        last_step: Instant::now(),
    };
    loop {
        // Block for a command when there is nothing to do; otherwise take what has arrived.
        let idle = state.ended || (!state.playing && state.pending_steps == 0);
        let cmd = if idle {
            match commands.recv() {
                Ok(c) => Some(c),
                Err(_) => return Ok(()),
            }
        } else {
            match commands.try_recv() {
                Ok(c) => Some(c),
                Err(TryRecvError::Empty) => None,
                Err(TryRecvError::Disconnected) => return Ok(()),
            }
        };
        if let Some(cmd) = cmd {
            state.apply(cmd, &send)?;
            continue;
        }
        if state.playing && state.pending_steps == 0 && state.speed > 0.0 {
            let wait = Duration::from_secs_f32(1.0 / state.speed)
                .saturating_sub(state.last_step.elapsed());
            if !wait.is_zero() {
                // Sleep in short slices so commands stay responsive.
                std::thread::sleep(wait.min(Duration::from_millis(20)));
                continue;
            }
        }
        if !state.advance(&send)? {
            return Ok(());
        }
    }
}

/// The worker's state between commands: the live run, its clean comparison, playback.
struct WorkerState<'a> {
    seq: &'a dyn Sequence,
    model_paths: &'a [PathBuf],
    device: candle_core::Device,
    seed: u64,
    t0_ns: i64,
    runners: Vec<ModelRunner>,
    stepper: Stepper<'a>,
    /// The degradation config in force (recorded with a saved run).
    current: DegradeConfig,
    /// Every pair so far without its sensor data, and its camera image as a saved recording
    /// logs it (JPEG, in a temporary file): what saving or streaming the run later needs, and
    /// no more in memory.
    results: Vec<FrameRecord>,
    images: super::spool::ImageSpool,
    clean: Option<CleanBranch<'a>>,
    playing: bool,
    pending_steps: usize,
    speed: f32,
    ended: bool,
    last_step: Instant,
}

impl<'a> WorkerState<'a> {
    /// Carries out one command from the UI.
    fn apply(&mut self, cmd: Command, send: &dyn Fn(Update) -> bool) -> Result<(), AppError> {
        match cmd {
            Command::Play => self.playing = true,
            Command::Pause => self.playing = false,
            Command::Step => self.pending_steps += 1,
            Command::SetSpeed(s) => self.speed = s.max(0.0),
            Command::SetDegradation(cfg) => {
                self.stepper.set_degradation(cfg.clone());
                self.current = cfg;
            }
            Command::CompareCleanFromHere => self.start_clean_branch()?,
            Command::Save(path) => {
                send(self.record(RecordSink::File(path)));
            }
            Command::Stream(url) => {
                send(self.record(RecordSink::Connect(url)));
            }
        }
        Ok(())
    }

    /// A clean run from the live models' current state, from the next pair on.
    fn start_clean_branch(&mut self) -> Result<(), AppError> {
        let mut branch = load(self.model_paths, self.seed, &self.device)?;
        for (b, live) in branch.iter_mut().zip(&self.runners) {
            b.restore(&live.snapshot());
        }
        let next_frame = self.results.last().map(|r| r.pair.curr.index).unwrap_or(0);
        self.clean = Some(CleanBranch {
            stepper: Stepper::starting_at(
                self.seq,
                &branch,
                DegradeConfig::clean(self.seed),
                next_frame,
            )?,
            runners: branch,
        });
        Ok(())
    }

    fn record(&mut self, sink: RecordSink) -> Update {
        record(
            self.seq,
            &self.results,
            &mut self.images,
            &self.runners,
            &self.current,
            self.seed,
            sink,
        )
    }

    /// One pair through the live models (and the clean branch); `false` once the UI is gone.
    fn advance(&mut self, send: &dyn Fn(Update) -> bool) -> Result<bool, AppError> {
        self.last_step = Instant::now();
        self.pending_steps = self.pending_steps.saturating_sub(1);
        let Some(r) = self.stepper.step(&mut self.runners) else {
            self.ended = true;
            self.playing = false;
            return Ok(send(Update::Ended));
        };
        let r = r?;
        if !send(Update::Frame(Box::new(view(&r, self.t0_ns)))) {
            return Ok(false);
        }
        let image = match &r.pair.curr.image {
            Some(img) => Some(
                RecordedImage::encode(img, &ImageOptions::default()).map_err(|source| {
                    AppError::EncodeImage {
                        frame: r.pair.curr.index,
                        source,
                    }
                })?,
            ),
            None => None,
        };
        self.images.push(image).map_err(AppError::Spool)?;
        self.results.push(r.into_record());
        if let Some(b) = self.clean.as_mut() {
            match b.stepper.step(&mut b.runners) {
                Some(c) => {
                    let c = c?;
                    if !send(Update::Clean(Box::new(view(&c, self.t0_ns)))) {
                        return Ok(false);
                    }
                }
                None => self.clean = None,
            }
        }
        Ok(true)
    }
}

fn record(
    seq: &dyn Sequence,
    results: &[FrameRecord],
    images: &mut super::spool::ImageSpool,
    runners: &[ModelRunner],
    degrade: &DegradeConfig,
    seed: u64,
    sink: RecordSink,
) -> Update {
    if results.is_empty() {
        return Update::Error("nothing processed yet: play or step first".into());
    }
    let metrics = model_metrics(results, runners, &KittiConfig::default());
    let target = match &sink {
        RecordSink::File(p) => p.display().to_string(),
        RecordSink::Connect(u) => u.clone(),
        RecordSink::Spawn => "a new viewer".into(),
    };
    if let RecordSink::File(p) = &sink
        && let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty())
        && let Err(e) = std::fs::create_dir_all(dir)
    {
        return Update::Error(format!("{}: {e}", dir.display()));
    }
    let ctx = RunContext {
        sequence_name: &seq.info().name,
        calibration: &seq.info().calibration,
        degrade,
        inference_seed: seed,
        images: ImageOptions::default(),
        kitti: Default::default(),
    };
    let written = RunRecorder::start(&sink, &ctx, runners)
        .map_err(|e| e.to_string())
        .and_then(|mut recorder| {
            for (i, r) in results.iter().enumerate() {
                let image = images.get(i).map_err(|e| {
                    format!(
                        "reading back the camera image of frame {}: {}",
                        r.pair.curr.index,
                        AppError::Spool(e)
                    )
                })?;
                recorder
                    .log_record_with_image(r, image.as_ref())
                    .map_err(|e| e.to_string())?;
            }
            recorder
                .finish(results, runners, &metrics)
                .map_err(|e| e.to_string())
        });
    match written {
        Ok(()) => Update::Info(format!("{} frame pairs written to {target}", results.len())),
        Err(e) => Update::Error(e),
    }
}
