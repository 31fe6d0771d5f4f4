//! `boxoverlap overlap`: ground-truth overlaps for a scene.

mod args;

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use scenes::ground_truth::{
    peak_rss, pruned_share, write_outputs, FolderRun, JobOptions, Layout, MemoryBudget, PairSelection,
    RunMeta, RunOutcome, RunReport, Shard, Summary,
};
use scenes::{Frame, Measure};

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
    if scene.tracks.is_none() && args.measures.iter().any(|m| m == "all") {
        // `all`: every measure this scene can give.
        config.measures.retain(|&m| m != Measure::Sfm);
    }
    config.nso.validate().context("--radius")?;
    let mut frames: Vec<&Frame> = match args.split {
        Some(split) => scenes::split::select_in(&scene.frames, split, args.split_block)
            .into_iter()
            .map(|(_, f)| f)
            .collect(),
        None => scene.frames.iter().collect(),
    };
    if let Some(limit) = args.limit {
        frames.truncate(limit);
    }
    if let Some(against) = args.against {
        if Some(against) == args.split {
            return Err(ui::usage(format!(
                "--against {against} is --split itself: omit --against for the pairs within a split"
            )));
        }
        config.selection = PairSelection::Between { first: frames.len() };
        frames.extend(
            scenes::split::select_in(&scene.frames, against, args.split_block).into_iter().map(|(_, f)| f),
        );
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
        scene: scene_path.clone(),
        scene_fingerprint: Some(scene.fingerprint()),
        units: scene.units,
        metric_scale: args.metric_scale,
        split: args.split,
        against: args.against,
        empty_frames: Vec::new(),
    };
    println!("{}: {} frames, {radius_note}", scene_path.display(), frames.len());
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
    };
    crate::figures::draw_ground_truth(&args.out, whole.matrix.as_ref(), &whole.summary)?;
    println!("{}", report::ground_truth::summary(&whole.summary, &args.out));
    if let (Some(grid), Some((path, pairs, seconds))) = (crop_grid, &whole.crops) {
        println!(
            "crop grids ({}×{} cells) of {pairs} directed pairs in {seconds:.0} s: {}",
            grid.rows,
            grid.cols,
            path.display()
        );
    }
    if let Some((path, pairs, seconds)) = &whole.scales {
        println!(
            "geometric scales of {pairs} pairs (NSO ≥ {} both ways) in {seconds:.0} s: {}",
            scenes::ground_truth::SCALE_MIN_OVERLAP,
            path.display()
        );
    }
    Ok(Some(whole.summary))
}

/// The smallest crop-grid cell, in pixels per side: below it a cell holds a handful of
/// pixels, and the grids' size (rows × cols squared per pair) explodes for nothing.
const MIN_CELL_PIXELS: u32 = 4;

/// A grid whose cells are at least [`MIN_CELL_PIXELS`] on every frame.
fn check_crop_grid(grid: geometry::CellGrid, frames: &[&Frame]) -> Result<()> {
    let smallest = frames.iter().map(|f| (f.camera.width, f.camera.height)).min_by_key(|&(w, h)| w.min(h));
    if let Some((width, height)) = smallest {
        if u32::from(grid.rows) * MIN_CELL_PIXELS > height || u32::from(grid.cols) * MIN_CELL_PIXELS > width {
            return Err(ui::usage(format!(
                "--crop-grid {}x{} is too fine for {width}×{height} frames: cells must be at least \
                 {MIN_CELL_PIXELS} pixels a side (at most {}x{} here)",
                grid.rows,
                grid.cols,
                height / MIN_CELL_PIXELS,
                width / MIN_CELL_PIXELS
            )));
        }
    }
    Ok(())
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
    let started = Instant::now();
    let merged = scenes::ground_truth::read_shards(&args.shards)?;
    let meta: RunMeta = serde_json::from_value(merged.meta.clone()).context("the shards' run description")?;
    let report = RunReport {
        seconds_pairs: started.elapsed().as_secs_f64(),
        threads: rayon::current_num_threads(),
        peak_rss_bytes: peak_rss(),
        pruned_share: pruned_share(&merged.stats),
        shards: merged.stats,
        ..RunReport::default()
    };
    let listed = args.outputs.listed(merged.truth.names.len());
    let mut summary = Summary::new(meta, merged.key.config.clone(), &merged.truth, listed, report)?;
    // Ray's run folder holds the shard folders it merges, beside the outputs.
    atomic::Paths::new()
        .inputs("a shard folder", &args.shards)
        .output_entries("--out", &args.out, scenes::ground_truth::OUTPUT_ENTRIES)
        .check()?;
    let _out = atomic::OutputFolder::lock(&args.out)?;
    let matrix = write_outputs(&args.out, &merged.truth, &mut summary)?;
    crate::figures::draw_ground_truth(&args.out, matrix.as_ref(), &summary)?;
    println!("{}", report::ground_truth::summary(&summary, &args.out));
    Ok(summary)
}
