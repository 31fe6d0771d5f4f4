//! The protocol's files: `queries.csv` (one line per row and query), hloc's results file per
//! row, and `summary.csv` / `summary.json`. Each is written whole to a temporary file and
//! renamed, so a failed run leaves none half-written.

use std::collections::HashSet;
use std::path::Path;

use scenes::csv_number;

use super::{Frames, Method, RowRun, SummaryRow};
use crate::{LocalizeError, Result};

const QUERY_COLUMNS: [&str; 29] = [
    "method",
    "k",
    "candidates",
    "pooled",
    "prescaled",
    "refined",
    "query",
    "gallery",
    "refined_from",
    "overlap_qg",
    "overlap_gq",
    "query_scale",
    "gallery_scale",
    "matches",
    "inliers",
    "translation_error_m",
    "rotation_error_deg",
    "failure",
    "centre_x",
    "centre_y",
    "centre_z",
    "qw",
    "qx",
    "qy",
    "qz",
    "seconds_retrieval",
    "seconds_features",
    "seconds_matching",
    "seconds_pnp",
];

fn csv_bytes(w: csv::Writer<Vec<u8>>) -> Result<Vec<u8>> {
    w.into_inner().map_err(|e| LocalizeError::Csv(e.into_error().into()))
}

/// Every file of a run in `out`: `queries.csv`, `poses/` (hloc's results file of each row,
/// names relative to `query_root` for images from outside the scene) and `summary.csv` /
/// `summary.json`, whose rows it returns.
pub fn write_outputs(
    out: &Path,
    methods: &[Method],
    frames: &Frames<'_>,
    runs: &[RowRun],
    query_root: Option<&Path>,
) -> Result<Vec<SummaryRow>> {
    let summary: Vec<SummaryRow> =
        runs.iter().map(|r| super::summarise(&methods[r.spec.method].name, r)).collect();
    write_queries_csv(&out.join("queries.csv"), methods, frames, runs)?;
    write_hloc_poses(&out.join("poses"), methods, frames, runs, query_root)?;
    write_summary(out, &summary)?;
    Ok(summary)
}

/// `queries.csv`: one line per row and query, with the gallery frame, scales, matches,
/// inliers, errors, failure, the estimated camera centre and rotation (quaternion w x y z)
/// and the seconds per stage.
pub fn write_queries_csv(
    path: &Path,
    methods: &[Method],
    frames: &Frames<'_>,
    runs: &[RowRun],
) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(QUERY_COLUMNS)?;
    let opt = csv_number;
    for run in runs {
        for (q, o) in run.outcomes.iter().enumerate() {
            let pick = o.pick.as_ref();
            let result = o.result.as_ref();
            let estimate = result.and_then(|r| r.estimate);
            let centre = estimate.map(|p| p.centre());
            let quaternion = estimate.map(|p| {
                let r = nalgebra::Rotation3::from_matrix_unchecked(p.rotation);
                nalgebra::UnitQuaternion::from_rotation_matrix(&r)
            });
            w.write_record([
                methods[run.spec.method].name.clone(),
                run.spec.k.to_string(),
                run.spec.candidates.to_string(),
                run.spec.pooled.to_string(),
                run.spec.prescaled.to_string(),
                run.spec.refined.to_string(),
                frames.queries[q].name.clone(),
                o.gallery_name(frames),
                o.refined_from.clone().unwrap_or_default(),
                opt(pick.and_then(|p| p.overlaps).map(|o| f64::from(o.0))),
                opt(pick.and_then(|p| p.overlaps).map(|o| f64::from(o.1))),
                format!("{:.4}", o.query_scale),
                format!("{:.4}", o.gallery_scale),
                result.map_or(0, |r| r.matches).to_string(),
                result.map_or(0, |r| r.inliers).to_string(),
                opt(o.errors().map(|e| e.0)),
                opt(o.errors().map(|e| e.1)),
                o.failure(),
                opt(centre.map(|c| c.x)),
                opt(centre.map(|c| c.y)),
                opt(centre.map(|c| c.z)),
                opt(quaternion.map(|q| q.w)),
                opt(quaternion.map(|q| q.i)),
                opt(quaternion.map(|q| q.j)),
                opt(quaternion.map(|q| q.k)),
                opt(pick.map(|p| p.retrieval_s)),
                opt(result.map(|r| r.timings.features)),
                opt(result.map(|r| r.timings.matching)),
                opt(result.map(|r| r.timings.pnp)),
            ])?;
        }
    }
    scenes::atomic::write_bytes_atomic(path, &csv_bytes(w)?)?;
    Ok(())
}

/// One hloc results file per row in `dir` ([`super::RowSpec::file_stem`]): the estimated
/// pose of each localized query, named by its image path relative to the scene folder, or
/// to `query_images` when that is the folder the queries came from (else by file name).
pub fn write_hloc_poses(
    dir: &Path,
    methods: &[Method],
    frames: &Frames<'_>,
    runs: &[RowRun],
    query_images: Option<&Path>,
) -> Result<()> {
    std::fs::create_dir_all(dir)
        .map_err(|error| LocalizeError::CreateDir { path: dir.to_path_buf(), error })?;
    let roots: Vec<&Path> =
        query_images.filter(|p| p.is_dir()).into_iter().chain([frames.scene.root.as_path()]).collect();
    let names: Vec<String> = frames
        .queries
        .iter()
        .map(|q| {
            let relative = roots.iter().find_map(|root| q.image.strip_prefix(root).ok());
            let name = relative.or_else(|| q.image.file_name().map(Path::new)).unwrap_or(&q.image);
            name.to_string_lossy().into_owned()
        })
        .collect();
    let mut written = HashSet::new();
    for run in runs {
        let stem = run.spec.file_stem(&methods[run.spec.method].name);
        if !written.insert(stem.clone()) {
            return Err(LocalizeError::SameRowFile { dir: dir.to_path_buf(), stem });
        }
        let poses: Vec<(String, geometry::Pose)> = run
            .outcomes
            .iter()
            .zip(&names)
            .filter_map(|(o, name)| Some((name.clone(), o.result.as_ref()?.estimate?)))
            .collect();
        scenes::localization::write_hloc_poses(&dir.join(format!("{stem}.txt")), &poses)?;
    }
    Ok(())
}

/// `summary.csv` and `summary.json` in `out`: one line per row.
pub fn write_summary(out: &Path, rows: &[SummaryRow]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for row in rows {
        w.serialize(row)?;
    }
    scenes::atomic::write_bytes_atomic(&out.join("summary.csv"), &csv_bytes(w)?)?;
    scenes::atomic::write_bytes_atomic(&out.join("summary.json"), &serde_json::to_vec_pretty(rows)?)?;
    Ok(())
}
