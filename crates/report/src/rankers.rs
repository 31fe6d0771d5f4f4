//! The localization rankers that need a network: a trained checkpoint's predicted overlaps
//! and the off-the-shelf ImageNet descriptor's similarity, for every query–gallery pair of a
//! [`Frames`] selection ([`localize::protocol`] ranks by them; it needs no libtorch).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use localize::protocol::{Frames, Ranker};
use model::descriptor::GlobalDescriptor;

/// Why a ranker could not be built.
#[derive(Debug, thiserror::Error)]
pub enum RankerError {
    /// The checkpoint could not be loaded.
    #[error("model {}", path.display())]
    Checkpoint {
        path: PathBuf,
        #[source]
        source: model::ModelError,
    },
    /// A name that is no frame of the scene whose images were asked for.
    #[error("image {name} is not a frame of {}", scene.display())]
    NotAFrame { name: String, scene: PathBuf },
    /// Reading the images or running the network failed.
    #[error(transparent)]
    Model(#[from] model::ModelError),
}

/// Images per forward pass.
const BATCH: usize = 32;

/// The queries' images, then the gallery's, decoded at `input` (cached in `cache`).
fn query_and_gallery_images(
    frames: &Frames<'_>,
    input: [i64; 2],
    cache: &Path,
) -> model::Result<model::data::ImageSet> {
    model::data::ImageSet::load(&frames.query_then_gallery_images(), input, Some(cache))
}

/// The cosine similarity of `descriptor`'s global descriptors ([`model::descriptor`]) of every
/// query–gallery pair, the same score both ways.
pub fn descriptor_ranker(
    descriptor: &GlobalDescriptor,
    frames: &Frames<'_>,
    cache: &Path,
) -> Result<Ranker, RankerError> {
    let images = query_and_gallery_images(frames, model::descriptor::INPUT, cache)?;
    let started = Instant::now();
    let scores = descriptor.query_gallery_scores(&images, frames.queries.len(), BATCH)?;
    let seconds_per_image = started.elapsed().as_secs_f64() / images.len() as f64;
    Ok(Ranker::Overlaps {
        forward: scores.clone(),
        backward: scores,
        directional: false,
        seconds_per_query: seconds_per_image,
    })
}

/// Every query–gallery overlap the checkpoint at `checkpoint` predicts
/// ([`model::infer::query_gallery_overlaps`]); directional for box models.
pub fn model_ranker(checkpoint: &Path, frames: &Frames<'_>, cache: &Path) -> Result<Ranker, RankerError> {
    let (net, _) = model::checkpoint::load(checkpoint, tch::Device::cuda_if_available())
        .map_err(|source| RankerError::Checkpoint { path: checkpoint.to_owned(), source })?;
    let images = query_and_gallery_images(frames, net.config.input, cache)?;
    let started = Instant::now();
    let (forward, backward) =
        model::infer::query_gallery_overlaps(&net, &images, frames.queries.len(), BATCH)?;
    let seconds_per_image = started.elapsed().as_secs_f64() / images.len() as f64;
    let directional = matches!(net.config.head, model::HeadKind::Box { .. });
    Ok(Ranker::Overlaps { forward, backward, directional, seconds_per_query: seconds_per_image })
}

/// `descriptor`'s cosine similarity of every pair of the named frames of `scene`, the
/// queries' rows by the gallery's columns, row-major (images decoded anew, not cached).
pub fn descriptor_scores(
    descriptor: &GlobalDescriptor,
    scene: &scenes::Scene,
    (queries, gallery): (&[&str], &[&str]),
    batch: usize,
) -> Result<Vec<f32>, RankerError> {
    let images: HashMap<&str, &Path> =
        scene.frames.iter().map(|f| (f.name.as_str(), f.image.as_path())).collect();
    let items = queries
        .iter()
        .chain(gallery)
        .map(|&n| match images.get(n) {
            Some(path) => Ok((n.to_owned(), path.to_path_buf())),
            None => Err(RankerError::NotAFrame { name: n.to_owned(), scene: scene.root.clone() }),
        })
        .collect::<Result<Vec<(String, PathBuf)>, _>>()?;
    let set = model::data::ImageSet::load(&items, model::descriptor::INPUT, None)?;
    Ok(descriptor.query_gallery_scores(&set, queries.len(), batch)?)
}
