//! What `localize` and the demo share: the rankers that need a model or the ImageNet
//! descriptor, the rows run with a progress bar, and what they print and draw (the summary
//! table, or for queries without poses each query's estimate, and the paper's Fig. 5).

use std::path::Path;
use std::time::Instant;

use anyhow::Result;
use localize::protocol::{Frames, Method, Ranker, RowRun, RowSettings, RowSpec, SummaryRow};
use localize::GalleryCache;

use crate::ui;

/// The rows of `plan` over every query on `threads` (all cores when None), a line per
/// finished row; then the outputs of [`localize::protocol::write_outputs`], Fig. 5 and the
/// table (or the estimates, for queries without poses).
pub fn run_and_report(
    out: &Path,
    methods: &[Method],
    frames: &Frames<'_>,
    plan: &[RowSpec],
    settings: RowSettings,
    threads: Option<usize>,
    query_root: Option<&Path>,
) -> Result<()> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads.unwrap_or(0)).build()?;
    let cache = GalleryCache::new();
    let bar = ui::progress((plan.len() * frames.queries.len()) as u64, "localize");
    // One line per finished row, so that a long run in a log shows its progress.
    let mut on_row = |row: usize, spec: &RowSpec, done: &SummaryRow| {
        bar.suspend(|| {
            let accuracy = if frames.posed() {
                format!("{:.1}% < 5 cm & 5°, ", 100.0 * done.within_5cm_5deg)
            } else {
                String::new()
            };
            eprintln!(
                "row {}/{}: {}: {accuracy}{} failures",
                row + 1,
                plan.len(),
                spec.label(&done.method),
                done.failures
            );
        });
    };
    let runs = pool.install(|| {
        localize::protocol::run_rows(plan, methods, frames, settings, &cache, &|| bar.inc(1), &mut on_row)
    })?;
    bar.finish_and_clear();
    let summary = localize::protocol::write_outputs(out, methods, frames, &runs, query_root)?;
    plot_rotation_errors(&out.join("rotation_errors"), methods, &runs, plan.first().map_or(1, |s| s.k))?;
    if frames.posed() {
        print_summary(&summary);
    } else {
        print_estimates(methods, frames, &runs);
    }
    println!(
        "outputs in {}: queries.csv, summary.csv, summary.json, poses/ (hloc), rotation_errors.svg/.png ({} gallery frames' features cached)",
        out.display(),
        cache.len()
    );
    Ok(())
}

/// The true overlaps of an `overlap --against` output (its `measure`) as a ranking.
pub fn truth_ranker(gt: &Path, measure: scenes::Measure, frames: &Frames<'_>) -> Result<Ranker> {
    let (matrix, npy) = crate::data::read_measure_matrix(gt, measure)?;
    Ok(Ranker::from_matrix(&matrix, &npy, frames)?)
}

/// The queries' images, then the gallery's, decoded at `input` (cached in OUT/cache).
fn query_and_gallery_images(
    frames: &Frames<'_>,
    input: [i64; 2],
    out: &Path,
) -> Result<model::data::ImageSet> {
    let bar = ui::spinner("images");
    let images =
        model::data::ImageSet::load(&frames.query_then_gallery_images(), input, Some(&out.join("cache")))?;
    bar.finish_and_clear();
    Ok(images)
}

/// The cosine similarity of the ImageNet descriptors ([`model::descriptor`]) of every
/// query–gallery pair, the same score both ways.
pub fn descriptor_ranker(weights: Option<&Path>, frames: &Frames<'_>, out: &Path) -> Result<Ranker> {
    let descriptor = crate::data::imagenet_descriptor(weights)?;
    let images = query_and_gallery_images(frames, model::descriptor::INPUT, out)?;
    let bar = ui::spinner("ImageNet descriptors");
    let started = Instant::now();
    let scores = descriptor.query_gallery_scores(&images, frames.queries.len(), 32)?;
    let seconds_per_image = started.elapsed().as_secs_f64() / images.len() as f64;
    bar.finish_and_clear();
    Ok(Ranker::Overlaps {
        forward: scores.clone(),
        backward: scores,
        directional: false,
        seconds_per_query: seconds_per_image,
    })
}

/// Every query–gallery overlap a checkpoint predicts ([`model::infer::query_gallery_overlaps`]).
pub fn model_ranker(checkpoint: &Path, frames: &Frames<'_>, out: &Path) -> Result<Ranker> {
    let (net, _) = crate::data::load_model(checkpoint)?;
    let images = query_and_gallery_images(frames, net.config.input, out)?;
    let bar = ui::spinner(&format!("embed {}", checkpoint.display()));
    let started = Instant::now();
    let (forward, backward) = model::infer::query_gallery_overlaps(&net, &images, frames.queries.len(), 32)?;
    let seconds_per_image = started.elapsed().as_secs_f64() / images.len() as f64;
    bar.finish_and_clear();
    let directional = matches!(net.config.head, model::HeadKind::Box { .. });
    Ok(Ranker::Overlaps { forward, backward, directional, seconds_per_query: seconds_per_image })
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

fn print_summary(rows: &[SummaryRow]) {
    let mut table = ui::table([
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
    println!("{table}");
    println!(
        "medians over all queries with failures counted as infinite errors; seconds are means per query"
    );
}

/// Queries without poses: the estimated camera centre of each query, per method and k.
fn print_estimates(methods: &[Method], frames: &Frames<'_>, runs: &[RowRun]) {
    let mut table = ui::table([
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
    println!("{table}");
    println!("no poses: errors are not computed; queries.csv holds the estimated rotations too");
}

/// The paper's Fig. 5: for each row, the share of queries whose rotation error is under x.
fn plot_rotation_errors(stem: &Path, methods: &[Method], runs: &[RowRun], k: usize) -> Result<()> {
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
    .write(stem)?;
    Ok(())
}
