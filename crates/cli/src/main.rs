//! `fastlewm`: collect datasets, train and evaluate LeWM / Fast-LeWM world models.

mod commands;
mod progress;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "fastlewm",
    version,
    about = "Fast LeWorldModel: latent world models for planning from pixels"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a data policy in an environment and write a dataset.
    Collect(commands::collect::Args),
    /// Inspect a dataset.
    #[command(subcommand)]
    Dataset(commands::dataset::Command),
    /// Benchmarks (environment step + render throughput).
    #[command(subcommand)]
    Bench(commands::bench::Command),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Collect(a) => commands::collect::run(a),
        Command::Dataset(c) => commands::dataset::run(c),
        Command::Bench(c) => commands::bench::run(c),
    };
    if let Err(e) = result {
        // One line, whole cause chain: "error: <file>: <problem>".
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
