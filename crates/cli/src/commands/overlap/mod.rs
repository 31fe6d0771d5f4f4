//! `boxoverlap overlap`: ground-truth overlaps for a scene.

mod args;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use scenes::ground_truth::{
    human_bytes, peak_rss, pruned_share, write_outputs, GroundTruth, JobOptions, JobStats, MemoryBudget,
    OverlapJob, PairSelection, ResultLog, RunMeta, RunReport, Shard, ShardFiles, Summary, RESUME_LOG,
};
use scenes::{Frame, Measure};

use crate::data::open_scene_with;
use crate::ui;

pub use args::{Args, Count, Outputs};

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
    if args.outputs == Outputs::Sparse && matches!(config.selection, PairSelection::Sampled { .. }) {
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

    let started = Instant::now();
    let bar = ui::progress(frames.len() as u64, "frames");
    let job =
        OverlapJob::prepare_with_tracks(frames, scene.tracks.as_ref(), config, options, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let seconds_surveys = started.elapsed().as_secs_f64();
    let empty_frames: Vec<String> = job.empty_frames().into_iter().map(str::to_owned).collect();
    for name in &empty_frames {
        eprintln!("warning: frame {name} has no valid depth pixel; its overlaps are 0");
    }
    let meta = RunMeta {
        scene: scene_path.clone(),
        scene_fingerprint: Some(scene.fingerprint()),
        units: scene.units,
        metric_scale: args.metric_scale,
        split: args.split,
        against: args.against,
        empty_frames,
    };
    println!("{}: {} frames, {radius_note}", scene_path.display(), job.names().len());

    let shard = args.shard.unwrap_or(Shard::WHOLE);
    if args.shard.is_some() && args.out.join(scenes::ground_truth::SHARD_FILE).exists() {
        let done = ShardFiles::read(&args.out)?;
        if done.key != *job.key() || done.shard != shard {
            bail!(
                "{}: holds shard {} of another job ({}); use another --out or delete it",
                args.out.display(),
                done.shard,
                done.key.difference(job.key())
            );
        }
        println!("shard {shard} is already complete in {}", args.out.display());
        return Ok(None);
    }
    let (mut log, done) = ResultLog::open(&args.out.join(RESUME_LOG), job.key(), shard)?;
    let started_pairs = Instant::now();
    let bar = ui::progress(job.shard_pairs(shard), "directed pairs");
    let (results, stats) = job.run(shard, &mut log, done, &|n| bar.inc(n))?;
    bar.finish_and_clear();
    let seconds_pairs = started_pairs.elapsed().as_secs_f64();
    let report = |stats: Vec<JobStats>| RunReport {
        seconds_surveys,
        seconds_pairs,
        threads: rayon::current_num_threads(),
        memory_budget_bytes: options.memory.0,
        peak_rss_bytes: peak_rss(),
        pruned_share: pruned_share(&stats),
        shards: stats,
    };
    if args.shard.is_some() {
        let meta_json = serde_json::to_value(&meta)?;
        let report = report(vec![stats.clone()]);
        log.finish_shard(&args.out, job.key(), shard, job.pairs(), meta_json, &stats)?;
        print_run(&report, &args.out);
        println!(
            "shard {shard}: {} directed pairs in {}; merge all {} with `boxoverlap overlap-merge`",
            stats.directed_pairs,
            args.out.display(),
            shard.count
        );
        return Ok(None);
    }
    let truth = GroundTruth { names: job.names(), pairs: job.pairs().to_vec(), results };
    let listed = args.outputs.listed(truth.names.len());
    let mut summary = Summary::new(meta, job.config().clone(), &truth, listed, report(vec![stats]))?;
    // What an earlier run into this folder wrote beside its pairs must not be read as this
    // one's: it goes before the new pairs come (and is written again where asked).
    for name in [scenes::ground_truth::CROPS_FILE, scenes::ground_truth::SCALES_FILE] {
        let path = args.out.join(name);
        if path.is_file() {
            std::fs::remove_file(&path)
                .with_context(|| format!("removing the earlier run's {}", path.display()))?;
        }
    }
    write_all(&args.out, &truth, &mut summary)?;
    print_summary(&summary, &args.out);
    if let Some(grid) = crop_grid {
        // Before the resume log goes: a failed pass reruns without the first one.
        let started = Instant::now();
        let with_hits = truth.results.values().filter(|d| d.hits > 0).count() as u64;
        let bar = ui::progress(with_hits, "directed pairs, per cell");
        let grids = job.crop_grids(grid, &truth.results, &|n| bar.inc(n))?;
        bar.finish_and_clear();
        let path = args.out.join(scenes::ground_truth::CROPS_FILE);
        grids.write(&path)?;
        println!(
            "crop grids ({}×{} cells) of {} directed pairs in {:.0} s: {}",
            grid.rows,
            grid.cols,
            grids.pairs.len(),
            started.elapsed().as_secs_f64(),
            path.display()
        );
    }
    let scales_path = args.out.join(scenes::ground_truth::SCALES_FILE);
    if args.scales() {
        let started = Instant::now();
        let bar = ui::progress(truth.names.len() as u64, "scales");
        let scales = scenes::ground_truth::PairScales::compute(&scene, &truth, &|| bar.inc(1))?;
        bar.finish_and_clear();
        scales.write(&scales_path)?;
        println!(
            "geometric scales of {} pairs (NSO ≥ {} both ways) in {:.0} s: {}",
            scales.pairs.len(),
            scenes::ground_truth::SCALE_MIN_OVERLAP,
            started.elapsed().as_secs_f64(),
            scales_path.display()
        );
    }
    log.finish()?;
    Ok(Some(summary))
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
    #[arg(long, value_enum, default_value_t = Outputs::Auto)]
    pub outputs: Outputs,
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
    write_all(&args.out, &merged.truth, &mut summary)?;
    print_summary(&summary, &args.out);
    Ok(summary)
}

/// [`write_outputs`] and the pictures of the matrix and the histogram.
fn write_all(out: &Path, truth: &GroundTruth, summary: &mut Summary) -> Result<()> {
    if let Some(matrix) = write_outputs(out, truth, summary)? {
        plot::matrix(&out.join("nso"), &matrix)?;
    }
    plot::histogram(&out.join("nso_hist"), "directed NSO", "directed pairs", &summary.histogram)?;
    Ok(())
}

fn print_summary(s: &Summary, out: &Path) {
    let mut table = ui::table(["NSO range", "directed pairs", "share"]);
    for (i, count) in s.histogram.iter().enumerate() {
        let share = *count as f64 / s.directed.max(1) as f64;
        table.add_row([
            format!("{:.1}–{:.1}", i as f64 / 10.0, (i + 1) as f64 / 10.0),
            count.to_string(),
            format!("{:.1}%", 100.0 * share),
        ]);
    }
    println!("{table}");
    println!(
        "{} frames, {} pairs ({} directed); mean NSO {:.3} (sampling error ≤ {:.4} mean, {:.4} max), {:.1}% zero, \
         mean |NSO(a→b) − NSO(b→a)| {:.3}",
        s.frames,
        s.pairs,
        s.directed,
        s.mean_nso,
        s.sampling_error.mean,
        s.sampling_error.max,
        100.0 * s.share_zero,
        s.mean_asymmetry
    );
    print_run(&s.run, out);
}

fn print_run(r: &RunReport, out: &Path) {
    let sum = |f: fn(&JobStats) -> u64| r.shards.iter().map(f).sum::<u64>();
    let searched = sum(|s| s.searched_pairs);
    println!(
        "surveys {:.1} s, pairs {:.1} s ({:.2} ms per searched directed pair on {} threads); {} resumed, {} pruned \
         ({:.1}%), {} searched; {} target builds, {} at once; peak RSS {} of a {} budget; outputs in {}",
        r.seconds_surveys,
        r.seconds_pairs,
        1e3 * r.seconds_pairs / searched.max(1) as f64,
        r.threads,
        sum(|s| s.resumed_pairs),
        sum(|s| s.pruned_pairs),
        100.0 * r.pruned_share,
        searched,
        sum(|s| s.target_builds),
        r.shards.iter().map(|s| s.concurrent_targets).max().unwrap_or(0),
        r.peak_rss_bytes.map_or("?".into(), human_bytes),
        human_bytes(r.memory_budget_bytes),
        out.display()
    );
}
