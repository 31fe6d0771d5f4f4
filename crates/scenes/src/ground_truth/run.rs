//! A ground-truth run into an output folder, as `boxoverlap overlap` and the demo make it:
//! the job prepared, its pairs computed into the folder's resume log (or one shard's files),
//! then the outputs, the crop grids and the geometric scales written beside them.

use std::path::{Path, PathBuf};
use std::time::Instant;

use geometry::{CellGrid, SfmConventions};

use super::{
    peak_rss, pruned_share, write_outputs, write_tracks_outputs, GroundTruth, JobOptions, JobStats,
    OverlapConfig, OverlapJob, PairScales, ResultLog, RunMeta, RunReport, Shard, ShardFiles, Summary,
    TracksSummary, CROPS_FILE, RESUME_LOG, SCALES_FILE, SHARD_FILE,
};
use crate::error::{Result, ScenesError};
use crate::frame::{Frame, Scene};
use crate::pairs::{Listed, OverlapMatrix};

/// Dense or sparse outputs (`overlap --outputs`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// Dense up to [`Layout::DENSE_UP_TO`] frames, sparse above.
    Auto,
    Dense,
    Sparse,
}

impl bounds::Choice for Layout {
    const WHAT: &'static str = "output layout";
    const CHOICES: &'static [(&'static str, &'static str, Self)] = &[
        ("auto", "Dense up to 20,000 frames, sparse above", Self::Auto),
        ("dense", "Every pair in pairs.csv, and the matrix nso.npy", Self::Dense),
        ("sparse", "Only the pairs with an overlap in pairs.csv, no dense matrix", Self::Sparse),
    ];
}

bounds::choice_text!(Layout);

impl Layout {
    /// Above this many frames `auto` writes sparse outputs (a dense float32 matrix of 20,000
    /// frames is 1.6 GB).
    pub const DENSE_UP_TO: usize = 20_000;

    pub fn listed(self, frames: usize) -> Listed {
        match self {
            Self::Dense => Listed::All,
            Self::Sparse => Listed::Nonzero,
            Self::Auto if frames > Self::DENSE_UP_TO => Listed::Nonzero,
            Self::Auto => Listed::All,
        }
    }
}

/// How a run reports its progress: a stage of `total` steps begins, steps are done, notes
/// for the user (a frame without depth). `Sync`: the pairs advance from every thread.
pub trait RunProgress: Sync {
    fn stage(&self, what: &str, total: u64);
    fn advance(&self, steps: u64);
    fn note(&self, message: &str);
}

/// Reports nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct Silent;

impl RunProgress for Silent {
    fn stage(&self, _: &str, _: u64) {}
    fn advance(&self, _: u64) {}
    fn note(&self, _: &str) {}
}

/// Everything a run into a folder needs.
#[derive(Debug)]
pub struct FolderRun<'a> {
    pub scene: &'a Scene,
    /// The frames of the job, in output order (for `--against`, both groups).
    pub frames: Vec<&'a Frame>,
    pub config: OverlapConfig,
    pub options: JobOptions,
    /// What the outputs record of the scene (its empty frames are filled in here).
    pub meta: RunMeta,
    pub out: &'a Path,
    /// One shard of the job instead of the whole.
    pub shard: Option<Shard>,
    pub layout: Layout,
    /// Crop grids of every directed pair with overlap ([`CROPS_FILE`]).
    pub crop_grid: Option<CellGrid>,
    /// The geometric scale of every pair with overlap both ways ([`SCALES_FILE`]).
    pub scales: bool,
    /// How the SfM matrices of a sparse model alone write undefined entries (the depth job
    /// writes NaN).
    pub sfm_conventions: SfmConventions,
}

/// What a run wrote.
#[derive(Debug)]
pub enum RunOutcome {
    /// The shard was complete in the folder already.
    ShardDone,
    /// One shard's files, for `overlap-merge`.
    Shard { stats: JobStats, report: RunReport },
    /// The whole job's outputs.
    Whole(Box<WholeRun>),
    /// The SfM measures of a sparse model alone ([`write_tracks_outputs`]).
    Tracks(Box<TracksSummary>),
}

/// The outputs of a whole job.
#[derive(Debug)]
pub struct WholeRun {
    pub summary: Summary,
    /// The dense matrix, where the outputs are dense (for a picture of it).
    pub matrix: Option<OverlapMatrix>,
    /// (the file, directed pairs, seconds) of the crop grids, where asked for.
    pub crops: Option<(PathBuf, usize, f64)>,
    /// (the file, pairs, seconds) of the geometric scales, where asked for.
    pub scales: Option<(PathBuf, usize, f64)>,
}

/// The shards in `dirs` (the folders `overlap --shard I/N` wrote) written to `out` as one
/// unsharded run writes it (`boxoverlap overlap-merge`): data files byte-identical to a single
/// run's, the "run" part of the summary one entry per shard. Returns the summary, and the
/// matrix where the outputs are dense. The caller holds `out`'s lock.
pub fn merge_shards(
    dirs: &[PathBuf],
    layout: Layout,
    out: &Path,
) -> Result<(Summary, Option<OverlapMatrix>)> {
    let started = Instant::now();
    let merged = super::read_shards(dirs)?;
    let meta: RunMeta = serde_json::from_value(merged.meta.clone()).map_err(|e| {
        ScenesError::invalid(dirs[0].join(SHARD_FILE), format!("the shards' run description: {e}"))
    })?;
    let report = RunReport {
        seconds_pairs: started.elapsed().as_secs_f64(),
        threads: rayon::current_num_threads(),
        peak_rss_bytes: peak_rss(),
        pruned_share: pruned_share(&merged.stats),
        shards: merged.stats,
        ..RunReport::default()
    };
    let listed = layout.listed(merged.truth.names.len());
    let mut summary = Summary::new(meta, merged.key.config.clone(), &merged.truth, listed, report)?;
    let matrix = write_outputs(out, &merged.truth, &mut summary)?;
    Ok((summary, matrix))
}

impl FolderRun<'_> {
    /// Runs the job into `out`, resuming what its resume log holds. The caller holds the
    /// folder's lock.
    pub fn run(mut self, progress: &dyn RunProgress) -> Result<RunOutcome> {
        if self.scene.is_tracks_only() {
            return self.run_tracks(progress);
        }
        if self.sfm_conventions != SfmConventions::Nan {
            return Err(ScenesError::invalid(
                &self.scene.root,
                "D2-Net's -1 conventions are written for a sparse model alone: open the model with \
                 --format colmap-sparse (the depth job writes NaN)",
            ));
        }
        let started = Instant::now();
        progress.stage("frames", self.frames.len() as u64);
        let job = OverlapJob::prepare_with_tracks(
            self.frames,
            self.scene.tracks.as_ref(),
            self.config,
            self.options,
            &|| progress.advance(1),
        )?;
        let seconds_surveys = started.elapsed().as_secs_f64();
        self.meta.empty_frames = job.empty_frames().into_iter().map(str::to_owned).collect();
        for name in &self.meta.empty_frames {
            progress.note(&format!("warning: frame {name} has no valid depth pixel; its overlaps are 0"));
        }
        let shard = self.shard.unwrap_or(Shard::WHOLE);
        if self.shard.is_some() && self.out.join(SHARD_FILE).exists() {
            let done = ShardFiles::read(self.out)?;
            if done.key != *job.key() || done.shard != shard {
                return Err(ScenesError::invalid(
                    self.out,
                    format!(
                        "holds shard {} of another job ({}); use another --out or delete it",
                        done.shard,
                        done.key.difference(job.key())
                    ),
                ));
            }
            return Ok(RunOutcome::ShardDone);
        }
        let (mut log, done) = ResultLog::open(&self.out.join(RESUME_LOG), job.key(), shard)?;
        let started_pairs = Instant::now();
        progress.stage("directed pairs", job.shard_pairs(shard));
        let (results, stats) = job.run(shard, &mut log, done, &|n| progress.advance(n))?;
        let seconds_pairs = started_pairs.elapsed().as_secs_f64();
        let report = |stats: Vec<JobStats>| RunReport {
            seconds_surveys,
            seconds_pairs,
            threads: rayon::current_num_threads(),
            memory_budget_bytes: self.options.memory.0,
            peak_rss_bytes: peak_rss(),
            pruned_share: pruned_share(&stats),
            shards: stats,
        };
        if self.shard.is_some() {
            let meta = serde_json::to_value(&self.meta)
                .map_err(|e| ScenesError::invalid(self.out, format!("the run description: {e}")))?;
            let report = report(vec![stats.clone()]);
            log.finish_shard(self.out, job.key(), shard, job.pairs(), meta, &stats)?;
            return Ok(RunOutcome::Shard { stats, report });
        }
        let truth = GroundTruth { names: job.names(), pairs: job.pairs().to_vec(), results };
        let listed = self.layout.listed(truth.names.len());
        let mut summary = Summary::new(self.meta, job.config().clone(), &truth, listed, report(vec![stats]))?;
        // What an earlier run into this folder wrote beside its pairs must not be read as this
        // one's: it goes before the new pairs come (and is written again where asked).
        for name in [CROPS_FILE, SCALES_FILE] {
            let path = self.out.join(name);
            if path.is_file() {
                std::fs::remove_file(&path).map_err(|e| ScenesError::io(&path, e))?;
            }
        }
        let matrix = write_outputs(self.out, &truth, &mut summary)?;
        // Before the resume log goes: a failed pass reruns without the first one.
        let crops = match self.crop_grid {
            Some(grid) => {
                let started = Instant::now();
                progress.stage(
                    "directed pairs, per cell",
                    truth.results.values().filter(|d| d.hits > 0).count() as u64,
                );
                let grids = job.crop_grids(grid, &truth.results, &|n| progress.advance(n))?;
                let path = self.out.join(CROPS_FILE);
                grids.write(&path)?;
                Some((path, grids.pairs.len(), started.elapsed().as_secs_f64()))
            }
            None => None,
        };
        let scales = match self.scales {
            true => {
                let started = Instant::now();
                progress.stage("scales", truth.names.len() as u64);
                let scales = PairScales::compute(self.scene, &truth, &|| progress.advance(1))?;
                let path = self.out.join(SCALES_FILE);
                scales.write(&path)?;
                Some((path, scales.pairs.len(), started.elapsed().as_secs_f64()))
            }
            false => None,
        };
        log.finish()?;
        Ok(RunOutcome::Whole(Box::new(WholeRun { summary, matrix, crops, scales })))
    }

    /// The SfM measures of a scene without depth maps, every pair at once.
    fn run_tracks(self, progress: &dyn RunProgress) -> Result<RunOutcome> {
        let refuse =
            |message: String| Err(ScenesError::Unsupported { path: self.scene.root.clone(), message });
        let measures = &self.config.measures;
        let Some(tracks) = self.scene.tracks.as_ref().filter(|_| !measures.is_empty()) else {
            return refuse(
                "a sparse model alone has no depth maps for NSO and the frustum overlap: give --measure sfm \
                 (sfm-scale, sfm-count), which its tracks give"
                    .into(),
            );
        };
        if let Some(m) = measures.iter().find(|m| !m.needs_tracks()) {
            return refuse(format!("--measure {m} needs depth maps, which a sparse model alone lacks"));
        }
        if self.shard.is_some() {
            return refuse(
                "--shard: the SfM covisibility of a sparse model takes well under a second; run it whole"
                    .into(),
            );
        }
        if self.config.selection != super::PairSelection::All {
            return refuse(
                "every pair is computed from the tracks at once: omit --pairs and --against".into(),
            );
        }
        if self.crop_grid.is_some() || self.scales {
            progress.note("note: no crop grids or geometric scales: they need depth maps");
        }
        progress.stage("SfM covisibility", 1);
        let summary =
            write_tracks_outputs(&self.frames, tracks, measures, self.sfm_conventions, self.meta, self.out)?;
        progress.advance(1);
        Ok(RunOutcome::Tracks(Box::new(summary)))
    }
}
