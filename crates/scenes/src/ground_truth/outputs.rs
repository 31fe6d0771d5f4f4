//! What an `overlap` run leaves in its folder: `pairs.txt`, `pairs.csv`, `nso.npy` (or the
//! frame names alone, for sparse outputs) and `overlap.json` ([`Summary`]: the run's
//! description, settings, statistics and report). One run and a merge of shards write the
//! same files through [`write_outputs`].

use std::path::{Path, PathBuf};

use geometry::PointSampling;
use serde::{Deserialize, Serialize};

use super::{peak_rss, GroundTruth, JobStats, OverlapConfig, SUMMARY_FILE};
use crate::error::{Result, ScenesError};
use crate::frame::Units;
use crate::pairs::{write_names, write_pair_csv, write_pair_list, Listed, PairRecord};
use crate::split::Split;
use crate::Measure;

/// Every entry [`write_outputs`] and the CLI's pictures write into an output folder (the
/// sparse outputs' names file included), so that a caller can check them against its inputs.
pub const OUTPUT_ENTRIES: &[&str] = &[
    "pairs.txt",
    "pairs.csv",
    "nso.npy",
    "nso.names.txt",
    "reprojection.npy",
    "reprojection.names.txt",
    "superglue.npy",
    "superglue.names.txt",
    "mapanything.npy",
    "mapanything.names.txt",
    "sfm.npy",
    "sfm.names.txt",
    "sfm_scale.npy",
    "sfm_scale.names.txt",
    "mapanything_224.npy",
    "mapanything_224.names.txt",
    "loftr.npy",
    "loftr.names.txt",
    "mapanything_mvs.npy",
    "mapanything_mvs.names.txt",
    "sfm_count.npy",
    "sfm_count.names.txt",
    SUMMARY_FILE,
    "nso.png",
    "nso.svg",
    "nso_hist.png",
    "nso_hist.svg",
    super::CROPS_FILE,
    super::SCALES_FILE,
    super::TRACKS_PAIRS_FILE,
];

/// What the caller knows about a run that the job does not: recorded in every shard, so a
/// merge writes the same overlap.json as one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunMeta {
    pub scene: PathBuf,
    /// [`crate::Scene::fingerprint`]: readers of this ground truth refuse another scene's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scene_fingerprint: Option<String>,
    /// The scene's units, which chose the default radius.
    pub units: Units,
    /// Metres per scene unit, when the user gave it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metric_scale: Option<f64>,
    pub split: Option<Split>,
    /// The second group of `--against` runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub against: Option<Split>,
    /// Frames without a valid depth pixel (their overlaps are all 0).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub empty_frames: Vec<String>,
}

impl RunMeta {
    /// The run of every frame of `scene` (read from `path`): no split, no metric scale.
    pub fn of_scene(path: &Path, scene: &crate::Scene) -> Self {
        Self {
            scene: path.to_owned(),
            scene_fingerprint: Some(scene.fingerprint()),
            units: scene.units,
            metric_scale: None,
            split: None,
            against: None,
            empty_frames: Vec::new(),
        }
    }
}

/// The sampling error of the measured points: NSO(x→y) is the mean weight of n points drawn
/// from x's pixels, so its standard error is at most √(p(1−p)/n) (weights in [0, 1]; equal
/// for unweighted NSO, less the finite-population factor); 0 when every pixel is measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SamplingError {
    /// Mean over directed pairs of their binomial standard error.
    pub mean: f64,
    /// The largest (p = 0.5: 0.0071 at 5,000 points).
    pub max: f64,
}

/// How a run went: timing, memory, pruning; the only part of overlap.json that differs
/// between runs of the same job (one or merged shards).
#[derive(Debug, Clone, Default, Serialize)]
pub struct RunReport {
    pub seconds_surveys: f64,
    pub seconds_pairs: f64,
    pub threads: usize,
    pub memory_budget_bytes: u64,
    pub peak_rss_bytes: Option<u64>,
    /// Directed pairs proven 0 by the footprints, as a share of those computed in this run.
    pub pruned_share: f64,
    /// One per shard that made these outputs.
    pub shards: Vec<JobStats>,
}

/// The share of the directed pairs computed by `stats` that the footprints proved 0.
pub fn pruned_share(stats: &[JobStats]) -> f64 {
    let computed: u64 = stats.iter().map(|s| s.pruned_pairs + s.searched_pairs).sum();
    stats.iter().map(|s| s.pruned_pairs).sum::<u64>() as f64 / computed.max(1) as f64
}

/// What a finished run reports (also written as overlap.json).
#[derive(Debug, Serialize)]
pub struct Summary {
    #[serde(flatten)]
    pub meta: RunMeta,
    pub config: OverlapConfig,
    pub frames: usize,
    pub pairs: usize,
    pub directed: usize,
    pub mean_nso: f64,
    pub share_zero: f64,
    pub mean_asymmetry: f64,
    /// Directed NSO counts in ten bins [0, 0.1), …, [0.9, 1].
    pub histogram: [usize; 10],
    pub sampling_error: SamplingError,
    /// Which pairs pairs.txt and pairs.csv list: `all`, or `nonzero` (sparse outputs).
    pub listed: Listed,
    pub run: RunReport,
}

impl Summary {
    /// The statistics of `truth` (checked first), with what the run knows of itself.
    pub fn new(
        meta: RunMeta,
        config: OverlapConfig,
        truth: &GroundTruth,
        listed: Listed,
        run: RunReport,
    ) -> Result<Self> {
        truth.check()?;
        let sampled = config.sampling != PointSampling::All;
        let mut histogram = [0usize; 10];
        let (mut pairs, mut sum, mut zeros, mut asymmetry, mut error_sum, mut error_max) =
            (0, 0.0, 0, 0.0, 0.0, 0.0f64);
        for (_, ab, ba) in truth.both_ways() {
            pairs += 1;
            asymmetry += (ab.nso() - ba.nso()).abs();
            for d in [ab, ba] {
                let v = d.nso();
                histogram[((v * 10.0) as usize).min(9)] += 1;
                sum += v;
                zeros += usize::from(v == 0.0);
                // The binomial standard error of a mean of `points` weights in [0, 1].
                let error =
                    if sampled && d.points > 0 { (v * (1.0 - v) / d.points as f64).sqrt() } else { 0.0 };
                error_sum += error;
                error_max = error_max.max(error);
            }
        }
        let directed = 2 * pairs;
        let n = directed.max(1) as f64;
        Ok(Summary {
            meta,
            config,
            frames: truth.names.len(),
            pairs,
            directed,
            mean_nso: sum / n,
            share_zero: zeros as f64 / n,
            mean_asymmetry: asymmetry / pairs.max(1) as f64,
            histogram,
            sampling_error: SamplingError { mean: error_sum / n, max: error_max },
            listed,
            run,
        })
    }
}

/// Writes every data file of `truth` into `out`, streaming the pair files (no second copy of
/// the pairs), then overlap.json with the peak memory of the whole run. Returns the dense
/// matrix when the outputs are dense (for pictures); sparse outputs remove an earlier run's
/// `nso.npy` and its pictures (`nso.png`, `nso.svg`), which would contradict them. Each
/// measure on request gets its dense matrix, `<measure>.npy` (dense outputs only); a sparse
/// listing keeps every pair where NSO or one of them is not 0 (for the scale ratio, which is
/// ≥ 1 where defined: every pair with a shared point). The statistics of overlap.json are
/// NSO's alone, so a measure that is not an overlap in [0, 1] changes none of them.
pub fn write_outputs(
    out: &Path,
    truth: &GroundTruth,
    summary: &mut Summary,
) -> Result<Option<crate::pairs::OverlapMatrix>> {
    let measures = summary.config.measures.clone();
    let listed = |r: &PairRecord| {
        summary.listed == Listed::All
            || r.nso_ab > 0.0
            || r.nso_ba > 0.0
            || measures.iter().any(|&m| r.measure(m).iter().any(|v| v.is_some_and(|v| v > 0.0)))
    };
    write_pair_list(&out.join("pairs.txt"), truth.records()?.filter(listed).flat_map(|r| r.directed()))?;
    write_pair_csv(&out.join("pairs.csv"), &measures, truth.records()?.filter(listed))?;
    let npy = out.join("nso.npy");
    let dense = summary.listed == Listed::All;
    let matrix = dense.then(|| truth.matrix());
    match &matrix {
        Some(m) => m.write(&npy)?,
        None => write_names(&npy, &truth.names)?,
    }
    // A tracks-only run's pair table (of an earlier run into this folder) would contradict it.
    let mut stale: Vec<PathBuf> = vec![out.join(super::TRACKS_PAIRS_FILE)];
    if !dense {
        stale.extend([npy.clone(), out.join("nso.png"), out.join("nso.svg")]);
    }
    for measure in Measure::EXTRA {
        let path = out.join(format!("{}.npy", measure.column()));
        if dense && measures.contains(&measure) {
            truth.matrix_of(measure).write(&path)?;
        } else {
            // An earlier run's matrix of a measure this run did not compute would contradict it.
            stale.extend([crate::pairs::names_path(&path), path]);
        }
    }
    for stale in stale {
        if stale.exists() {
            std::fs::remove_file(&stale).map_err(|e| ScenesError::io(&stale, e))?;
        }
    }
    summary.run.peak_rss_bytes = peak_rss();
    let path = out.join(SUMMARY_FILE);
    let json = serde_json::to_vec_pretty(summary).map_err(|e| ScenesError::Invalid {
        path: path.clone(),
        message: format!("cannot serialize: {e}"),
    })?;
    crate::atomic::write_bytes_atomic(&path, &json)?;
    Ok(matrix)
}
