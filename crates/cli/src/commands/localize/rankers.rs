//! The retrieval methods that need more than the scene: the true NSO of an `overlap
//! --against` output, and a model's predicted overlaps.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Result};
use localize::protocol::{Frames, Ranker};

use crate::ui;

/// The true NSO of every query–gallery pair from an `overlap --against` output.
pub(super) fn nso_ranker(gt: &Path, measure: scenes::Measure, frames: &Frames<'_>) -> Result<Ranker> {
    let (matrix, npy) = crate::data::read_measure_matrix(gt, measure)?;
    let gallery: Vec<&str> =
        (0..frames.gallery.len()).map(|g| frames.gallery_frame(g).name.as_str()).collect();
    let (mut forward, mut backward) = (Vec::new(), Vec::new());
    for query in &frames.queries {
        let name = &query.name;
        let Some(overlaps) = matrix.overlaps_with(name, &gallery) else {
            bail!(
                "{}: query frame {name} is not in this ground truth; make it with \
                 `boxoverlap overlap --split <queries> --against <gallery>`",
                npy.display()
            );
        };
        if overlaps.iter().all(|o| o[0].is_nan() || o[1].is_nan()) {
            bail!("{}: no overlap of query frame {name} with any gallery frame", npy.display());
        }
        forward.extend(overlaps.iter().map(|o| o[0]));
        backward.extend(overlaps.iter().map(|o| o[1]));
    }
    Ok(Ranker::Overlaps { forward, backward, directional: true, seconds_per_query: 0.0 })
}

/// The queries' images, then the gallery's, decoded at `input` (cached in OUT/cache).
fn query_and_gallery_images(
    frames: &Frames<'_>,
    input: [i64; 2],
    out: &Path,
) -> Result<model::data::ImageSet> {
    let gallery = frames.gallery.iter().map(|&i| &frames.scene.frames[i]);
    let names: Vec<(String, PathBuf)> = frames
        .queries
        .iter()
        .map(|q| (q.name.clone(), q.image.clone()))
        .chain(gallery.map(|f| (f.name.clone(), f.image.clone())))
        .collect();
    let bar = ui::spinner("images");
    let images = model::data::ImageSet::load(&names, input, Some(&out.join("cache")))?;
    bar.finish_and_clear();
    Ok(images)
}

/// The cosine similarity of the ImageNet descriptors ([`model::descriptor`]) of every
/// query–gallery pair, the same score both ways.
pub(super) fn descriptor_ranker(weights: Option<&Path>, frames: &Frames<'_>, out: &Path) -> Result<Ranker> {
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

/// Embeds queries and gallery with a checkpoint and predicts every query–gallery overlap.
pub(super) fn model_ranker(checkpoint: &Path, frames: &Frames<'_>, out: &Path) -> Result<Ranker> {
    let (net, _) = crate::data::load_model(checkpoint)?;
    let images = query_and_gallery_images(frames, net.config.input, out)?;
    let bar = ui::spinner(&format!("embed {}", checkpoint.display()));
    let started = Instant::now();
    let embedding = model::infer::embed_images(&net, &images, 32);
    let seconds_per_image = started.elapsed().as_secs_f64() / images.len() as f64;
    let (nq, n) = (frames.queries.len() as i64, images.len() as i64);
    let block = |t: tch::Tensor| -> Result<Vec<f32>> {
        Ok(Vec::<f32>::try_from(t.to_kind(tch::Kind::Float).contiguous().flatten(0, -1))?)
    };
    // Only the query × gallery blocks, a few queries at a time, so that memory stays at
    // QUERY_CHUNK × gallery × D however many queries there are.
    const QUERY_CHUNK: i64 = 64;
    let head = &net.config.head;
    let (mut forward, mut backward) = (Vec::new(), Vec::new());
    for start in (0..nq).step_by(QUERY_CHUNK as usize) {
        let chunk = start..(start + QUERY_CHUNK).min(nq);
        forward.extend(block(embedding.overlap_between(head, chunk.clone(), nq..n))?);
        backward.extend(block(embedding.overlap_between(head, nq..n, chunk).transpose(0, 1))?);
    }
    bar.finish_and_clear();
    let directional = matches!(net.config.head, model::HeadKind::Box { .. });
    Ok(Ranker::Overlaps { forward, backward, directional, seconds_per_query: seconds_per_image })
}
