//! `boxoverlap overlap`: ground-truth overlaps for a scene.

mod args;

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use scenes::ground_truth::{
    FolderRun, JobOptions, Layout, MemoryBudget, PairSelection, RunMeta, RunOutcome, Shard, Summary,
};
use scenes::Frame;

use crate::data::open_scene_with;
use crate::ui;

pub use args::Args;

/// `boxoverlap overlap`: the whole job into --out, or one shard of it.
pub fn run(args: &Args) -> Result<Option<Summary>> {
    let scene_path = match &args.scene {
        Some(p) => p.clone(),
        None => crate::data::redkitchen()?,
    };
    let scene = open_scene_with(&scene_path, &args.scene_options)?;
    let (mut config, radius_note) = args.config(scene.units);
    if args.measures.iter().any(|m| m == "all") {
        // `all`: every measure this scene can give.
        config.measures.retain(|&m| scene.can_compute(m));
    }
    config.nso.validate().context("--radius")?;
    if let Some(against) = args.against.filter(|&a| Some(a) == args.split) {
        return Err(ui::usage(format!(
            "--against {against} is --split itself: omit --against for the pairs within a split"
        )));
    }
    let (frames, second_group) =
        scenes::split::job_frames(&scene.frames, (args.split, args.against), args.split_block, args.limit);
    if let Some(first) = second_group {
        config.selection = PairSelection::Between { first };
    }
    if frames.len() < 2 {
        bail!("{}: need at least 2 frames, the selection has {}", scene_path.display(), frames.len());
    }
    if args.outputs == Layout::Sparse && matches!(config.selection, PairSelection::Sampled { .. }) {
        return Err(ui::usage(
            "--outputs sparse needs --pairs all or --against: the unlisted pairs of a sample are not known to be 0",
        ));
    }
    if let Some(grid) = args.crop_grid {
        check_crop_grid(grid, &frames)?;
    }
    // The default grid is left out, with a note, where the frames are too small for it.
    let crop_grid = args.crop_grid().filter(|&grid| {
        let fits = check_crop_grid(grid, &frames);
        if let Err(e) = &fits {
            eprintln!("note: no crop grids ({e:#})");
        }
        fits.is_ok()
    });
    atomic::Paths::new().input("the scene", &scene_path).output("--out", &args.out).check()?;
    let _out = atomic::OutputFolder::lock(&args.out)?;
    let options = JobOptions {
        memory: args.memory.unwrap_or_else(MemoryBudget::for_this_machine),
        prune: !args.no_prune,
    };
    let meta = RunMeta {
        metric_scale: args.metric_scale,
        split: args.split,
        against: args.against,
        ..RunMeta::of_scene(&scene_path, &scene)
    };
    let what = if scene.is_tracks_only() { "SfM measures from the tracks alone" } else { &radius_note };
    println!("{}: {} frames, {what}", scene_path.display(), frames.len());
    let bars = ui::StageBars::default();
    let outcome = FolderRun {
        scene: &scene,
        frames,
        config,
        options,
        meta,
        out: &args.out,
        shard: args.shard,
        layout: args.outputs,
        crop_grid,
        scales: args.scales(),
        sfm_conventions: args.sfm_conventions,
    }
    .run(&bars)?;
    drop(bars);
    let shard = args.shard.unwrap_or(Shard::WHOLE);
    let whole = match outcome {
        RunOutcome::ShardDone => {
            println!("shard {shard} is already complete in {}", args.out.display());
            return Ok(None);
        }
        RunOutcome::Shard { stats, report } => {
            println!("{}", report::ground_truth::run(&report, &args.out));
            println!(
                "shard {shard}: {} directed pairs in {}; merge all {} with `boxoverlap overlap-merge`",
                stats.directed_pairs,
                args.out.display(),
                shard.count
            );
            return Ok(None);
        }
        RunOutcome::Whole(whole) => whole,
        RunOutcome::Tracks(tracks) => {
            println!("{}", report::ground_truth::tracks(&tracks, &args.out));
            return Ok(None);
        }
    };
    report::ground_truth::pictures(&args.out, whole.matrix.as_ref(), &whole.summary)?;
    println!("{}", report::ground_truth::summary(&whole.summary, &args.out));
    report::ground_truth::written_beside(&whole, crop_grid).iter().for_each(|line| println!("{line}"));
    Ok(Some(whole.summary))
}

/// The crop grid fits the smallest of the frames ([`geometry::CellGrid::fits`]).
fn check_crop_grid(grid: geometry::CellGrid, frames: &[&Frame]) -> Result<()> {
    let smallest = frames.iter().map(|f| (f.camera.width, f.camera.height)).min_by_key(|&(w, h)| w.min(h));
    match smallest {
        Some((width, height)) => grid.fits(width, height).map_err(ui::usage),
        None => Ok(()),
    }
}

/// `boxoverlap overlap-merge`: the shards of one job, joined into its outputs.
#[derive(Debug, Clone, clap::Args)]
#[command(after_long_help = "Reads the folders that `overlap … --shard I/N --out DIR` wrote \
    (each holds shard.json and shard.pairs.jsonl) and writes to --out what one unsharded run \
    writes: the data files are byte-identical to a single run's, and overlap.json differs only in \
    its \"run\" part (timing, memory, pruning, one entry per shard).\n\n\
    Refused, naming the folder: a missing or duplicate shard, an unfinished shard (rerun its \
    command: it resumes), or shards of other settings, frames or inputs.\n\n\
    Example:\n  \
    boxoverlap overlap --split train --shard 0/2 --out runs/gt-0\n  \
    boxoverlap overlap --split train --shard 1/2 --out runs/gt-1\n  \
    boxoverlap overlap-merge runs/gt-0 runs/gt-1 --out runs/gt-train")]
pub struct MergeArgs {
    /// The shard folders (all N of one job, any order).
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
    /// Dense or sparse outputs, as `overlap --outputs`.
    #[arg(long, default_value_t = Layout::Auto, value_parser = ui::choice::<Layout>())]
    pub outputs: Layout,
    /// Output folder.
    #[arg(long, short)]
    pub out: PathBuf,
}

pub fn merge(args: &MergeArgs) -> Result<Summary> {
    // Ray's run folder holds the shard folders it merges, beside the outputs.
    atomic::Paths::new()
        .inputs("a shard folder", &args.shards)
        .output_entries("--out", &args.out, scenes::ground_truth::OUTPUT_ENTRIES)
        .check()?;
    let _out = atomic::OutputFolder::lock(&args.out)?;
    let (summary, matrix) = scenes::ground_truth::merge_shards(&args.shards, args.outputs, &args.out)?;
    report::ground_truth::pictures(&args.out, matrix.as_ref(), &summary)?;
    println!("{}", report::ground_truth::summary(&summary, &args.out));
    Ok(summary)
}
