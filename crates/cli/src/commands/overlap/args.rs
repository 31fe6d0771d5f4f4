//! `boxoverlap overlap`'s options and the job settings they make.

use std::path::PathBuf;

use geometry::{NormalSupport, NormalWeighting, Radius};
use scenes::ground_truth::{
    Layout, MemoryBudget, OverlapChoices, OverlapConfig, PairSelection, PointCount, Shard,
};
use scenes::{Measure, Split, Units};

use crate::data::SceneOptions;
use crate::ui;

#[derive(Debug, Clone, clap::Args)]
#[command(after_long_help = "Outputs in --out:\n  \
    pairs.txt      one directed overlap per line: `name_a name_b nso(a→b)` (the released pair-list format)\n  \
    pairs.csv      both directions per pair: nso_ab, nso_ba, hits, point counts, frustum_ab, frustum_ba\n  \
                   (and <measure>_ab, <measure>_ba for each --measure)\n  \
    nso.npy        float32 matrix, row i = source frame i (NumPy .npy; NaN = not computed)\n  \
    nso.names.txt  the frame names of the matrix rows, one per line\n  \
    <measure>.npy  with --measure: its matrix, as nso.npy (and <measure>.names.txt; sfm-scale: sfm_scale.npy)\n  \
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
    #[arg(long, default_value_t = 0, value_parser = ui::whole::<u64>(bounds::SEED))]
    pub seed: u64,
    /// Depth at which frustums are truncated for the frustum-overlap baseline.
    #[arg(long, default_value_t = scenes::ground_truth::DEFAULT_FRUSTUM_FAR, allow_negative_numbers = true, value_parser = ui::real(bounds::LENGTH))]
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
    #[arg(long, default_value_t = Layout::Auto, value_parser = ui::choice::<Layout>())]
    pub outputs: Layout,
    /// Compute only part I of N (0-based) into --out; join the parts with `overlap-merge`.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
    /// Also write crops.safetensors: every overlapping directed pair accounted per cell of a
    /// ROWSxCOLS grid, so that `train --crops` can train on crops of whole cells (zooms) with
    /// their exact overlaps (a second pass over the pairs, a seventh to a half as long as the
    /// first; `16x20` suits 4:3 frames) [default: 16x20 with --split train, which train
    /// reads; none otherwise]. Not with --shard.
    #[arg(long, value_name = "ROWSxCOLS", value_parser = parse_grid, conflicts_with_all = ["shard", "no_crop_grid"])]
    pub crop_grid: Option<geometry::CellGrid>,
    /// Write no crop grids, also with --split train.
    #[arg(long)]
    pub no_crop_grid: bool,
    /// Also write scales.csv: the geometric relative scale of every pair with NSO ≥ 0.1 both
    /// ways, which `train`'s scale term learns (about a tenth of the pairs' time) [default:
    /// with --split train]. Not with --shard.
    #[arg(long, overrides_with = "no_scales", conflicts_with = "shard")]
    pub scales: bool,
    /// Write no scales.csv, also with --split train.
    #[arg(long, overrides_with = "scales")]
    pub no_scales: bool,
    /// Search every pair, also those the footprints prove disjoint (the same numbers, slower;
    /// for checking the pruning).
    #[arg(long, hide_short_help = true)]
    pub no_prune: bool,
    /// Also compute this overlap measure in the same job (repeat the option for several, or
    /// `all`): each gets a pair of columns `<measure>_ab`, `<measure>_ba` in pairs.csv and its
    /// matrix `<measure>.npy` (with `<measure>.names.txt`; `sfm-scale` is written `sfm_scale`).
    /// NSO and the frustum overlap are always computed; `all` leaves out the SfM ones on
    /// scenes without a sparse model. An undefined value (an SfM frame without points, a scale
    /// ratio without a shared point) is an empty cell and NaN in the matrix. The definitions,
    /// with the lines of the code they follow: docs/src/overlap-measures.md.
    #[arg(long = "measure", value_name = "MEASURE", value_parser = ui::choice_or_all::<Measure>())]
    pub measures: Vec<String>,
    /// How the SfM matrices of a sparse model alone (`--format colmap-sparse`) write undefined
    /// entries: `nan`, or `d2net` for D2-Net's -1 (also on the diagonal) as its scene files hold.
    #[arg(long, default_value_t = geometry::SfmConventions::Nan, value_parser = ui::choice::<geometry::SfmConventions>())]
    pub sfm_conventions: geometry::SfmConventions,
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
    /// Whether this run computes a training split's ground truth, which gets what `train`
    /// reads beside it by default: every pair of `--split train`, in one piece.
    fn is_training_split(&self) -> bool {
        self.split == Some(Split::Train)
            && self.against.is_none()
            && self.shard.is_none()
            && matches!(self.pairs, Count::All)
    }

    /// The crop grid to write, if any.
    pub fn crop_grid(&self) -> Option<geometry::CellGrid> {
        match self.crop_grid {
            Some(grid) => Some(grid),
            None if !self.no_crop_grid && self.is_training_split() => Some(geometry::CellGrid::DEFAULT),
            None => None,
        }
    }

    /// Whether to write scales.csv.
    pub fn scales(&self) -> bool {
        self.scales || (!self.no_scales && self.is_training_split())
    }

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
