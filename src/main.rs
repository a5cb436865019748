//! The `selectfusion` command line: parses the arguments and runs the subcommand (`cli/`).

mod cli;

use clap::Parser;

fn main() -> anyhow::Result<()> {
    cli::Cli::parse().run()
}
