//! The `selectfusion` command line: parses the arguments and runs the subcommand (`cli/`).

mod cli;

use clap::Parser;

fn main() -> anyhow::Result<()> {
    selectfusion::threads::pin_thread_counts();
    cli::Cli::parse().run()
}
