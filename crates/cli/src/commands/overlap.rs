//! `boxoverlap overlap`: ground-truth overlaps for a scene.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use geometry::{NormalSupport, NormalWeighting, Radius};
use scenes::ground_truth::{
    human_bytes, peak_rss, pruned_share, write_outputs, GroundTruth, JobOptions, JobStats, MemoryBudget,
    OverlapChoices, OverlapConfig, OverlapJob, PairSelection, PointCount, ResultLog, RunMeta, RunReport,
    Shard, ShardFiles, Summary, RESUME_LOG,
};
use scenes::pairs::Listed;
use scenes::{Frame, Measure, Split, Units};

use crate::data::{open_scene_with, SceneOptions};
use crate::ui;

#[derive(Debug, Clone, clap::Args)]
#[command(after_long_help = "Outputs in --out:\n  \
    pairs.txt      one directed overlap per line: `name_a name_b nso(a→b)` (the released pair-list format)\n  \
    pairs.csv      both directions per pair: nso_ab, nso_ba, hits, point counts, frustum_ab, frustum_ba\n  \
                   (and <measure>_ab, <measure>_ba for each --measure)\n  \
    nso.npy        float32 matrix, row i = source frame i (NumPy .npy; NaN = not computed)\n  \
    nso.names.txt  the frame names of the matrix rows, one per line\n  \
    <measure>.npy  with --measure: its matrix, as nso.npy (and <measure>.names.txt)\n  \
    overlap.json   the parameters, counts, sampling error, histogram; under \"run\" timing, memory, pruning\n  \
    nso.png/.svg   the matrix as a heat map; nso_hist.svg/.png its histogram\n  \
    crops.safetensors  with --crop-grid: the per-cell overlaps that `train --crops` trains crops with\n\n\
    Exact by default: each frame's 5,000 sampled points (--points) are searched among every valid \
    pixel of the other frame (--target-points all), so NSO is an unbiased estimate of the \
    full-resolution value (its binomial standard error is in overlap.json).\n\n\
    Memory: frames' searched surfaces are built on demand, a wave at a time, within --memory; \
    each is built once per job. Pairs whose footprints (bounding boxes, then a grid of 4-radius \
    cells) prove them disjoint get exactly 0 without a search.\n\n\
    An interrupted run leaves overlap.partial.jsonl; running the same command again resumes from it \
    (a log of other settings, frames or changed inputs is refused).\n\n\
    Shards: `--shard I/N` computes part I of N (target frames balanced by expected cost) into --out; \
    `boxoverlap overlap-merge DIR… --out OUT` joins the N folders into the outputs of one run \
    (scripts/ray_overlap.py runs the shards on a Ray cluster).\n\n\
    Examples:\n  \
    boxoverlap overlap --split train --out runs/gt-train      # all 359,400 directed pairs\n  \
    boxoverlap overlap --split train --crop-grid 16x20 --out runs/gt-train   # and its crop grids\n  \
    boxoverlap overlap --split val --pairs 100 --out runs/gt-val\n  \
    boxoverlap overlap --split test --against train --out runs/gt-test-train   # 200 × 600 pairs\n  \
    boxoverlap overlap runs/synth --out runs/synth-gt\n  \
    boxoverlap overlap --split train --shard 0/2 --out runs/gt-train-0   # and 1/2, then overlap-merge\n  \
    boxoverlap overlap --split val --measure superglue --out runs/gt-val   # NSO beside SuperGlue's score")]
pub struct Args {
    /// Scene folder [default: ../shared/data/7scenes-redkitchen].
    pub scene: Option<PathBuf>,
    #[command(flatten)]
    pub scene_options: SceneOptions,
    /// Only the frames of this split (frame i is in block i/50: test if block%5==4, val if
    /// block%5==2, else train). All frames if omitted.
    #[arg(long)]
    pub split: Option<Split>,
    /// Instead of the pairs within --split, every pair of a --split frame with a frame of this
    /// split (e.g. `--split test --against train`: the query × gallery overlaps that
    /// `localize` uses for its NSO oracle).
    #[arg(long, requires = "split", conflicts_with = "pairs")]
    pub against: Option<Split>,
    /// Frames per split block (see --split; smaller for short sequences, e.g. the demo's 5).
    #[arg(long, default_value_t = scenes::split::BLOCK, value_parser = ui::count::<usize>("a number of frames per block"))]
    pub split_block: usize,
    /// Only the first N frames (after the split; with --against, of --split only).
    #[arg(long, value_parser = ui::count::<usize>("a number of frames"))]
    pub limit: Option<usize>,
    /// `all` unordered pairs, or N partners per image sampled evenly across overlap ranges.
    #[arg(long, default_value = "all")]
    pub pairs: Count,
    /// Points sampled per image whose overlap is measured (the paper used 5,000). Sampling
    /// the measured points is unbiased; overlap.json reports the binomial standard error.
    #[arg(long, default_value_t = scenes::ground_truth::DEFAULT_POINTS, conflicts_with = "all_points", value_parser = ui::count::<usize>("a number of points"))]
    pub points: usize,
    /// Measure every valid pixel instead of a sample (no sampling error; ~60× the searches).
    #[arg(long)]
    pub all_points: bool,
    /// Points of each frame searched for neighbours: `all` valid pixels (exact), or N sampled
    /// as the paper did. A sampled target is BIASED LOW: it misses true neighbours, so NSO reads
    /// 0.02–0.03 low on redkitchen at 5,000 points and 0.06–0.15 low on a deeper room.
    #[arg(long, default_value = "all")]
    pub target_points: Count,
    /// Neighbour radius: a length in the scene's units (`0.05`: 5 cm on metric RGB-D data,
    /// about Kinect depth noise at 2 m), or a share of each measured point's depth (`2.5%`:
    /// the same in any units, 5 cm at 2 m, growing with depth as sensor noise does)
    /// [default: 0.05 for metric scenes (folders, 7-Scenes, TUM, synth); 2.5% for COLMAP and
    /// MegaDepth, whose units are whatever the reconstruction chose].
    #[arg(long, allow_negative_numbers = true, value_parser = parse_radius)]
    pub radius: Option<Radius>,
    /// Metres per scene unit, for SfM scenes whose scale you know (e.g. from a measured
    /// distance): the default radius becomes 0.05 m, and a metric --radius and --frustum-far
    /// are read in metres.
    #[arg(long, value_name = "FACTOR", allow_negative_numbers = true, value_parser = ui::real(bounds::METRIC_SCALE))]
    pub metric_scale: Option<f64>,
    /// How an overlapping point weighs by the agreement of its normal with its neighbour's.
    #[arg(long, default_value_t = NormalWeighting::Cos01, value_parser = ui::choice::<NormalWeighting>())]
    pub weighting: NormalWeighting,
    /// The neighbours each normal's plane is fitted to: a support radius, metric (`0.15`) or
    /// relative to depth (`7.5%`), cut at depth discontinuities; or `3x3` pixels, as earlier
    /// versions did (noise on real sensors: 100→101 on redkitchen weighs 0.85 instead of ≈ 1)
    /// [default: three NSO radii, 0.15 m with the metric default, 7.5% with the relative one].
    #[arg(long, value_parser = parse_normal_support)]
    pub normal_support: Option<NormalSupport>,
    /// Seed of the point sampling and pair sampling.
    #[arg(long, default_value_t = 0, value_parser = ui::seed)]
    pub seed: u64,
    /// Depth at which frustums are truncated for the frustum-overlap baseline.
    #[arg(long, default_value_t = scenes::ground_truth::DEFAULT_FRUSTUM_FAR, allow_negative_numbers = true, value_parser = ui::length)]
    pub frustum_far: f64,
    /// Output folder.
    #[arg(long, short)]
    pub out: PathBuf,
    /// Bound on the job's memory (peak RSS), e.g. 2G or 512M [default: half of the memory
    /// available, at most 3/4 of the total]. Fewer searched surfaces are held at once under a
    /// smaller budget; the numbers do not change.
    #[arg(long, value_parser = parse_memory)]
    pub memory: Option<MemoryBudget>,
    /// What to write: `dense` (every pair in pairs.txt/pairs.csv, the n×n nso.npy and
    /// nso.png), `sparse` (only pairs with a non-zero direction, no matrix: every other pair
    /// of the job is 0; train, eval and localize read both), or `auto` (dense up to 20,000
    /// frames).
    #[arg(long, value_enum, default_value_t = Outputs::Auto)]
    pub outputs: Outputs,
    /// Compute only part I of N (0-based) into --out; join the parts with `overlap-merge`.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
    /// Also write crops.safetensors: every overlapping directed pair accounted per cell of a
    /// ROWSxCOLS grid, so that `train --crops` can train on crops of whole cells (zooms) with
    /// their exact overlaps (a second pass over the pairs, about as long as the first;
    /// `16x20` suits 4:3 frames). Not with --shard.
    #[arg(long, value_name = "ROWSxCOLS", value_parser = parse_grid, conflicts_with = "shard")]
    pub crop_grid: Option<geometry::CellGrid>,
    /// Search every pair, also those the footprints prove disjoint (the same numbers, slower;
    /// for checking the pruning).
    #[arg(long, hide_short_help = true)]
    pub no_prune: bool,
    /// Also compute this overlap measure in the same job (repeat the option for several, or
    /// `all`): each gets a pair of columns `<measure>_ab`, `<measure>_ba` in pairs.csv and its
    /// matrix `<measure>.npy` (with `<measure>.names.txt`). NSO and the frustum overlap are
    /// always computed; `all` leaves out sfm on scenes without a sparse model. The definitions, with the lines of the code they follow:
    /// docs/src/overlap-measures.md.
    #[arg(long = "measure", value_name = "MEASURE", value_parser = ui::choice_or_all::<Measure>())]
    pub measures: Vec<String>,
}

fn parse_grid(s: &str) -> Result<geometry::CellGrid, String> {
    let (rows, cols) =
        s.split_once(['x', '×']).ok_or_else(|| format!("{s:?}: expected ROWSxCOLS, e.g. 16x20"))?;
    let number =
        |t: &str| t.trim().parse::<u16>().map_err(|e| format!("{s:?}: {t:?} is not a cell count ({e})"));
    geometry::CellGrid::new(number(rows)?, number(cols)?).map_err(|e| e.to_string())
}

fn parse_normal_support(s: &str) -> Result<NormalSupport, String> {
    s.parse()
}

fn parse_radius(s: &str) -> Result<Radius, String> {
    s.parse()
}

fn parse_memory(s: &str) -> Result<MemoryBudget, String> {
    MemoryBudget::parse(s)
}

/// Dense or sparse outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Outputs {
    Auto,
    Dense,
    Sparse,
}

/// Above this many frames `--outputs auto` writes sparse outputs (a dense float32 matrix of
/// 20,000 frames is 1.6 GB).
const DENSE_UP_TO: usize = 20_000;

impl Outputs {
    fn listed(self, frames: usize) -> Listed {
        match self {
            Self::Dense => Listed::All,
            Self::Sparse => Listed::Nonzero,
            Self::Auto if frames > DENSE_UP_TO => Listed::Nonzero,
            Self::Auto => Listed::All,
        }
    }
}

/// `all`, or a positive count.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Count {
    All,
    N(usize),
}

impl std::str::FromStr for Count {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "all" => Ok(Self::All),
            n => bounds::count("`all` or a count").parse(n).map(Self::N).map_err(|e| e.to_string()),
        }
    }
}

impl From<Count> for PointCount {
    fn from(count: Count) -> Self {
        match count {
            Count::All => Self::All,
            Count::N(n) => Self::Sample(n),
        }
    }
}

impl Args {
    /// The job's settings for a scene in `units`, and why the radius is what it is
    /// ([`OverlapConfig::for_units`], which the Python package calls too).
    pub fn config(&self, units: Units) -> (OverlapConfig, String) {
        let choices = OverlapChoices {
            radius: self.radius,
            metric_scale: self.metric_scale,
            normal_support: self.normal_support,
            weighting: self.weighting,
            points: if self.all_points { PointCount::All } else { PointCount::Sample(self.points) },
            target_points: self.target_points.into(),
            frustum_far: Some(self.frustum_far),
            seed: self.seed,
            selection: match self.pairs {
                Count::All => PairSelection::All,
                Count::N(per_image) => PairSelection::Sampled { per_image, seed: self.seed },
            },
            // The parser let only the names of measures and `all` through.
            measures: Measure::extras_named(&self.measures).unwrap_or_default(),
        };
        OverlapConfig::for_units(units, &choices)
    }
}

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
    write_all(&args.out, &truth, &mut summary)?;
    print_summary(&summary, &args.out);
    if let Some(grid) = args.crop_grid {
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

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn config(extra: &[&str], units: Units) -> (OverlapConfig, String) {
        let argv = ["overlap", "--out", "o"].iter().chain(extra).copied();
        Cli::try_parse_from(argv).unwrap().args.config(units)
    }

    #[test]
    fn the_default_radius_follows_the_scenes_units_and_metric_scale_converts_metres() {
        let (metric, why) = config(&[], Units::Metric);
        assert_eq!(metric.nso.radius, Radius::Metric(0.05));
        assert!(why.contains("metric scenes"), "{why}");
        let (sfm, why) = config(&[], Units::Arbitrary);
        assert_eq!(sfm.nso.radius, Radius::Relative(0.025));
        assert!(why.contains("2.5%") && why.contains("--metric-scale"), "{why}");
        // 0.2 m per unit: 5 cm is 0.25 units, the 4 m frustum 20 units.
        let (scaled, why) = config(&["--metric-scale", "0.2"], Units::Arbitrary);
        assert_eq!(scaled.nso.radius, Radius::Metric(0.25));
        assert_eq!(scaled.frustum_far, 20.0);
        assert!(why.contains("0.2 m per unit"), "{why}");
        let (given, _) = config(&["--radius", "0.1", "--metric-scale", "0.5"], Units::Arbitrary);
        assert_eq!(given.nso.radius, Radius::Metric(0.2));
        let (relative, _) = config(&["--radius", "4%", "--metric-scale", "0.5"], Units::Metric);
        assert_eq!(relative.nso.radius, Radius::Relative(0.04), "a share of depth has no units");
        let bad =
            Cli::try_parse_from(["overlap", "--out", "o", "--metric-scale", "-2"]).map(drop).unwrap_err();
        assert_eq!(bad.kind(), clap::error::ErrorKind::ValueValidation);
        assert!(bad.to_string().contains("--metric-scale"), "{bad}");
    }
}
