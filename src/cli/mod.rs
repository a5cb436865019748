//! The command line: one module per subcommand, each an `Args` struct with a `run`, and the
//! argument groups they share ([`args`]). The only place that uses anyhow and renders progress.

mod app;
mod args;
mod degrade;
mod demo;
mod eval;
mod evaluate;
mod generate;
mod info;
mod preview;
mod progress;
mod run;
mod study;
mod train;

use clap::{Parser, Subcommand};

/// Learned selective sensor fusion (SelectFusion, TNNLS 2022): generate and inspect sensor
/// sequences for visual-inertial, LIDAR-visual and RGB-depth state estimation.
#[derive(Parser)]
#[command(name = "selectfusion", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    Generate(generate::GenerateArgs),
    Info(info::InfoArgs),
    Preview(preview::PreviewArgs),
    Eval(eval::EvalArgs),
    Train(train::TrainArgs),
    Evaluate(evaluate::EvaluateArgs),
    Run(run::RunArgs),
    Demo(demo::DemoArgs),
    App(app::AppArgs),
    Study(study::StudyArgs),
    Degrade(degrade::DegradeCommandArgs),
}

impl Cli {
    /// Runs the chosen subcommand.
    pub fn run(self) -> anyhow::Result<()> {
        keep_frame_buffers_out_of_the_heap();
        match self.command {
            Command::Generate(a) => a.run(),
            Command::Info(a) => a.run(),
            Command::Preview(a) => a.run(),
            Command::Eval(a) => a.run(),
            Command::Train(a) => a.run(),
            Command::Evaluate(a) => a.run(),
            Command::Run(a) => a.run(),
            Command::Demo(a) => a.run(),
            Command::App(a) => a.run(),
            Command::Study(a) => a.run(),
            Command::Degrade(a) => a.run(),
        }
    }
}

/// Frame buffers (images, depth, point clouds) of tens to hundreds of KB are allocated and freed
/// every frame, interleaved with small long-lived allocations (per-frame results, the recorder's
/// clock). glibc's malloc raises its mmap threshold after the first such buffer is freed, and
/// from then on places them in the heap, where the small ones pin the freed space: without a
/// fixed threshold a long run's heap can grow by about a frame per frame (200 MB after 2,000
/// frames at 192x64 with under 20 MB in use, measured with heaptrack and /proc/PID/smaps). A
/// fixed threshold keeps every buffer of 64 KB or more in its own mapping, returned to the
/// system when freed.
fn keep_frame_buffers_out_of_the_heap() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters; it is called before any thread starts.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 64 * 1024);
    }
}
