//! The ground truth of a sparse model alone (a `colmap-sparse` scene, no depth maps): D2-Net's
//! SfM overlap and scale ratio and glue-factory's shared-point count of every pair of its
//! frames, from the tracks. The whole matrix
//! costs the sum over points of their track length squared — well under a second for a
//! thousand images — so unlike the depth job there is nothing to prune, shard or resume.

use std::path::Path;
use std::time::Instant;

use geometry::{sfm_covisibility, SfmConventions, SfmCovisibility, SfmOptions};
use serde::Serialize;

use super::{peak_rss, RunMeta, OUTPUT_ENTRIES, SUMMARY_FILE};
use crate::atomic::{write_atomic, write_bytes_atomic};
use crate::error::{Result, ScenesError};
use crate::frame::Frame;
use crate::pairs::OverlapMatrix;
use crate::{Measure, SceneTracks};

/// The pair table of a tracks-only run: `name_a,name_b,shared_points`, then `<measure>_ab,
/// <measure>_ba` for each measure, one row per pair (a < b in frame order) that shares a point.
pub const TRACKS_PAIRS_FILE: &str = "sfm_pairs.csv";

/// D2-Net's matrices of some frames, in their order.
#[derive(Debug, Clone, PartialEq)]
pub struct SfmMatrices {
    pub names: Vec<String>,
    pub covisibility: SfmCovisibility,
    /// What an undefined count is written as (NaN, or D2-Net's −1).
    undefined: f64,
}

impl SfmMatrices {
    /// The covisibility of `frames` from `tracks` (a frame the model lacks has undefined
    /// entries), undefined entries written as `conventions` says.
    pub fn compute(frames: &[&Frame], tracks: &SceneTracks, conventions: SfmConventions) -> Result<Self> {
        let images = super::job::sfm_images(frames, tracks);
        let options = SfmOptions { conventions, ..SfmOptions::default() };
        let covisibility = sfm_covisibility(&images, &options)
            .map_err(|e| ScenesError::invalid("<sfm covisibility>", e.to_string()))?;
        let undefined = if conventions == SfmConventions::D2Net { -1.0 } else { f64::NAN };
        Ok(Self { names: frames.iter().map(|f| f.name.clone()).collect(), covisibility, undefined })
    }

    /// The value of `measure` (`sfm`, `sfm-scale` or `sfm-count`) i→j; an undefined count
    /// (the diagonal, a frame the model lacks) is NaN, or −1 with D2-Net's conventions.
    pub fn value(&self, measure: Measure, i: usize, j: usize) -> f64 {
        match measure {
            Measure::SfmScale => self.covisibility.scale(i, j),
            Measure::SfmCount => self.covisibility.count(i, j).map_or(self.undefined, f64::from),
            _ => self.covisibility.overlap(i, j),
        }
    }

    /// The n×n matrix of `measure` (`sfm`, `sfm-scale` or `sfm-count`), as float32.
    pub fn matrix(&self, measure: Measure) -> OverlapMatrix {
        let n = self.names.len();
        let mut matrix = OverlapMatrix::new(self.names.clone());
        for i in 0..n {
            for j in 0..n {
                matrix.set(i, j, self.value(measure, i, j) as f32);
            }
        }
        matrix
    }
}

/// What a tracks-only run reports (also written as overlap.json).
#[derive(Debug, Clone, Serialize)]
pub struct TracksSummary {
    #[serde(flatten)]
    pub meta: RunMeta,
    /// Always `true`: the run had tracks and no depth maps.
    pub tracks_only: bool,
    pub measures: Vec<Measure>,
    /// `nan` or `d2net`.
    pub sfm_conventions: String,
    pub frames: usize,
    /// Pairs (unordered) that share at least one 3D point: the rows of sfm_pairs.csv.
    pub pairs_shared: usize,
    /// The mean SfM overlap over directed pairs of distinct frames where it is defined.
    pub mean_sfm: f64,
    pub seconds: f64,
    pub peak_rss_bytes: Option<u64>,
}

/// Computes the SfM measures of `frames` and writes them into `out`: `<measure>.npy` (with its
/// names file) per measure, [`TRACKS_PAIRS_FILE`], then overlap.json. Every other output an
/// earlier run left in `out` (pairs.csv, nso.npy, pictures, crop grids, a resume log) is
/// removed, as it would contradict these. The caller holds `out`'s lock.
pub fn write_tracks_outputs(
    frames: &[&Frame],
    tracks: &SceneTracks,
    measures: &[Measure],
    conventions: SfmConventions,
    meta: RunMeta,
    out: &Path,
) -> Result<TracksSummary> {
    let started = Instant::now();
    let sfm = SfmMatrices::compute(frames, tracks, conventions)?;
    let mut written = vec![SUMMARY_FILE.to_owned(), TRACKS_PAIRS_FILE.to_owned()];
    for &measure in measures {
        let path = out.join(format!("{}.npy", measure.column()));
        sfm.matrix(measure).write(&path)?;
        written.push(format!("{}.npy", measure.column()));
        written.push(format!("{}.names.txt", measure.column()));
    }
    let n = sfm.names.len();
    let shared: Vec<(usize, usize)> = (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .filter(|&(i, j)| sfm.covisibility.shared(i, j) > 0)
        .collect();
    write_atomic(&out.join(TRACKS_PAIRS_FILE), |w| {
        let mut csv = csv::WriterBuilder::new().from_writer(w);
        let mut header = vec!["name_a".to_owned(), "name_b".to_owned(), "shared_points".to_owned()];
        header.extend(crate::pairs::measure_columns(measures));
        csv.write_record(&header).map_err(std::io::Error::other)?;
        for &(i, j) in &shared {
            let mut row =
                vec![sfm.names[i].clone(), sfm.names[j].clone(), sfm.covisibility.shared(i, j).to_string()];
            for &m in measures {
                // NaN (undefined) is an empty cell, as in pairs.csv.
                let cell = |v: f64| if v.is_nan() { String::new() } else { v.to_string() };
                row.extend([cell(sfm.value(m, i, j)), cell(sfm.value(m, j, i))]);
            }
            csv.write_record(&row).map_err(std::io::Error::other)?;
        }
        csv.flush()
    })?;
    for stale in OUTPUT_ENTRIES.iter().chain(&[super::RESUME_LOG]) {
        let path = out.join(stale);
        if !written.iter().any(|w| w == stale) && path.is_file() {
            std::fs::remove_file(&path).map_err(|e| ScenesError::io(&path, e))?;
        }
    }
    let defined: Vec<f64> = (0..n)
        .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
        .map(|(i, j)| sfm.covisibility.overlap(i, j))
        .filter(|v| (0.0..=1.0).contains(v))
        .collect();
    let summary = TracksSummary {
        meta,
        tracks_only: true,
        measures: measures.to_vec(),
        sfm_conventions: conventions.to_string(),
        frames: n,
        pairs_shared: shared.len(),
        mean_sfm: defined.iter().sum::<f64>() / defined.len().max(1) as f64,
        seconds: started.elapsed().as_secs_f64(),
        peak_rss_bytes: peak_rss(),
    };
    let path = out.join(SUMMARY_FILE);
    let json = serde_json::to_vec_pretty(&summary)
        .map_err(|e| ScenesError::invalid(&path, format!("cannot serialize: {e}")))?;
    write_bytes_atomic(&path, &json)?;
    Ok(summary)
}
