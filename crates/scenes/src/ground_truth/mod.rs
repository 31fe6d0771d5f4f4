//! The ground-truth job: NSO in both directions and frustum overlap for many pairs of a
//! scene's frames, exact by default, in bounded memory, prunable, shardable and resumable.
//!
//! How it runs. NSO(x→y) needs x's measured points (the *source*: 5,000 sampled by default)
//! and y's searched surface (the *target*: every valid pixel by default, indexed). Sources are
//! small, targets are large (~10 MB at 640×480), so the job
//! 1. surveys every frame once ([`FrameSurvey`]): the source points, kept resident; the
//!    frustum; the footprints that prove pairs disjoint; a fingerprint of the inputs;
//! 2. walks the pair matrix *by target column*: a wave of targets is built (as many at once
//!    as the memory budget allows), every directed pair x→y into them is searched, the wave's
//!    columns are appended to the resume log, and the targets are dropped. Each target is
//!    built once per job (twice with stratified pair sampling, whose coarse estimate is a
//!    first walk); when the sources themselves are too large to keep (every pixel as source),
//!    the rows come in blocks and each target is built once per block.
//!
//! Pairs whose footprints prove that no point of x has a point of y within the radius
//! ([`geometry::Footprint`]) get exactly 0 without a search. Shards split the target columns
//! by expected cost; shards merge into the same outputs as one run ([`read_shards`]).

mod crops;
mod frames;
mod job;
mod log;
mod origin;
mod outputs;
mod plan;
mod run;
mod scales;
mod tracks;

use std::path::Path;

use geometry::{
    frustum_overlap, surface_scale, Frustum, IndexedSurface, NormalSupport, NormalWeighting, NsoParams,
    PointSampling, Radius, SurfaceCloud, SurfaceScale,
};
use serde::{Deserialize, Serialize};

pub use crate::pairs::PairSelection;
pub use crops::{CropGrids, CropWindow, CROPS_FILE};
pub use frames::{build_target, survey, FrameSurvey};
pub use job::{
    Column, ColumnOf, Directed, DirectedResults, GroundTruth, InMemory, JobKey, JobOptions, JobStats,
    OverlapJob, ResultSink,
};
pub use log::{read_shards, MergedShards, ResultLog, ShardFiles, SHARD_FILE, SHARD_PAIRS_FILE};
pub use origin::{Origin, OriginCheck, SUMMARY_FILE};
pub use outputs::{pruned_share, write_outputs, RunMeta, RunReport, SamplingError, Summary, OUTPUT_ENTRIES};
pub use plan::{current_rss, human_bytes, machine_memory, peak_rss, MemoryBudget, Shard};
pub use run::{merge_shards, FolderRun, Layout, RunOutcome, RunProgress, Silent, WholeRun};
pub use scales::{geometric_scales, DirectedScales, PairScales, SCALES_FILE, SCALE_MIN_OVERLAP};
pub use tracks::{write_tracks_outputs, SfmMatrices, TracksSummary, TRACKS_PAIRS_FILE};

use crate::error::{Result, ScenesError};
use crate::frame::{Frame, Units};
use crate::pairs::PairRecord;

/// The resume log of an unfinished run or shard, in its output folder.
pub const RESUME_LOG: &str = "overlap.partial.jsonl";

/// Everything that determines the numbers; stored with the outputs and the checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OverlapConfig {
    pub nso: NsoParams,
    /// The points of each frame whose overlap is measured (the source of NSO(x→y)). Sampling
    /// them gives an unbiased estimate of the full-resolution NSO (binomial error ≤
    /// √(p(1−p)/n), ≤ 0.0071 at 5,000 points).
    pub sampling: PointSampling,
    /// The points of each frame searched for neighbours (the target). `All` (the default) is
    /// exact. A sampled target, as the paper and the released generator used, misses true
    /// neighbours, so NSO reads low: 0.02–0.03 on redkitchen at 5,000 points, 0.06–0.15 on
    /// a deeper room.
    pub target_sampling: PointSampling,
    /// The neighbours each normal's plane is fitted to (for the normal weighting).
    pub normals: NormalSupport,
    /// Frustums are truncated at this depth for the frustum-overlap baseline.
    pub frustum_far: f64,
    pub selection: PairSelection,
    /// The measures computed besides NSO and the frustum overlap
    /// ([`crate::Measure::extras`]: in their order, without repeats).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub measures: Vec<crate::Measure>,
}

/// Points measured per frame by default (the paper's 5,000).
pub const DEFAULT_POINTS: usize = 5000;
/// Depth in metres at which frustums are truncated for the frustum-overlap baseline.
pub const DEFAULT_FRUSTUM_FAR: f64 = 4.0;

impl Default for OverlapConfig {
    fn default() -> Self {
        Self {
            nso: NsoParams::default(),
            sampling: PointSampling::Random { count: DEFAULT_POINTS, seed: 0 },
            target_sampling: PointSampling::All,
            normals: NormalSupport::default(),
            frustum_far: DEFAULT_FRUSTUM_FAR,
            selection: PairSelection::All,
            measures: Vec::new(),
        }
    }
}

/// How many of a frame's valid pixels take part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointCount {
    /// Every one (exact).
    All,
    /// This many, drawn with the job's seed.
    Sample(usize),
}

impl PointCount {
    /// The sampling of this many points with `seed`.
    pub fn sampling(self, seed: u64) -> PointSampling {
        match self {
            Self::All => PointSampling::All,
            Self::Sample(count) => PointSampling::Random { count, seed },
        }
    }
}

/// What a user chooses of a ground-truth job, in the front ends' terms: lengths in metres
/// where the scene's scale is known, `None` for the default. [`OverlapConfig::for_units`]
/// turns it into the job's settings, so the CLI and the Python package share every default.
#[derive(Debug, Clone, PartialEq)]
pub struct OverlapChoices {
    pub radius: Option<Radius>,
    /// Metres per scene unit, when the user knows it (SfM scenes): metric lengths given, and
    /// the defaults, are then in metres.
    pub metric_scale: Option<f64>,
    pub normal_support: Option<NormalSupport>,
    pub weighting: NormalWeighting,
    /// Measured points per frame [default: [`DEFAULT_POINTS`]].
    pub points: PointCount,
    /// Searched points per frame [default: all, exact].
    pub target_points: PointCount,
    /// [default: [`DEFAULT_FRUSTUM_FAR`] m].
    pub frustum_far: Option<f64>,
    pub seed: u64,
    pub selection: PairSelection,
    /// Measures to compute besides NSO and the frustum overlap (any order; repeats and the
    /// always computed ones are dropped).
    pub measures: Vec<crate::Measure>,
}

impl Default for OverlapChoices {
    fn default() -> Self {
        Self {
            radius: None,
            metric_scale: None,
            normal_support: None,
            weighting: NormalWeighting::Cos01,
            points: PointCount::Sample(DEFAULT_POINTS),
            target_points: PointCount::All,
            frustum_far: None,
            seed: 0,
            selection: PairSelection::All,
            measures: Vec::new(),
        }
    }
}

impl OverlapConfig {
    /// The job's settings for a scene in `units`, and why the radius is what it is (for the
    /// front ends to print): the radius defaults to [`Radius::METRIC_DEFAULT`] on metric
    /// scenes and to [`Radius::RELATIVE_DEFAULT`] of the depth on scenes without units, and
    /// with a `metric_scale` every metric length is converted from metres; the normals'
    /// support defaults to three radii of the same kind.
    pub fn for_units(units: Units, choices: &OverlapChoices) -> (Self, String) {
        let scale = choices.metric_scale;
        // Lengths the user gives in metres, in scene units.
        let scene_length = |metres: f64| scale.map_or(metres, |f| metres / f);
        let (radius, why) = match (choices.radius, units, scale) {
            (Some(Radius::Metric(r)), _, Some(f)) => {
                (Radius::Metric(scene_length(f64::from(r)) as f32), format!("{r} m at {f} m per unit"))
            }
            (Some(r), _, _) => (r, "as given".to_owned()),
            (None, _, Some(f)) => (
                Radius::Metric(scene_length(f64::from(Radius::METRIC_DEFAULT)) as f32),
                format!("{} m at --metric-scale {f} m per unit", Radius::METRIC_DEFAULT),
            ),
            (None, Units::Metric, None) => {
                (Radius::Metric(Radius::METRIC_DEFAULT), "the default for metric scenes".to_owned())
            }
            (None, Units::Arbitrary, None) => (
                Radius::Relative(Radius::RELATIVE_DEFAULT),
                format!(
                    "the default for reconstructions without known units, {} m at {} m depth; \
                     --metric-scale to use metres",
                    Radius::METRIC_DEFAULT,
                    Radius::REFERENCE_DEPTH
                ),
            ),
        };
        let normals = match choices.normal_support {
            Some(NormalSupport::Radius(Radius::Metric(r))) => {
                NormalSupport::Radius(Radius::Metric(scene_length(f64::from(r)) as f32))
            }
            Some(given) => given,
            None => NormalSupport::for_radius(radius),
        };
        let config = Self {
            nso: NsoParams { radius, weighting: choices.weighting },
            normals,
            sampling: choices.points.sampling(choices.seed),
            target_sampling: choices.target_points.sampling(choices.seed),
            frustum_far: scene_length(choices.frustum_far.unwrap_or(DEFAULT_FRUSTUM_FAR)),
            selection: choices.selection,
            measures: crate::Measure::extras(&choices.measures),
        };
        (config, format!("radius {radius} ({why}), normals fitted within {normals}"))
    }

    /// The support of the normals, when the weighting needs them.
    pub fn normal_support(&self) -> Option<NormalSupport> {
        self.nso.weighting.needs_normals().then_some(self.normals)
    }

    /// Side of the pruning grid: a few radii (at `typical_depth` for a relative radius), so
    /// that a frame's footprint holds a few hundred cells and a pair's test takes
    /// microseconds.
    pub fn footprint_cell(&self, typical_depth: f32) -> f32 {
        4.0 * self.nso.radius.at_depth(typical_depth)
    }
}

/// One frame ready for both roles, for small jobs that hold all frames at once (the
/// geometric relative scale of a few hundred pairs): its source points, searched surface and
/// frustum.
#[derive(Debug)]
pub struct FrameSurface {
    pub source: SurfaceCloud,
    pub target: IndexedSurface,
    pub frustum: Frustum,
}

impl FrameSurface {
    /// Loads the frame's depth and builds its clouds (seeded per frame name), index and
    /// frustum.
    pub fn build(frame: &Frame, config: &OverlapConfig) -> Result<Self> {
        Self::from_depth(&frame.name, &frame.camera, frame.depth.path(), &frame.load_depth()?, config)
    }

    /// The same for a frame given by its parts and a depth map in memory (the Python API's
    /// arrays); `path` only names it in errors. `name` seeds the point samples.
    pub fn from_depth(
        name: &str,
        camera: &geometry::Camera,
        path: &Path,
        depth: &geometry::DepthMap,
        config: &OverlapConfig,
    ) -> Result<Self> {
        depth.check_size(camera.width, camera.height).map_err(|e| ScenesError::geometry(path, e))?;
        let frustum =
            Frustum::new(*camera, 0.0, config.frustum_far).map_err(|e| ScenesError::geometry(path, e))?;
        let parts = (name, camera, path);
        Ok(Self {
            source: frames::source_cloud(parts, depth, config)?,
            target: frames::target_from_depth(parts, depth, config)?,
            frustum,
        })
    }

    /// The geometric relative scale of this frame to `y` ([`geometry::surface_scale`]): the
    /// median magnification from this frame's image to y's over this frame's source points
    /// that have a neighbour among y's target points within `radius` (usually the NSO
    /// radius) and lie inside y's image; > 1 when the shared surface appears larger in y.
    pub fn surface_scale(&self, y: &FrameSurface, radius: geometry::Radius) -> Option<SurfaceScale> {
        surface_scale(&self.source, &self.frustum.camera, y.target.index(), &y.frustum.camera, radius)
    }
}

/// Builds all surfaces in parallel; `tick` is called once per finished frame.
pub fn build_surfaces(
    frames: &[&Frame],
    config: &OverlapConfig,
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<FrameSurface>> {
    use rayon::prelude::*;
    frames
        .par_iter()
        .map(|f| {
            let s = FrameSurface::build(f, config);
            tick();
            s
        })
        .collect()
}

/// The distinct frames of `pairs`, ascending: those [`pair_scales`] builds (one `tick` each).
pub fn frames_of(pairs: &[(usize, usize)]) -> Vec<usize> {
    let mut used: Vec<usize> = pairs.iter().flat_map(|&(x, y)| [x, y]).collect();
    used.sort_unstable();
    used.dedup();
    used
}

/// The geometric relative scale ([`FrameSurface::surface_scale`], with `config`'s radius) of
/// each pair `(x, y)` of indices into `frames`, `None` where x shares no point with y. Only
/// the frames some pair uses are built, all at once and in parallel (a sampled
/// `config.target_sampling` keeps them small); `tick` is called once per frame built.
///
/// # Panics
/// If an index is not below `frames.len()`.
pub fn pair_scales(
    frames: &[&Frame],
    pairs: &[(usize, usize)],
    config: &OverlapConfig,
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<Option<SurfaceScale>>> {
    use rayon::prelude::*;
    let used = frames_of(pairs);
    let chosen: Vec<&Frame> = used.iter().map(|&i| frames[i]).collect();
    let surfaces = build_surfaces(&chosen, config, tick)?;
    #[allow(clippy::expect_used, reason = "`used` holds every index of the pairs")]
    let slot = |i: usize| used.binary_search(&i).expect("every index of a pair is used");
    Ok(pairs
        .par_iter()
        .map(|&(x, y)| surfaces[slot(x)].surface_scale(&surfaces[slot(y)], config.nso.radius))
        .collect())
}

/// The geometric relative scale ([`pair_scales`]) of the named frames `names[x]`, `names[y]`
/// of `scene` for each pair `(x, y)`, `None` where x shares no point with y. The surfaces are
/// sampled (`sampling` points searched per frame, as in the source): a median magnification
/// needs no exact hit share, and 5,000 points keep the surfaces of a whole split in memory at
/// once where full-resolution targets would take ~10 MB each.
///
/// # Panics
/// If an index is not below `names.len()`.
pub fn scene_pair_scales(
    scene: &crate::Scene,
    names: &[String],
    pairs: &[(usize, usize)],
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<Option<f64>>> {
    let by_name: std::collections::HashMap<&str, &Frame> =
        scene.frames.iter().map(|f| (f.name.as_str(), f)).collect();
    let frames = names
        .iter()
        .map(|n| {
            by_name
                .get(n.as_str())
                .copied()
                .ok_or_else(|| ScenesError::invalid(&scene.root, format!("frame `{n}` is not in the scene")))
        })
        .collect::<Result<Vec<_>>>()?;
    let defaults = OverlapConfig::default();
    let config = OverlapConfig { target_sampling: defaults.sampling, ..defaults };
    Ok(pair_scales(&frames, pairs, &config, tick)?.into_iter().map(|s| s.map(|s| s.scale)).collect())
}

/// One pair's record from two surfaces.
pub fn compute_pair(
    names: (&str, &str),
    a: &FrameSurface,
    b: &FrameSurface,
    params: &NsoParams,
) -> geometry::Result<PairRecord> {
    let (forward, backward) =
        (b.target.overlap_of(&a.source, params)?, a.target.overlap_of(&b.source, params)?);
    Ok(PairRecord {
        name_a: names.0.to_owned(),
        name_b: names.1.to_owned(),
        nso_ab: forward.nso(),
        nso_ba: backward.nso(),
        hits_ab: forward.hits,
        hits_ba: backward.hits,
        points_a: forward.points,
        points_b: backward.points,
        frustum_ab: frustum_overlap(&a.frustum, &b.frustum),
        frustum_ba: frustum_overlap(&b.frustum, &a.frustum),
        measures: Default::default(),
    })
}
