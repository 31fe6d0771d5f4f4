//! `boxoverlap`'s command line: argument parsing, progress, tables, plots, over the
//! workspace crates. A library so that the tests can walk every subcommand's options
//! ([`Cli`]); the binary is `src/main.rs`.

mod allocator;
mod commands;
mod data;
mod figures;
mod localization;
mod ui;

use clap::{CommandFactory, Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "boxoverlap",
    version,
    about = "Predict how much two photos of the same place overlap, in both directions",
    long_about = "boxoverlap computes and predicts the normalized surface overlap (NSO) between images \
                  (Rau et al., ECCV 2020).\n\n\
                  Ground truth: from posed RGB-D frames, NSO(x→y) is the share of x's surface points that \
                  have a point of y's surface within a radius, weighted by normal agreement. It is \
                  asymmetric: a close-up y covers little of x (NSO(x→y) low) while x covers all \
                  of y (NSO(y→x) ≈ 1).\n\n\
                  Start with `boxoverlap demo`, which renders a synthetic scene, computes its overlaps, \
                  trains small box and vector models, queries a gallery and localizes held-out views."
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Render a procedurally generated, textured room to RGB + depth + poses.
    Synth(commands::synth::Args),
    /// Compute ground-truth overlaps (NSO both ways, frustum overlap) for a scene.
    Overlap(commands::overlap::Args),
    /// Join the shards of one `overlap --shard I/N` job into the outputs of a single run.
    OverlapMerge(commands::overlap::MergeArgs),
    /// Train a box (or vector) embedding on ground-truth overlaps.
    Train(commands::train::Args),
    /// Average a run's late checkpoints into one settled model (stochastic weight averaging).
    Average(commands::average::Args),
    /// Table 1: L1, RMSE, Acc<0.1 of trained models on ground-truth pairs, with floors.
    Eval(commands::eval::Args),
    /// Embed images (a scene, a folder, a list) into a gallery file, or append to one.
    Embed(commands::embed::EmbedArgs),
    /// Rank a gallery for a query image: enclosure, concentration, relation, scale.
    Query(commands::embed::QueryArgs),
    /// Retrieval pairs (box or vector model) as hloc or kapture pairs files (or CSV), and their recall.
    Pairs(commands::pairs::PairsArgs),
    /// The two NBOs of two images and the factors that give them the same scale.
    Scale(commands::embed::ScaleArgs),
    /// Relocalize query frames: retrieval (models, oracles, random), SIFT, PnP RANSAC, pose errors.
    Localize(commands::localize::Args),
    /// Measure speed against baselines run on the same input.
    Bench(commands::bench::Args),
    /// Everything end to end on the built-in synthetic scene.
    Demo(commands::demo::Args),
}

/// Parses the arguments, runs the subcommand and returns the exit code: 0, 1 for an error,
/// 2 for a usage error (clap's own, or one found after parsing).
pub fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    // `bench train` measures the trainer as `train` runs it.
    let trains = matches!(
        cli.command,
        Command::Train(_) | Command::Bench(commands::bench::Args { what: commands::bench::Bench::Train(_) })
    );
    if trains {
        if let Some(code) = allocator::rerun_keeping_memory() {
            return code;
        }
    }
    let result = match cli.command {
        Command::Synth(args) => commands::synth::run(&args),
        Command::Overlap(args) => commands::overlap::run(&args).map(|_| ()),
        Command::OverlapMerge(args) => commands::overlap::merge(&args).map(|_| ()),
        Command::Train(args) => commands::train::run(&args),
        Command::Average(args) => commands::average::run(&args),
        Command::Eval(args) => commands::eval::run(&args),
        Command::Embed(args) => commands::embed::embed(&args),
        Command::Query(args) => commands::embed::query(&args),
        Command::Pairs(args) => commands::pairs::run(&args),
        Command::Scale(args) => commands::embed::scale(&args),
        Command::Localize(args) => commands::localize::run(&args),
        Command::Bench(args) => commands::bench::run(&args),
        Command::Demo(args) => commands::demo::run(&args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        // A usage error found after parsing exits as clap's own do (2).
        Err(err)
            if err.downcast_ref::<ui::UsageError>().is_some()
                || err.downcast_ref::<atomic::Overlap>().is_some() =>
        {
            Cli::command().error(clap::error::ErrorKind::ValueValidation, format!("{err:#}")).exit()
        }
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
