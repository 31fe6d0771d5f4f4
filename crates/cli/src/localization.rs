//! What `localize` and the demo share: the rankers that need a model or the ImageNet
//! descriptor, and the rows run with a progress bar, then printed and drawn
//! ([`report::localization`]).

use std::path::Path;

use anyhow::Result;
use localize::protocol::{Frames, Method, Ranker, RowSettings, RowSpec, SummaryRow};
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
    report::localization::rotation_errors(
        &out.join("rotation_errors"),
        methods,
        &runs,
        plan.first().map_or(1, |s| s.k),
    )?;
    if frames.posed() {
        println!("{}", report::localization::summary(&summary));
    } else {
        println!("{}", report::localization::estimates(methods, frames, &runs));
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

/// The cosine similarity of the ImageNet descriptors ([`report::rankers::descriptor_ranker`])
/// of every query–gallery pair, the same score both ways.
pub fn descriptor_ranker(weights: Option<&Path>, frames: &Frames<'_>, out: &Path) -> Result<Ranker> {
    let descriptor = crate::data::imagenet_descriptor(weights)?;
    let bar = ui::spinner("ImageNet descriptors");
    let ranker = report::rankers::descriptor_ranker(&descriptor, frames, &out.join("cache"))?;
    bar.finish_and_clear();
    Ok(ranker)
}

/// Every query–gallery overlap a checkpoint predicts ([`report::rankers::model_ranker`]).
pub fn model_ranker(checkpoint: &Path, frames: &Frames<'_>, out: &Path) -> Result<Ranker> {
    let bar = ui::spinner(&format!("embed {}", checkpoint.display()));
    let ranker = report::rankers::model_ranker(checkpoint, frames, &out.join("cache"))?;
    bar.finish_and_clear();
    Ok(ranker)
}
