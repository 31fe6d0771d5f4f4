//! The job itself: survey, pair selection, pruning, and the walk over target columns.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};

use geometry::{
    frustum_overlap, sfm_covisibility, IndexedSurface, PointSampling, ReprojectionSource, SfmCovisibility,
    SfmImage, SfmOptions, SurfaceCloud,
};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::crops::CropGrids;
use super::frames::{self, fnv1a, FrameSurvey, FNV_OFFSET};
use super::plan::{assign_shards, current_rss, human_bytes, MemoryBudget, Shard};
use super::{OverlapConfig, PairSelection};
use crate::error::{Result, ScenesError};
use crate::frame::Frame;
use crate::pairs::{OverlapMatrix, PairRecord};
use crate::{Measure, MeasureValues, SceneTracks};

/// How to run a job; none of it changes a number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JobOptions {
    pub memory: MemoryBudget,
    /// Skip the pairs that footprints prove disjoint (exactly 0 either way).
    pub prune: bool,
}

impl Default for JobOptions {
    fn default() -> Self {
        Self { memory: MemoryBudget::for_this_machine(), prune: true }
    }
}

/// What identifies a job's numbers: settings, frames and a fingerprint of every frame's
/// inputs (depth values, intrinsics, size, pose), and the pairs. Resume logs and shards of
/// another key are refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobKey {
    pub config: OverlapConfig,
    pub frames: Vec<String>,
    pub fingerprints: Vec<String>,
    pub pairs: usize,
    pub pairs_hash: String,
}

/// One directed overlap x→y.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Directed {
    /// Σ weights of x's points with a neighbour in y.
    pub weighted: f64,
    pub hits: u32,
    /// x's measured points.
    pub points: u32,
    pub frustum: f64,
    /// Proven 0 by the footprints, without a search.
    pub pruned: bool,
    /// The measures the job computes on request.
    #[serde(default, skip_serializing_if = "MeasureValues::is_empty")]
    pub measures: MeasureValues,
}

impl Directed {
    /// NSO(x→y), as [`geometry::DirectedOverlap::nso`] defines it.
    pub fn nso(&self) -> f64 {
        geometry::DirectedOverlap { weighted: self.weighted, hits: self.hits, points: self.points }.nso()
    }
}

/// Directed overlaps by (source, target) frame index.
pub type DirectedResults = HashMap<(u32, u32), Directed>;

/// Results into one target.
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnOf<T> {
    pub target: u32,
    /// (source, value), by source.
    pub results: Vec<(u32, T)>,
}

/// The directed results into one target, as a job finishes them.
pub type Column = ColumnOf<Directed>;

/// Where [`OverlapJob::run`] puts each wave of finished columns before it starts the next:
/// the resume log ([`super::ResultLog`]), so that a killed run resumes, or [`InMemory`].
pub trait ResultSink {
    fn append(&mut self, columns: &[Column]) -> Result<()>;
}

/// Keeps nothing beyond what [`OverlapJob::run`] returns: for jobs that need not resume
/// (the Python package, tests).
#[derive(Debug, Default, Clone, Copy)]
pub struct InMemory;

impl ResultSink for InMemory {
    fn append(&mut self, _: &[Column]) -> Result<()> {
        Ok(())
    }
}

/// What a job (or a merge of its shards) computed: every directed overlap of its pairs.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruth {
    pub names: Vec<String>,
    /// Unordered pairs (i < j), in output order.
    pub pairs: Vec<(u32, u32)>,
    pub results: DirectedResults,
}

impl GroundTruth {
    fn directed(&self, i: u32, j: u32) -> Result<&Directed> {
        self.results.get(&(i, j)).ok_or_else(|| {
            ScenesError::invalid(
                "<ground truth>",
                format!("{} → {} was not computed", self.names[i as usize], self.names[j as usize]),
            )
        })
    }

    /// Checks that both directions of every pair were computed.
    pub fn check(&self) -> Result<()> {
        match self.pairs.iter().flat_map(|&(i, j)| [(i, j), (j, i)]).find(|p| !self.results.contains_key(p)) {
            Some((i, j)) => self.directed(i, j).map(|_| ()),
            None => Ok(()),
        }
    }

    /// Both directions of every pair, in order ([`GroundTruth::check`] them first: a pair
    /// missing a direction is left out).
    pub fn both_ways(&self) -> impl Iterator<Item = ((u32, u32), &Directed, &Directed)> + '_ {
        self.pairs
            .iter()
            .filter_map(|&(i, j)| Some(((i, j), self.results.get(&(i, j))?, self.results.get(&(j, i))?)))
    }

    /// Every pair's CSV row, in order, made as they are read (for streaming outputs).
    pub fn records(&self) -> Result<impl Iterator<Item = PairRecord> + '_> {
        self.check()?;
        Ok(self.both_ways().map(|((i, j), ab, ba)| PairRecord {
            name_a: self.names[i as usize].clone(),
            name_b: self.names[j as usize].clone(),
            nso_ab: ab.nso(),
            nso_ba: ba.nso(),
            hits_ab: ab.hits,
            hits_ba: ba.hits,
            points_a: ab.points,
            points_b: ba.points,
            frustum_ab: ab.frustum,
            frustum_ba: ba.frustum,
            measures: (ab.measures, ba.measures),
        }))
    }

    /// The dense matrix: NSO(i→j), NaN where not computed, 1 on the diagonal.
    pub fn matrix(&self) -> OverlapMatrix {
        self.matrix_of(Measure::Nso)
    }

    /// The dense matrix of `measure`: its value i→j, NaN where not computed, 1 on the
    /// diagonal ([`Measure::diagonal`]).
    pub fn matrix_of(&self, measure: Measure) -> OverlapMatrix {
        let mut matrix = OverlapMatrix::new(self.names.clone());
        for (&(i, j), d) in &self.results {
            let value = match measure {
                Measure::Nso => Some(d.nso()),
                Measure::Frustum => Some(d.frustum),
                _ => d.measures.get(measure),
            };
            matrix.set(i as usize, j as usize, value.map_or(f32::NAN, |v| v as f32));
        }
        for i in 0..self.names.len() {
            matrix.set(i, i, measure.diagonal());
        }
        matrix
    }
}

/// What a run did, beyond its numbers.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JobStats {
    /// Directed pairs of this run's shard.
    pub directed_pairs: u64,
    /// Found in the resume log.
    pub resumed_pairs: u64,
    /// Proven 0 by the footprints (of those computed now).
    pub pruned_pairs: u64,
    /// Searched (of those computed now).
    pub searched_pairs: u64,
    /// Targets built (each frame at most once per row block and walk).
    pub target_builds: u64,
    /// Source clouds built beyond the survey (row blocks, when sources are not resident).
    pub source_builds: u64,
    pub row_blocks: usize,
    /// Targets held at once.
    pub concurrent_targets: usize,
}

/// A surveyed job, ready to run (whole or by shard).
#[derive(Debug)]
pub struct OverlapJob<'a> {
    frames: Vec<&'a Frame>,
    config: OverlapConfig,
    options: JobOptions,
    surveys: Vec<FrameSurvey>,
    pairs: Vec<(u32, u32)>,
    /// The directed pairs into each target: `columns[y]` lists the x of every x→y.
    columns: Vec<Vec<u32>>,
    /// Each column's expected cost, which shards are balanced by.
    column_costs: Vec<u64>,
    key: JobKey,
    /// The SfM covisibility of the frames, with `--measure sfm` or `sfm-scale`.
    sfm: Option<SfmCovisibility>,
    /// How the reprojection measures sample their sources ([`frames::reprojection_samplings`]),
    /// in the order of each source's samples.
    samplings: Vec<frames::Sampling>,
}

/// The pairs a selection defines without looking at the frames (`None` for sampled pairs).
pub(crate) fn fixed_pairs(n: usize, selection: &PairSelection) -> Result<Option<Vec<(u32, u32)>>> {
    let n32 = n as u32;
    Ok(match *selection {
        PairSelection::All => Some((0..n32).flat_map(|i| (i + 1..n32).map(move |j| (i, j))).collect()),
        PairSelection::Between { first } => {
            if first == 0 || first >= n {
                return Err(ScenesError::invalid(
                    "<pair selection>",
                    format!(
                        "pairs between the first {first} frames and the rest need both groups ({n} frames)"
                    ),
                ));
            }
            let first = first as u32;
            Some((0..first).flat_map(|i| (first..n32).map(move |j| (i, j))).collect())
        }
        PairSelection::Sampled { .. } => None,
    })
}

/// How many pairs [`fixed_pairs`] lists, without listing them; `None` for sampled pairs and
/// for a `Between` selection that [`fixed_pairs`] refuses.
pub(crate) fn fixed_pair_count(n: usize, selection: &PairSelection) -> Option<u128> {
    let n = n as u128;
    match *selection {
        PairSelection::All => Some(n * n.saturating_sub(1) / 2),
        PairSelection::Between { first } if first > 0 && (first as u128) < n => {
            Some(first as u128 * (n - first as u128))
        }
        PairSelection::Between { .. } | PairSelection::Sampled { .. } => None,
    }
}

pub(crate) fn pairs_hash(pairs: &[(u32, u32)]) -> String {
    let h = pairs.iter().fold(FNV_OFFSET, |h, (i, j)| fnv1a(fnv1a(h, &i.to_le_bytes()), &j.to_le_bytes()));
    format!("{h:016x}")
}

/// What remains of one target column: its pairs, how many were resumed, the proven zeros,
/// and the sources to search.
struct ColumnPlan {
    directed: u64,
    resumed: u64,
    /// Pairs the footprints prove 0.
    proven: u64,
    /// The proven zeros, finished (when no measure needs their target walked).
    pruned: Option<Column>,
    search: Option<(u32, Vec<u32>)>,
}

/// The median valid depth of the first frame with one: the scene's scale, for a relative
/// radius's pruning grid (any value keeps pruning exact; a typical one makes it effective).
fn typical_depth(frames: &[&Frame]) -> Result<f32> {
    for frame in frames {
        let depth = frame.load_depth()?;
        let mut valid: Vec<f32> =
            depth.values().iter().copied().filter(|d| d.is_finite() && *d > 0.0).collect();
        if !valid.is_empty() {
            let mid = valid.len() / 2;
            return Ok(*valid.select_nth_unstable_by(mid, f32::total_cmp).1);
        }
    }
    Ok(geometry::Radius::REFERENCE_DEPTH)
}

/// The observations of each frame for the SfM covisibility; a frame the model lacks takes no
/// part (its values are undefined).
pub(crate) fn sfm_images(frames: &[&Frame], tracks: &SceneTracks) -> Vec<SfmImage> {
    frames
        .iter()
        .map(|f| {
            tracks.of(&f.name).cloned().unwrap_or(SfmImage {
                points: vec![],
                depths: vec![],
                focal: 1.0,
                valid: false,
            })
        })
        .collect()
}

/// `hash` continued over an image's observations.
fn tracks_hash(hash: u64, image: &SfmImage) -> u64 {
    let h =
        image.points.iter().fold(fnv1a(hash, &[u8::from(image.valid)]), |h, p| fnv1a(h, &p.to_le_bytes()));
    image.depths.iter().fold(h, |h, d| fnv1a(h, &d.to_bits().to_le_bytes()))
}

/// A built target of a walk: its searched surface, and its depth map for the measures on
/// request.
struct Target {
    surface: IndexedSurface,
    depth: Option<frames::TargetDepth>,
}

/// Upper edges of the coarse-overlap strata used by [`PairSelection::Sampled`].
const STRATA: [f64; 6] = [0.02, 0.2, 0.4, 0.6, 0.8, f64::INFINITY];

impl<'a> OverlapJob<'a> {
    /// Surveys every frame (in parallel; `tick` once per frame) and selects the pairs.
    pub fn prepare(
        frames: Vec<&'a Frame>,
        config: OverlapConfig,
        options: JobOptions,
        tick: &(dyn Fn() + Sync),
    ) -> Result<Self> {
        Self::prepare_with_tracks(frames, None, config, options, tick)
    }

    /// [`OverlapJob::prepare`], with the sparse model's observations that `--measure sfm` and
    /// `sfm-scale` need (a scene's [`crate::Scene::tracks`]). A frame the model lacks has no
    /// SfM values.
    pub fn prepare_with_tracks(
        frames: Vec<&'a Frame>,
        tracks: Option<&SceneTracks>,
        config: OverlapConfig,
        options: JobOptions,
        tick: &(dyn Fn() + Sync),
    ) -> Result<Self> {
        config.nso.validate().map_err(|e| ScenesError::invalid("<overlap settings>", e.to_string()))?;
        if !(config.frustum_far.is_finite() && config.frustum_far > 0.0) {
            return Err(ScenesError::invalid(
                "<overlap settings>",
                format!("the frustum truncation depth must be positive, got {}", config.frustum_far),
            ));
        }
        if frames.len() < 2 {
            return Err(ScenesError::invalid(
                "<overlap job>",
                format!("need at least 2 frames, got {}", frames.len()),
            ));
        }
        let n = frames.len() as u64;
        let largest =
            frames.iter().map(|f| f.camera.width as u64 * f.camera.height as u64).max().unwrap_or(0);
        let per_source = match config.sampling {
            PointSampling::All => largest,
            PointSampling::Random { count, .. } => (count as u64).min(largest),
        };
        // Sources stay resident when they take at most a quarter of the budget's room.
        let room = options.memory.0.saturating_sub(current_rss().unwrap_or(0));
        let source_bytes = frames::source_bytes(per_source) + frames::reprojection_bytes(largest, &config);
        let keep_sources = n * source_bytes <= room / 4;
        let coarse = matches!(config.selection, PairSelection::Sampled { .. });
        let sfm = match (config.measures.iter().find(|m| m.needs_tracks()), tracks) {
            (None, _) => None,
            (Some(measure), None) => {
                let why = format!(
                    "--measure {measure} needs a sparse model's tracks (a COLMAP or MegaDepth scene); \
                     this scene has none"
                );
                return Err(ScenesError::invalid("<overlap job>", why));
            }
            (Some(_), Some(tracks)) => Some(sfm_images(&frames, tracks)),
        };
        let cell = config.footprint_cell(typical_depth(&frames)?);
        let mut surveys: Vec<FrameSurvey> = frames
            .par_iter()
            .map(|f| {
                let s = frames::survey(f, &config, cell, keep_sources, coarse);
                tick();
                s
            })
            .collect::<Result<_>>()?;
        let sfm = match sfm {
            None => None,
            Some(images) => {
                // The tracks decide the SfM values: part of each frame's fingerprint.
                for (survey, image) in surveys.iter_mut().zip(&images) {
                    survey.fingerprint = tracks_hash(survey.fingerprint, image);
                }
                Some(
                    sfm_covisibility(&images, &SfmOptions::default())
                        .map_err(|e| ScenesError::invalid("<sfm covisibility>", e.to_string()))?,
                )
            }
        };
        let samplings = frames::reprojection_samplings(&config);
        let mut job = Self {
            frames,
            config,
            options,
            surveys,
            sfm,
            samplings,
            pairs: Vec::new(),
            columns: Vec::new(),
            column_costs: Vec::new(),
            key: JobKey {
                config: OverlapConfig::default(),
                frames: vec![],
                fingerprints: vec![],
                pairs: 0,
                pairs_hash: String::new(),
            },
        };
        job.pairs = match fixed_pairs(job.frames.len(), &job.config.selection)? {
            Some(pairs) => pairs,
            None => job.sample_pairs()?,
        };
        job.columns = job.build_columns();
        job.column_costs = job.column_costs();
        job.key = JobKey {
            config: job.config.clone(),
            frames: job.names(),
            fingerprints: job.surveys.iter().map(|s| format!("{:016x}", s.fingerprint)).collect(),
            pairs: job.pairs.len(),
            pairs_hash: pairs_hash(&job.pairs),
        };
        Ok(job)
    }

    pub fn key(&self) -> &JobKey {
        &self.key
    }

    pub fn config(&self) -> &OverlapConfig {
        &self.config
    }

    pub fn names(&self) -> Vec<String> {
        self.frames.iter().map(|f| f.name.clone()).collect()
    }

    /// The unordered pairs (i < j), in output order.
    pub fn pairs(&self) -> &[(u32, u32)] {
        &self.pairs
    }

    pub fn surveys(&self) -> &[FrameSurvey] {
        &self.surveys
    }

    /// Frames without a single valid depth pixel (all their overlaps are 0).
    pub fn empty_frames(&self) -> Vec<&str> {
        self.surveys
            .iter()
            .zip(&self.frames)
            .filter(|(s, _)| s.valid_pixels == 0)
            .map(|(_, f)| f.name.as_str())
            .collect()
    }

    /// Whether the footprints leave x→y possible.
    fn may_reach(&self, x: u32, y: u32) -> bool {
        let (sx, sy) = (&self.surveys[x as usize], &self.surveys[y as usize]);
        sx.source_footprint.may_reach(&sy.target_footprint, sx.max_radius)
    }

    /// The directed pairs into each target: `columns[y]` lists the x of every x→y.
    fn build_columns(&self) -> Vec<Vec<u32>> {
        let mut columns = vec![Vec::new(); self.frames.len()];
        for &(i, j) in &self.pairs {
            columns[j as usize].push(i);
            columns[i as usize].push(j);
        }
        columns.iter_mut().for_each(|c| c.sort_unstable());
        columns
    }

    /// Each column's expected cost: a search per source point of every pair the footprints
    /// leave, a build per pixel of a target that has one.
    fn column_costs(&self) -> Vec<u64> {
        self.columns
            .par_iter()
            .enumerate()
            .map(|(y, xs)| {
                let searched: u64 = xs
                    .iter()
                    .filter(|&&x| self.may_reach(x, y as u32))
                    .map(|&x| self.surveys[x as usize].source_points as u64)
                    .sum();
                // The measures on request move every sampled pixel of each source.
                let moved: u64 = if self.config.measures.iter().all(|m| m.reprojection().is_none()) {
                    0
                } else {
                    xs.iter().map(|&x| self.surveys[x as usize].valid_pixels as u64).sum()
                };
                if searched == 0 && moved == 0 {
                    xs.len() as u64
                } else {
                    searched + moved + self.surveys[y].valid_pixels as u64
                }
            })
            .collect()
    }

    /// Directed pairs in `shard`.
    pub fn shard_pairs(&self, shard: Shard) -> u64 {
        let shard_of = assign_shards(&self.column_costs, shard.count);
        self.columns
            .iter()
            .zip(&shard_of)
            .filter(|(_, &s)| s == shard.index)
            .map(|(c, _)| c.len() as u64)
            .sum()
    }

    /// How many targets fit in memory at once, and how many source frames per row block
    /// (`None`: all sources are resident).
    /// `column_queries`: the most source points searched in one target.
    fn plan_memory(&self, directed: u64, column_queries: u64) -> Result<(usize, Option<usize>)> {
        let budget = self.options.memory.0;
        let used = current_rss().unwrap_or(0) + directed * 64;
        let largest = self.surveys.iter().map(|s| s.image_pixels as u64).max().unwrap_or(0);
        // A searched surface while it is built, and the buffers of one batch of its queries.
        let batch = column_queries.min(geometry::BATCH_QUERIES as u64) * geometry::QUERY_BYTES;
        let target = frames::target_peak_bytes(largest) + batch;
        let resident = self.surveys.iter().all(|s| s.source.is_some());
        let room = budget.saturating_sub(used);
        let (for_targets, block) = if resident {
            (room, None)
        } else {
            let per_source =
                frames::source_bytes(largest) + frames::reprojection_bytes(largest, &self.config);
            let block = ((room / 2) / per_source.max(1)) as usize;
            (room / 2, Some(block.max(1)))
        };
        let fits = (for_targets / target.max(1)) as usize;
        if fits == 0 || block == Some(0) {
            return Err(ScenesError::invalid(
                "<overlap job>",
                format!(
                    "the memory budget {} is too small: the job holds {} already and one frame's searched \
                     surface needs up to {}; raise --memory",
                    self.options.memory,
                    human_bytes(used),
                    human_bytes(target + if resident { 0 } else { frames::source_bytes(largest) })
                ),
            ));
        }
        Ok((fits.min(2 * rayon::current_num_threads()), block))
    }

    /// Computes `shard` (or the whole job with [`Shard::WHOLE`]): every directed pair not in
    /// `done`, handed to `sink` wave by wave; `tick(n)` reports n more directed pairs.
    /// Returns all of the shard's results, `done` included.
    pub fn run(
        &self,
        shard: Shard,
        sink: &mut dyn ResultSink,
        mut done: DirectedResults,
        tick: &(dyn Fn(u64) + Sync),
    ) -> Result<(DirectedResults, JobStats)> {
        let shard_of = assign_shards(&self.column_costs, shard.count);
        let mut stats = JobStats::default();
        // The reprojection measures need the target's depth map for every pair: the proven
        // zeros then walk their targets too, without a search.
        let measured = self.config.measures.iter().any(|m| m.reprojection().is_some());
        // This shard's remaining work, split into proven zeros (with their frustum overlaps,
        // computed here) and searches; columns in parallel.
        let split: Vec<ColumnPlan> = self
            .columns
            .par_iter()
            .enumerate()
            .filter(|(y, _)| shard_of[*y] == shard.index)
            .map(|(y, xs)| {
                let y = y as u32;
                let open: Vec<u32> = xs.iter().copied().filter(|&x| !done.contains_key(&(x, y))).collect();
                let resumed = (xs.len() - open.len()) as u64;
                let (mut search, zero): (Vec<u32>, Vec<u32>) =
                    open.into_iter().partition(|&x| self.searched(x, y));
                let proven = zero.len() as u64;
                let pruned = if measured {
                    search.extend(&zero);
                    search.sort_unstable();
                    None
                } else {
                    (!zero.is_empty()).then(|| Column {
                        target: y,
                        results: zero.into_iter().map(|x| (x, self.zero(x, y))).collect(),
                    })
                };
                ColumnPlan {
                    directed: xs.len() as u64,
                    resumed,
                    proven,
                    pruned,
                    search: (!search.is_empty()).then_some((y, search)),
                }
            })
            .collect();
        let mut pruned: Vec<Column> = Vec::new();
        let mut todo: Vec<(u32, Vec<u32>)> = Vec::new();
        for plan in split {
            stats.directed_pairs += plan.directed;
            stats.resumed_pairs += plan.resumed;
            stats.pruned_pairs += plan.proven;
            pruned.extend(plan.pruned);
            todo.extend(plan.search);
        }
        tick(stats.resumed_pairs);
        sink.append(&pruned)?;
        tick(pruned.iter().map(|c| c.results.len() as u64).sum());
        for column in pruned {
            done.extend(column.results.into_iter().map(|(x, d)| ((x, column.target), d)));
        }
        let column_queries = todo
            .iter()
            .map(|(y, xs)| {
                xs.iter()
                    .filter(|&&x| self.searched(x, *y))
                    .map(|&x| self.surveys[x as usize].source_points as u64)
                    .sum::<u64>()
            })
            .max()
            .unwrap_or(0);
        let (wave, block) = self.plan_memory(stats.directed_pairs, column_queries)?;
        stats.concurrent_targets = wave;
        let n = self.frames.len();
        let blocks: Vec<std::ops::Range<usize>> = match block {
            None => std::iter::once(0..n).collect(),
            Some(b) => (0..n).step_by(b).map(|s| s..(s + b).min(n)).collect(),
        };
        stats.row_blocks = blocks.len();
        let builds = AtomicU64::new(0);
        for rows in blocks {
            let block_todo: Vec<(u32, Vec<u32>)> = todo
                .iter()
                .map(|(y, xs)| {
                    (*y, xs.iter().copied().filter(|x| rows.contains(&(*x as usize))).collect::<Vec<_>>())
                })
                .filter(|(_, xs)| !xs.is_empty())
                .collect();
            if block_todo.is_empty() {
                continue;
            }
            // Resident sources, or this block's, built now.
            let built: Vec<Option<(SurfaceCloud, Vec<ReprojectionSource>)>> = if block.is_some() {
                let needed: std::collections::HashSet<u32> =
                    block_todo.iter().flat_map(|(_, xs)| xs.iter().copied()).collect();
                stats.source_builds += needed.len() as u64;
                (0..n)
                    .into_par_iter()
                    .map(|x| {
                        if !needed.contains(&(x as u32)) {
                            return Ok(None);
                        }
                        let frame = self.frames[x];
                        let depth = frame.load_depth()?;
                        let cloud = frames::source_cloud(frames::parts(frame), &depth, &self.config)?;
                        Ok(Some((cloud, frames::reprojection_sources(frame, &depth, &self.config)?)))
                    })
                    .collect::<Result<_>>()?
            } else {
                Vec::new()
            };
            #[allow(clippy::expect_used, reason = "a block builds the sources it lacks first")]
            let source = |x: u32| -> (&SurfaceCloud, &[ReprojectionSource]) {
                let survey = &self.surveys[x as usize];
                match (survey.source.as_ref(), survey.reprojection.as_deref()) {
                    (Some(s), Some(r)) => (s, r),
                    _ => {
                        let (s, r) = built[x as usize].as_ref().expect("the block's sources were built");
                        (s, r)
                    }
                }
            };
            self.walk(
                &block_todo,
                wave,
                &builds,
                measured,
                |y, xs, target| {
                    let searched: Vec<u32> = xs.iter().copied().filter(|&x| self.searched(x, y)).collect();
                    let sources: Vec<&SurfaceCloud> = searched.iter().map(|&x| source(x).0).collect();
                    let path = self.frames[y as usize].depth.path();
                    let mut found = target
                        .surface
                        .overlaps_of(&sources, &self.config.nso)
                        .map_err(|e| ScenesError::geometry(path, e))?
                        .into_iter();
                    let results = xs
                        .iter()
                        .map(|&x| {
                            let mut directed = match searched.binary_search(&x) {
                                #[allow(
                                    clippy::expect_used,
                                    reason = "one overlap per searched source, in order"
                                )]
                                Ok(_) => {
                                    let d = found.next().expect("an overlap per searched source");
                                    Directed {
                                        weighted: d.weighted,
                                        hits: d.hits,
                                        points: d.points,
                                        frustum: self.frustum(x, y),
                                        pruned: false,
                                        measures: self.sfm_values(x, y),
                                    }
                                }
                                Err(_) => self.zero(x, y),
                            };
                            if let Some(depth) = &target.depth {
                                self.reprojections(&mut directed.measures, source(x).1, y, depth)?;
                            }
                            Ok(directed)
                        })
                        .collect::<Result<Vec<_>>>()?;
                    tick(xs.len() as u64);
                    Ok(results)
                },
                |columns| {
                    sink.append(&columns)?;
                    stats.searched_pairs +=
                        columns.iter().flat_map(|c| &c.results).filter(|(_, d)| !d.pruned).count() as u64;
                    for column in columns {
                        done.extend(column.results.into_iter().map(|(x, d)| ((x, column.target), d)));
                    }
                    Ok(())
                },
            )?;
        }
        stats.target_builds = builds.into_inner();
        Ok((done, stats))
    }

    /// The crop grids of a finished job ([`CropGrids`]): every directed pair of `results`
    /// with a hit searched again, accounted per cell of `grid` (`tick(n)`: n more directed
    /// pairs). The sources must be resident (the default sampled source); each pair's
    /// overlap must come out as `results` holds it.
    pub fn crop_grids(
        &self,
        grid: geometry::CellGrid,
        results: &DirectedResults,
        tick: &(dyn Fn(u64) + Sync),
    ) -> Result<CropGrids> {
        let sources: Vec<&SurfaceCloud> =
            self.surveys.iter().map(|s| s.source.as_ref()).collect::<Option<_>>().ok_or_else(|| {
                ScenesError::invalid(
                    "<crop grids>",
                    "the measured points do not fit in memory at once (every pixel measured?): crop grids \
                     need them resident; raise --memory or measure a sample (--points)",
                )
            })?;
        let size = |x: u32| (self.frames[x as usize].camera.width, self.frames[x as usize].camera.height);
        let mut columns: Vec<Vec<u32>> = vec![Vec::new(); self.frames.len()];
        for (&(x, y), d) in results {
            if d.hits > 0 {
                columns[y as usize].push(x);
            }
        }
        let todo: Vec<(u32, Vec<u32>)> = columns
            .into_iter()
            .enumerate()
            .filter(|(_, xs)| !xs.is_empty())
            .map(|(y, mut xs)| {
                xs.sort_unstable();
                (y as u32, xs)
            })
            .collect();
        let directed: u64 = todo.iter().map(|(_, xs)| xs.len() as u64).sum();
        let column_queries = todo
            .iter()
            .map(|(_, xs)| xs.iter().map(|&x| self.surveys[x as usize].source_points as u64).sum::<u64>())
            .max()
            .unwrap_or(0);
        let (wave, _) = self.plan_memory(directed, column_queries)?;
        let mut overlaps = Vec::with_capacity(directed as usize);
        self.walk(
            &todo,
            wave,
            &AtomicU64::new(0),
            false,
            |y, xs, target| {
                let clouds: Vec<(&SurfaceCloud, (u32, u32))> =
                    xs.iter().map(|&x| (sources[x as usize], size(x))).collect();
                let found = target
                    .surface
                    .cell_overlaps_of(&clouds, &self.config.nso, grid)
                    .map_err(|e| ScenesError::geometry(self.frames[y as usize].depth.path(), e))?;
                tick(xs.len() as u64);
                Ok(found)
            },
            |wave_columns| {
                for column in wave_columns {
                    for (x, cell) in column.results {
                        let known = results.get(&(x, column.target)).map(|d| (d.hits, d.weighted));
                        if known != Some((cell.overlap.hits, cell.overlap.weighted)) {
                            return Err(ScenesError::invalid(
                                "<crop grids>",
                                format!(
                                    "{} → {} searched again gave {:?}, the job {known:?}: the inputs changed",
                                    self.frames[x as usize].name,
                                    self.frames[column.target as usize].name,
                                    (cell.overlap.hits, cell.overlap.weighted)
                                ),
                            ));
                        }
                        overlaps.push(((x, column.target), cell));
                    }
                }
                Ok(())
            },
        )?;
        let frames = sources
            .par_iter()
            .enumerate()
            .map(|(x, s)| {
                let frame = self.frames[x];
                let error = |e| ScenesError::geometry(frame.depth.path(), e);
                let (w, h) = size(x as u32);
                let points = grid.counts(s, w, h).map_err(error)?;
                let halo = grid
                    .halo_shares(&frame.load_depth()?, &frame.camera, s, self.config.nso.radius)
                    .map_err(error)?;
                Ok((points, halo))
            })
            .collect::<Result<_>>()?;
        CropGrids::new(grid, self.names(), frames, overlaps)
    }

    fn frustum(&self, x: u32, y: u32) -> f64 {
        frustum_overlap(&self.surveys[x as usize].frustum, &self.surveys[y as usize].frustum)
    }

    fn zero(&self, x: u32, y: u32) -> Directed {
        Directed {
            weighted: 0.0,
            hits: 0,
            points: self.surveys[x as usize].source_points,
            frustum: self.frustum(x, y),
            pruned: true,
            measures: self.sfm_values(x, y),
        }
    }

    /// The SfM values of x→y (overlap, scale ratio), those the job measures: from one
    /// [`sfm_covisibility`] of the tracks, computed once for the job. An undefined value
    /// (NaN: a frame the model lacks, 0/0, no shared point for the scale) is none.
    fn sfm_values(&self, x: u32, y: u32) -> MeasureValues {
        let mut values = MeasureValues::default();
        if let Some(sfm) = &self.sfm {
            let (x, y) = (x as usize, y as usize);
            for &measure in &self.config.measures {
                match measure {
                    Measure::Sfm => values.set(measure, sfm.overlap(x, y)),
                    Measure::SfmScale => values.set(measure, sfm.scale(x, y)),
                    Measure::SfmCount => {
                        if let Some(count) = sfm.count(x, y) {
                            values.set(measure, f64::from(count));
                        }
                    }
                    _ => {}
                }
            }
        }
        values
    }

    /// Whether x→y needs a search (the footprints do not prove it 0).
    fn searched(&self, x: u32, y: u32) -> bool {
        !self.options.prune || self.may_reach(x, y)
    }

    /// Records the reprojection measures of x→y in `values`, from x's depth samples and y's
    /// depth maps.
    fn reprojections(
        &self,
        values: &mut MeasureValues,
        source: &[ReprojectionSource],
        y: u32,
        depth: &frames::TargetDepth,
    ) -> Result<()> {
        let target = self.frames[y as usize];
        for &measure in &self.config.measures {
            let Some(options) = measure.reprojection() else { continue };
            let at = self.samplings.iter().position(|&s| s == (options.stride, measure.resize()));
            let (Some(samples), Some((depth, camera))) =
                (at.and_then(|i| source.get(i)), depth.at(target, measure.resize()))
            else {
                return Err(ScenesError::invalid("<overlap job>", format!("no depth samples for {measure}")));
            };
            let covisibility = samples
                .covisibility(depth, camera, &options)
                .map_err(|e| ScenesError::geometry(target.depth.path(), e))?;
            values.set(measure, covisibility.share());
        }
        Ok(())
    }

    /// Walks `columns` (a target and the sources searched in it) in waves of `wave` targets:
    /// builds the wave's targets in parallel (with their depth maps when `keep_depth`),
    /// visits each target with all its sources (`visit` returns one value per source, in
    /// order; targets in parallel), hands the wave's columns to `after_wave` (in column
    /// order), and drops the targets.
    fn walk<T: Send>(
        &self,
        columns: &[(u32, Vec<u32>)],
        wave: usize,
        builds: &AtomicU64,
        keep_depth: bool,
        visit: impl Fn(u32, &[u32], &Target) -> Result<Vec<T>> + Sync,
        mut after_wave: impl FnMut(Vec<ColumnOf<T>>) -> Result<()>,
    ) -> Result<()> {
        for chunk in columns.chunks(wave.max(1)) {
            let targets: Vec<Target> = chunk
                .par_iter()
                .map(|(y, _)| {
                    builds.fetch_add(1, Ordering::Relaxed);
                    let frame = self.frames[*y as usize];
                    let depth = frame.load_depth()?;
                    let surface = frames::target_from_depth(frames::parts(frame), &depth, &self.config)?;
                    let depth = match keep_depth {
                        true => Some(frames::TargetDepth::new(frame, depth, &self.samplings)?),
                        false => None,
                    };
                    Ok(Target { surface, depth })
                })
                .collect::<Result<_>>()?;
            let values: Vec<Vec<T>> = chunk
                .par_iter()
                .zip(&targets)
                .map(|((y, xs), target)| visit(*y, xs, target))
                .collect::<Result<_>>()?;
            drop(targets);
            let out = chunk
                .iter()
                .zip(values)
                .map(|((y, xs), values)| ColumnOf {
                    target: *y,
                    results: xs.iter().copied().zip(values).collect(),
                })
                .collect();
            after_wave(out)?;
        }
        Ok(())
    }

    /// About `per_image` partners per frame, stratified by a coarse estimate of NSO_sym
    /// (every 10th source point searched in every other frame: one walk over all targets).
    fn sample_pairs(&self) -> Result<Vec<(u32, u32)>> {
        let PairSelection::Sampled { per_image, seed } = self.config.selection else {
            return Ok(Vec::new());
        };
        let n = self.frames.len();
        let all: Vec<(u32, Vec<u32>)> =
            (0..n as u32).map(|y| (y, (0..n as u32).filter(|&x| x != y).collect())).collect();
        let mut coarse = vec![0f64; n * n];
        let coarse_points: u64 =
            self.surveys.iter().filter_map(|s| s.coarse.as_ref()).map(|c| c.len() as u64).sum();
        let (wave, _) = self.plan_memory((n * n) as u64 / 8, coarse_points)?;
        self.walk(
            &all,
            wave,
            &AtomicU64::new(0),
            false,
            |_y, xs, target| {
                let clouds: Vec<&SurfaceCloud> = xs
                    .iter()
                    .map(|&x| {
                        #[allow(clippy::expect_used, reason = "sampled jobs survey coarse clouds")]
                        self.surveys[x as usize]
                            .coarse
                            .as_ref()
                            .expect("coarse clouds are surveyed for sampling")
                    })
                    .collect();
                Ok(target
                    .surface
                    .overlaps_of(&clouds, &self.config.nso)
                    .map_err(|e| ScenesError::invalid("<pair sampling>", e.to_string()))?
                    .iter()
                    .map(|d| d.nso())
                    .collect())
            },
            |columns| {
                for c in columns {
                    for (x, v) in c.results {
                        coarse[x as usize * n + c.target as usize] = v;
                    }
                }
                Ok(())
            },
        )?;
        let chosen: Vec<Vec<(u32, u32)>> = (0..n)
            .into_par_iter()
            .map(|i| {
                let mut strata: Vec<Vec<usize>> = vec![Vec::new(); STRATA.len()];
                for j in (0..n).filter(|&j| j != i) {
                    let sym = 0.5 * (coarse[i * n + j] + coarse[j * n + i]);
                    strata[STRATA.iter().position(|&edge| sym < edge).unwrap_or(STRATA.len() - 1)].push(j);
                }
                let mut rng =
                    rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ (i as u64).wrapping_mul(0x9e37_79b9));
                strata.iter_mut().for_each(|s| s.shuffle(&mut rng));
                // Round-robin over strata: equal shares, and a short stratum's share goes to the rest.
                let mut picked = Vec::with_capacity(per_image.min(n));
                let mut cursor = vec![0usize; strata.len()];
                while picked.len() < per_image && strata.iter().zip(&cursor).any(|(s, &c)| c < s.len()) {
                    for (s, c) in strata.iter().zip(cursor.iter_mut()) {
                        if picked.len() < per_image && *c < s.len() {
                            picked.push((i.min(s[*c]) as u32, i.max(s[*c]) as u32));
                            *c += 1;
                        }
                    }
                }
                picked
            })
            .collect();
        let mut pairs: Vec<(u32, u32)> = chosen.into_iter().flatten().collect();
        pairs.sort_unstable();
        pairs.dedup();
        Ok(pairs)
    }
}
