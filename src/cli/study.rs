//! `selectfusion study`: the paper's study over held-out sequences and test sets.

use super::args::SequenceArgs;
use super::progress::styled;
use anyhow::Result;
use selectfusion::model::Task;
use selectfusion::shipped;
use selectfusion::study::{StudyConfig, TestSet, run_study, task_test_sets};
use std::path::PathBuf;

/// The paper's study: models x held-out sequences x test sets (clean, vision, all, each
/// type at 30%, each type as one window for the mask response), written as Markdown, CSV
/// and JSON tables with every seed and model hash.
#[derive(clap::Args)]
pub struct StudyArgs {
    /// Shipped model set and default held-out sequences: vio (vision, imu, direct, soft,
    /// hard on driving towns 101-102), lvo (vision, lidar, direct, soft, hard), reloc (rgb,
    /// depth, direct, soft, hard on room 1, takes 100-101).
    #[arg(long, value_enum, default_value_t = Task::Vio)]
    task: Task,
    /// Model weights instead of the shipped set, repeatable (all of one task).
    #[arg(long = "model")]
    models: Vec<PathBuf>,
    /// Sequences instead of the defaults, repeatable.
    #[arg(long = "sequence")]
    sequences: Vec<String>,
    /// Frames per default sequence.
    #[arg(long, default_value_t = 800)]
    frames: usize,
    /// Seeds (degradation schedules and hard-mask noise), comma-separated; several give
    /// means and spreads.
    #[arg(long, value_delimiter = ',', default_value = "0")]
    seeds: Vec<u64>,
    /// Test sets instead of the task's full list, comma-separated (`clean`, `vision`,
    /// `all`, a type name, or `<type>@window`).
    #[arg(long, value_delimiter = ',', value_parser = TestSet::from_name)]
    test_sets: Vec<TestSet>,
    /// KITTI segment lengths in metres (default the devkit's 100..800; shorter ones for
    /// short sequences).
    #[arg(long, value_delimiter = ',')]
    kitti_lengths: Vec<f64>,
    /// Output folder for study.md, study.csv, study.json.
    #[arg(long, default_value = "recordings/study")]
    out_dir: PathBuf,
    #[command(flatten)]
    open: SequenceArgs,
    /// Where the models run: cpu, cuda, cuda:N, metal (GPU backends are cargo features).
    #[arg(long, default_value = "cpu")]
    device: selectfusion::device::DeviceSpec,
}

impl StudyArgs {
    /// Runs the study, writes its files and prints the tables.
    pub fn run(self) -> Result<()> {
        let Self {
            task,
            models,
            sequences,
            frames,
            seeds,
            test_sets,
            kitti_lengths,
            out_dir,
            open,
            device,
        } = self;
        let cfg = StudyConfig {
            models: if models.is_empty() {
                shipped::task_models(task)
            } else {
                models
            },
            sequences: if sequences.is_empty() {
                shipped::held_out_sequences(task, frames)
            } else {
                sequences
            },
            seeds,
            test_sets: if test_sets.is_empty() {
                task_test_sets(task)
            } else {
                test_sets
            },
            kitti_lengths_m: (!kitti_lengths.is_empty()).then_some(kitti_lengths),
            open: open.options(),
            device,
        };
        let total = cfg.seeds.len() * cfg.sequences.len() * cfg.test_sets.len();
        let pb = styled(
            total as u64,
            "study {bar:40} {pos}/{len} runs, ETA {eta} {msg}",
        );
        let start = std::time::Instant::now();
        let result = run_study(&cfg, |done, _, label| {
            pb.set_position(done as u64);
            pb.set_message(label.to_string());
        })?;
        pb.finish_and_clear();
        let paths = result.write(&out_dir)?;
        print!("{}", result.markdown());
        let paths: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
        println!(
            "\nwrote {} in {:.0} s",
            paths.join(", "),
            start.elapsed().as_secs_f64()
        );
        Ok(())
    }
}
