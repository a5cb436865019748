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
        use selectfusion::allocator::{AllocatorPolicy, set_allocator_policy};
        set_allocator_policy(match self.command {
            Command::Train(_) => AllocatorPolicy::Training,
            _ => AllocatorPolicy::Streaming,
        });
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
