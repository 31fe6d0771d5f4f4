//! What `localize` and the demo share: the rankers that need a model or the ImageNet
//! descriptor, and the rows run with a progress bar, then printed and drawn
//! ([`report::localization`]).

use std::path::Path;
use std::time::Instant;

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
