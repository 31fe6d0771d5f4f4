//! `pairs --recall-gt`: the recall of a retrieval beside reference rankings on the same
//! queries (the frustum overlap of the true poses, capture order, random, an off-the-shelf
//! ImageNet descriptor, the ground truth itself).

use std::path::Path;

use anyhow::{Context, Result};
use boxes::Gallery;
use localize::recall::{RecallQuestion, RecallTable, References};
use scenes::Scene;

use super::PairsArgs;
use crate::ui;

/// The images a recall is measured on.
pub(super) struct RecallSets<'a> {
    pub gallery: &'a Gallery,
    pub queries: &'a Gallery,
    pub exclude_same: bool,
    pub scene: Option<&'a Scene>,
}

/// `pairs --recall-gt`: the recall of `retrieved` (named `label`) and of the references
/// that the inputs allow.
pub(super) fn measure(
    args: &PairsArgs,
    gt: &Path,
    sets: &RecallSets<'_>,
    label: &str,
    retrieved: Vec<Vec<usize>>,
) -> Result<RecallTable> {
    match sets.scene {
        Some(scene) => crate::data::check_ground_truth_scene(gt, scene)?,
        // Galleries embedded from a scene record whose frames they hold.
        None => {
            for gallery in [sets.gallery, sets.queries] {
                if let Some(fingerprint) = gallery.scene_fingerprint() {
                    scenes::ground_truth::Origin::check_fingerprint(gt, fingerprint, "the gallery's scene")?;
                }
            }
        }
    }
    let (truth, npy) = crate::data::read_measure_matrix(gt, scenes::Measure::Nso)?;
    let query_names: Vec<&str> = sets.queries.names().iter().map(String::as_str).collect();
    let gallery_names: Vec<&str> = sets.gallery.names().iter().map(String::as_str).collect();
    let listed = gt.join("pairs.csv");
    let frustum = if gt.is_dir() && listed.exists() {
        let frustum = scenes::pairs::ListedPairs::read(gt)
            .and_then(|l| l.frustum_matrix())
            .with_context(|| format!("frustum overlaps of {}", listed.display()))?;
        Some(frustum)
    } else {
        eprintln!("note: {} has no pairs.csv: no frustum-overlap row", gt.display());
        None
    };
    let capture_order =
        match sets.scene.map(|s| localize::recall::capture_order(s, &query_names, &gallery_names)) {
            Some(Some(order)) => Some(order),
            Some(None) => {
                eprintln!("note: not every image is a frame of --scene: no capture-order row");
                None
            }
            None => {
                eprintln!("note: no --scene: no capture-order row");
                None
            }
        };
    let descriptor = match args.recall_imagenet {
        true => Some((
            "ImageNet EfficientNet-Lite0, GeM, cosine (no training)",
            imagenet_scores(args, sets.scene, &query_names, &gallery_names)?,
        )),
        false => None,
    };
    let question = RecallQuestion {
        queries: &query_names,
        gallery: &gallery_names,
        exclude_same: sets.exclude_same,
        threshold: args.recall_threshold,
        at: &args.recall_at,
    };
    let references =
        References { frustum: frustum.as_ref().map(|f| (f, listed.as_path())), capture_order, descriptor };
    Ok(RecallTable::measure(question, (&truth, &npy), label, retrieved, references)?)
}

/// Prints the table (and with --recall-json writes it).
pub(super) fn print(args: &PairsArgs, table: &RecallTable) -> Result<()> {
    println!("{}", report::localization::recall(table, &args.recall_at));
    if let Some(path) = &args.recall_json {
        scenes::atomic::write_bytes_atomic(path, &serde_json::to_vec_pretty(&table.to_json())?)?;
    }
    Ok(())
}

/// The ImageNet descriptor's cosine similarity of every query–gallery pair (row-major), the
/// images read from the scene's frames of those names.
fn imagenet_scores(
    args: &PairsArgs,
    scene: Option<&Scene>,
    queries: &[&str],
    gallery: &[&str],
) -> Result<Vec<f32>> {
    let Some(scene) = scene else {
        return Err(ui::usage("--recall-imagenet reads the frames' images: give --scene"));
    };
    let descriptor = crate::data::imagenet_descriptor(args.descriptor_weights.as_deref())?;
    let bar = ui::spinner("ImageNet descriptors");
    let scores = report::rankers::descriptor_scores(&descriptor, scene, (queries, gallery), args.batch)
        .context("--recall-imagenet")?;
    bar.finish_and_clear();
    Ok(scores)
}
