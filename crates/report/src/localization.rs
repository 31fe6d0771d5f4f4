//! The summary of a localization run, each query's estimate when the queries have no poses,
//! the paper's Fig. 5, and the recall table of a retrieval beside its references.

use std::path::Path;

use localize::protocol::{Frames, Method, RowRun, SummaryRow};
use localize::recall::RecallTable;

/// The line that opens a run: `frames`' queries (from `queries`) against its gallery (of the
/// `gallery` split) of the scene at `root`, and the colour intrinsics where they are said.
pub fn selection(
    frames: &Frames<'_>,
    (queries, gallery): (&str, &str),
    root: &Path,
    colour: Option<localize::ColourIntrinsics>,
) -> String {
    format!(
        "{} queries ({queries}) against {} gallery frames ({gallery} split) of {}{}",
        frames.queries.len(),
        frames.gallery.len(),
        root.display(),
        colour.map_or(String::new(), |c| format!("; colour intrinsics: {c}"))
    )
}

/// "3" for the best of three, "3 pooled" for three frames' matches in one PnP.
fn candidates_cell(candidates: usize, pooled: bool) -> String {
    if pooled {
        format!("{candidates} pooled")
    } else {
        candidates.to_string()
    }
}

fn yes_no(flag: bool) -> String {
    if flag { "yes" } else { "no" }.into()
}

/// The summary table of a localization run with poses: one row per method, k and setting.
pub fn summary(rows: &[SummaryRow]) -> String {
    let mut table = crate::table([
        "retrieval",
        "k",
        "candidates",
        "pre-scaled",
        "refined",
        "median t",
        "median R",
        "< 5 cm & 5°",
        "failures",
        "s retrieval",
        "s features",
        "s matching",
        "s PnP",
    ]);
    for r in rows {
        table.add_row(vec![
            r.method.clone(),
            r.k.to_string(),
            candidates_cell(r.candidates, r.pooled),
            yes_no(r.prescaled),
            yes_no(r.refined),
            r.median_translation_m.map_or("–".into(), |v| format!("{v:.3} m")),
            r.median_rotation_deg.map_or("–".into(), |v| format!("{v:.2}°")),
            format!("{:.1}%", 100.0 * r.within_5cm_5deg),
            format!("{} / {}", r.failures, r.queries),
            format!("{:.4}", r.seconds_retrieval),
            format!("{:.3}", r.seconds_features),
            format!("{:.3}", r.seconds_matching),
            format!("{:.3}", r.seconds_pnp),
        ]);
    }
    format!("{table}\nmedians over all queries with failures counted as infinite errors; seconds are means per query")
}

/// Queries without poses: the estimated camera centre of each query, per method and k.
pub fn estimates(methods: &[Method], frames: &Frames<'_>, runs: &[RowRun]) -> String {
    let mut table = crate::table([
        "query",
        "retrieval",
        "k",
        "candidates",
        "pre-scaled",
        "refined",
        "gallery frame",
        "inliers",
        "camera centre",
        "failure",
    ]);
    for run in runs {
        for (q, o) in run.outcomes.iter().enumerate() {
            let result = o.result.as_ref();
            table.add_row(vec![
                frames.queries[q].name.clone(),
                methods[run.spec.method].name.clone(),
                run.spec.k.to_string(),
                candidates_cell(run.spec.candidates, run.spec.pooled),
                yes_no(run.spec.prescaled),
                yes_no(run.spec.refined),
                Some(o.gallery_name(frames)).filter(|n| !n.is_empty()).unwrap_or_else(|| "–".into()),
                result.map_or(0, |r| r.inliers).to_string(),
                result.and_then(|r| r.estimate).map_or("–".into(), |p| {
                    let c = p.centre();
                    format!("({:.3}, {:.3}, {:.3})", c.x, c.y, c.z)
                }),
                o.failure(),
            ]);
        }
    }
    format!("{table}\nno poses: errors are not computed; queries.csv holds the estimated rotations too")
}

/// The paper's Fig. 5 as `stem`.svg and .png: for each row with this `k`, the share of
/// queries whose rotation error is under x.
pub fn rotation_errors(stem: &Path, methods: &[Method], runs: &[RowRun], k: usize) -> plot::Result<()> {
    let labels: Vec<String> =
        runs.iter().filter(|r| r.spec.k == k).map(|r| r.spec.label(&methods[r.spec.method].name)).collect();
    let series = runs
        .iter()
        .filter(|r| r.spec.k == k)
        .zip(&labels)
        .enumerate()
        .map(|(i, (run, label))| {
            let errors: Vec<f64> =
                run.outcomes.iter().map(|o| o.errors().map_or(f64::INFINITY, |e| e.1)).collect();
            (
                label.as_str(),
                plot::PALETTE[i % plot::PALETTE.len()],
                plot::cumulative_share(&errors, MAX_DEGREES),
            )
        })
        .collect();
    const MAX_DEGREES: f64 = 10.0;
    plot::LineChart {
        title: &format!("queries under a rotation error (k = {k}; failures never count)"),
        x: plot::Axis { label: "rotation error (°)", range: 0.0..MAX_DEGREES },
        y: plot::Axis { label: "share of queries (%)", range: 0.0..100.0 },
        series,
        marks: false,
    }
    .write(stem)
}

/// The recall of each retrieval at each of `at` (`pairs --recall-gt`), under the line that says
/// how many true best images the queries have.
pub fn recall(table: &RecallTable, at: &[usize]) -> String {
    let mut header = vec!["retrieval".to_owned()];
    header.extend(at.iter().map(|n| format!("recall@{n}")));
    let mut printed = crate::table(header);
    for row in &table.rows {
        let mut cells = vec![row.method.clone()];
        cells.extend(row.recall.iter().map(|(_, r)| r.map_or("–".into(), |v| format!("{:.1}%", 100.0 * v))));
        printed.add_row(cells);
    }
    format!(
        "recall of each query's true best images (NSO_sym ≥ {} in {}): {} of {} queries have any, median \
         {} of {} gallery images\n{printed}",
        table.threshold,
        table.truth.display(),
        table.queries_with_true_best(),
        table.queries,
        table.median_true_best(),
        table.gallery
    )
}
