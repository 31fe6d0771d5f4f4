//! `boxoverlap bench`: speed against baselines measured in the same run, on the same input.

mod overlap;
mod train;

use std::path::PathBuf;

use anyhow::Result;

use crate::data::SceneOptions;
use crate::ui;

/// Repetitions of a benchmark: a benchmark of a thousand rounds is a mistake, not a wish.
const SHORT_COUNT: bounds::Whole = bounds::Whole::new("a count", 1, 1000);

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: Bench,
}

#[derive(Debug, Clone, clap::Subcommand)]
pub enum Bench {
    /// NSO per pair: k-d tree and voxel grid at 5,000 points and at full resolution, against
    /// the released generator's brute-force distance matrix.
    Overlap(OverlapArgs),
    /// Top-k gallery queries: flat scan vs filtered scan vs box tree, on random galleries.
    Query(QueryArgs),
    /// Training throughput (images/s) of the Rust trainer against PyTorch (from .venv) on the
    /// same backbone, input, batch, loss and optimizer, measured one after the other.
    Train(TrainBenchArgs),
}

#[derive(Debug, Clone, clap::Args)]
pub struct TrainBenchArgs {
    #[arg(long, default_value = "resnet18")]
    pub backbone: model::BackboneKind,
    /// Input HxW.
    #[arg(long, default_value = "128x160", value_parser = bounds::text::input_size)]
    pub input: [i64; 2],
    #[arg(long, default_value_t = 32, value_parser = ui::whole::<usize>(bounds::Whole::new("a number of images", 2, 1024)))]
    pub batch: usize,
    #[arg(long, default_value_t = 32, value_parser = ui::whole::<i64>(bounds::DIMENSION))]
    pub dim: i64,
    /// Timed steps per side.
    #[arg(long, default_value_t = 10, value_parser = ui::whole::<usize>(SHORT_COUNT.named("a number of steps")))]
    pub steps: usize,
    /// Untimed steps first (allocator and kernel warm-up).
    #[arg(long, default_value_t = 2, value_parser = ui::whole::<usize>(SHORT_COUNT.named("a number of steps").with_lo(0)))]
    pub warmup: usize,
    /// Threads for both sides [default: all cores].
    #[arg(long, value_parser = ui::whole::<i32>(bounds::THREADS))]
    pub threads: Option<i32>,
    /// Python with torch [default: the project's .venv/bin/python].
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Rounds: each times PyTorch then Rust; the table reports the median of each.
    #[arg(long, default_value_t = 3, value_parser = ui::whole::<usize>(SHORT_COUNT.named("a number of rounds")))]
    pub rounds: usize,
}

#[derive(Debug, Clone, clap::Args)]
pub struct QueryArgs {
    /// Gallery sizes (random boxes).
    #[arg(long, value_delimiter = ',', default_values_t = [10_000usize, 100_000, 1_000_000], value_parser = ui::whole::<usize>(bounds::Whole::new("a gallery size", 1, 100_000_000)))]
    pub sizes: Vec<usize>,
    /// Box dimension D.
    #[arg(long, default_value_t = 32, value_parser = ui::whole::<usize>(bounds::DIMENSION))]
    pub dim: usize,
    /// Results per query (ranked by enclosure).
    #[arg(long, default_value_t = 10, value_parser = ui::whole::<usize>(bounds::Whole::new("a number of images", 1, 100_000)))]
    pub k: usize,
    /// Queries timed per strategy; the time is their mean.
    #[arg(long, default_value_t = 20, value_parser = ui::whole::<usize>(SHORT_COUNT.named("a number of queries")))]
    pub queries: usize,
    /// Places the gallery covers (clusters of related boxes); 1 is the worst case for
    /// pruning, where every box is near every query.
    #[arg(long, default_value_t = 16, value_parser = ui::whole::<u64>(bounds::Whole::new("a number of places", 1, 1_000_000)))]
    pub places: u64,
}

#[derive(Debug, Clone, clap::Args)]
pub struct OverlapArgs {
    /// Scene folder [default: ../shared/data/7scenes-redkitchen].
    pub scene: Option<PathBuf>,
    #[command(flatten)]
    pub scene_options: SceneOptions,
    /// Frame pairs to time (frames i and i + 7, spread over the sequence).
    #[arg(long, default_value_t = 8, value_parser = ui::whole::<usize>(SHORT_COUNT.named("a number of pairs")))]
    pub pairs: usize,
    /// Pairs for the slow brute-force baseline (it takes tens of ms each).
    #[arg(long, default_value_t = 3, value_parser = ui::whole::<usize>(SHORT_COUNT.named("a number of pairs")))]
    pub brute_pairs: usize,
    #[arg(long, default_value_t = 5000, value_parser = ui::whole::<usize>(bounds::Whole::new("a number of points", 1, 1_000_000)))]
    pub points: usize,
    /// Python with SciPy for the cKDTree baseline [default: the project's .venv/bin/python];
    /// the row is skipped when it has no SciPy.
    #[arg(long)]
    pub python: Option<PathBuf>,
}

pub fn run(args: &Args) -> Result<()> {
    match &args.what {
        Bench::Overlap(a) => overlap::overlap(a),
        Bench::Query(a) => query(a),
        Bench::Train(a) => train::train(a),
    }
}

fn query(args: &QueryArgs) -> Result<()> {
    let mut config = boxes::bench::QueryBenchConfig {
        dim: args.dim,
        k: args.k,
        sizes: args.sizes.clone(),
        queries: args.queries,
        ..Default::default()
    };
    config.distribution.places = args.places;
    print!("{}", boxes::bench::run_query_bench(&config)?);
    Ok(())
}
