//! `fastlewm`: collect datasets, train and evaluate LeWM / Fast-LeWM world models.

mod alloc;
mod commands;
mod engine;
mod progress;

use clap::{Parser, Subcommand};

/// `--version`: the version and the backends this binary was built with.
const VERSION: &str = if cfg!(feature = "wgpu") {
    concat!(env!("CARGO_PKG_VERSION"), " (backends: cpu, wgpu)")
} else {
    concat!(
        env!("CARGO_PKG_VERSION"),
        " (backends: cpu; built without the `wgpu` feature)"
    )
};

#[derive(Parser)]
#[command(
    name = "fastlewm",
    version = VERSION,
    about = "Fast LeWorldModel: latent world models for planning from pixels"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// End to end on Two-Room: collect, train LeWM and Fast-LeWM (tiny), evaluate, compare.
    Demo(commands::demo::Args),
    /// Run a data policy in an environment and write a dataset.
    Collect(commands::collect::Args),
    /// Inspect a dataset.
    #[command(subcommand)]
    Dataset(commands::dataset::Command),
    /// Train a world model (LeWM, Fast-LeWM or an ablation) on a dataset.
    Train(commands::train::Args),
    /// Plan with a trained run on a dataset's start/goal pairs (LeWM's protocol).
    Eval(commands::eval::Args),
    /// Join the JSON reports of `eval --shard K/N` into the unsharded evaluation's report.
    Merge(commands::merge::Args),
    /// Open-loop latent error vs horizon for one or more runs (JSON, CSV, PNG, SVG).
    Openloop(commands::openloop::Args),
    /// Linear and MLP probes of the frozen encoder for physical properties (PushT, ...).
    Probe(commands::probe::Args),
    /// Train a conv decoder on frozen latents and draw ground truth vs decoded open-loop predictions.
    Decode(commands::decode::Args),
    /// Every env, model and variant: collect, train, evaluate, open loop, report (resumable).
    Suite(commands::suite::Args),
    /// Parameter counts per module, as JSON.
    ModelInfo(commands::model_info::Args),
    /// Turn a LeWM PyTorch checkpoint (weights.pt / .safetensors + config.json) into a run.
    ImportLewm(commands::interop::ImportLewmArgs),
    /// Write a LeWM run back in LeWM's checkpoint layout (state dict + config.json).
    ExportLewm(commands::interop::ExportLewmArgs),
    /// Benchmarks: env throughput, CEM plans per engine, training steps (`--compare-torch`: PyTorch).
    #[command(subcommand)]
    Bench(fastlewm_bench::Command),
}

fn main() {
    alloc::keep_freed_memory();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => commands::demo::run(a),
        Command::Collect(a) => commands::collect::run(a),
        Command::Dataset(c) => commands::dataset::run(c),
        Command::Bench(c) => fastlewm_bench::run(c),
        Command::Train(a) => commands::train::run(a),
        Command::Eval(a) => commands::eval::run(a),
        Command::Merge(a) => commands::merge::run(a),
        Command::Openloop(a) => commands::openloop::run(a),
        Command::Probe(a) => commands::probe::run(a),
        Command::Decode(a) => commands::decode::run(a),
        Command::Suite(a) => commands::suite::run(a),
        Command::ModelInfo(a) => commands::model_info::run(a),
        Command::ImportLewm(a) => commands::interop::import_lewm_cmd(a),
        Command::ExportLewm(a) => commands::interop::export_lewm_cmd(a),
    };
    if let Err(e) = result {
        // One line, whole cause chain: "error: <file>: <problem>".
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
