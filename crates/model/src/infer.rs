//! Inference: embedding image sets in batches, and predicted overlaps for pairs.
use std::path::{Path, PathBuf};

use boxes::{BoxEmbedding, EmbeddingKind, Gallery};
use tch::{Kind, Tensor};

use crate::data::ImageSet;
use crate::error::{ModelError, Result};
use crate::metrics::PairPrediction;
use crate::net::{Embedding, HeadKind, OverlapNet};
use crate::targets::{OverlapTargets, Target};

/// Embeds every image of `images` (evaluation mode, no gradients), `batch` at a time; the
/// result lives on the CPU.
#[must_use]
pub fn embed_images(net: &OverlapNet, images: &ImageSet, batch: usize) -> Embedding {
    let n = images.len() as i64;
    let mut parts = Vec::new();
    tch::no_grad(|| {
        for start in (0..n).step_by(batch.max(1)) {
            let idx: Vec<i64> = (start..(start + batch as i64).min(n)).collect();
            let e = net.forward(&images.batch(&idx, net.device()), false);
            parts.push(match e {
                Embedding::Box { lower, upper } => Embedding::Box {
                    lower: lower.to_device(tch::Device::Cpu),
                    upper: upper.to_device(tch::Device::Cpu),
                },
                Embedding::Vector(v) => Embedding::Vector(v.to_device(tch::Device::Cpu)),
            });
        }
    });
    concat(parts)
}

/// What `net` embeds images as.
pub fn embedding_kind(net: &OverlapNet) -> EmbeddingKind {
    match net.config.head {
        HeadKind::Box { .. } => EmbeddingKind::Box,
        HeadKind::Vector => EmbeddingKind::Vector,
    }
}

/// Images [`embed_gallery`] reads at once, so a big gallery never sits decoded in memory.
pub const GALLERY_CHUNK: usize = 256;

/// Embeds `items` (name, image path) with `net` into a new in-memory gallery stamped with
/// the checkpoint's identity (`model_id`, `created_by`), [`GALLERY_CHUNK`] images at a time,
/// `batch` per forward pass; `done` hears how many images each chunk added.
pub fn embed_gallery(
    net: &OverlapNet,
    model_id: String,
    created_by: String,
    items: &[(String, PathBuf)],
    batch: usize,
    done: &mut dyn FnMut(usize),
) -> Result<Gallery> {
    let mut gallery = Gallery::new(embedding_kind(net), net.config.dim as usize, model_id, created_by)?;
    for chunk in items.chunks(GALLERY_CHUNK) {
        let images = ImageSet::load(chunk, net.config.input, None)?;
        let embedding = embed_images(net, &images, batch);
        for (i, (name, _)) in chunk.iter().enumerate() {
            let (first, second) = embedding.row(i);
            match gallery.kind() {
                EmbeddingKind::Box => gallery.push_box(name, &BoxEmbedding::new(first, second)?)?,
                EmbeddingKind::Vector => gallery.push_vector(name, &first)?,
            }
        }
        done(chunk.len());
    }
    Ok(gallery)
}

/// What [`embed_into`] did to a gallery folder.
#[derive(Debug)]
pub struct GalleryUpdate {
    /// The gallery now in the folder.
    pub gallery: Gallery,
    /// Images embedded now (new ones and `changed`).
    pub embedded: usize,
    /// Images already held whose file changed since, embedded again.
    pub changed: usize,
    /// Images already held and unchanged, kept.
    pub unchanged: usize,
    /// Images already held without a source stamp (an earlier version wrote them), kept
    /// without checking whether their files changed.
    pub unstamped: usize,
}

/// Embeds `items` (name, image path) into the gallery folder `out` with the checkpoint
/// `net` (its `config`, read from `checkpoint`): a new folder gets every image; an existing
/// one (refused when another checkpoint made it) only those it does not hold yet and those
/// whose file changed since. A gallery of a scene's frames records the scene's
/// `fingerprint`. `done` hears how many of `items` are done: first those kept as they are,
/// then each chunk embedded.
pub fn embed_into(
    out: &Path,
    (net, config, checkpoint): (&OverlapNet, &crate::checkpoint::CheckpointConfig, &Path),
    items: Vec<(String, PathBuf)>,
    scene_fingerprint: Option<String>,
    batch: usize,
    done: &mut dyn FnMut(usize),
) -> Result<GalleryUpdate> {
    let existing = match out.join("gallery.json").exists() {
        true => Some(Gallery::read_for(out, &config.model_id())?),
        false => None,
    };
    let pending = boxes::PendingImages::of(existing.as_ref(), items);
    done(pending.unchanged + pending.unstamped);
    let mut new =
        embed_gallery(net, config.model_id(), checkpoint.display().to_string(), &pending.items, batch, done)?;
    if let Some(fingerprint) = scene_fingerprint {
        new.set_scene_fingerprint(fingerprint);
    }
    let (embedded, changed, unchanged, unstamped) =
        (new.len(), pending.changed, pending.unchanged, pending.unstamped);
    // Only a gallery that is kept records what its images were made from.
    pending.stamp(&mut new)?;
    let gallery = Gallery::update(out, &new)?;
    Ok(GalleryUpdate { gallery, embedded, changed, unchanged, unstamped })
}

/// The box of one image (an error for a vector model: enclosure and concentration need boxes).
pub fn embed_box(net: &OverlapNet, image: &Path) -> Result<BoxEmbedding> {
    let name = image.display().to_string();
    let images = ImageSet::load(&[(name, image.to_owned())], net.config.input, None)?;
    let embedding = embed_images(net, &images, 1);
    let (lower, upper) = embedding.row(0);
    if upper.is_empty() {
        return Err(ModelError::NotABoxModel);
    }
    Ok(BoxEmbedding::new(lower, upper)?)
}

fn concat(parts: Vec<Embedding>) -> Embedding {
    match parts.first() {
        Some(Embedding::Box { .. }) => {
            let (mut lo, mut hi) = (Vec::new(), Vec::new());
            for p in parts {
                if let Embedding::Box { lower, upper } = p {
                    lo.push(lower);
                    hi.push(upper);
                }
            }
            Embedding::Box { lower: Tensor::cat(&lo, 0), upper: Tensor::cat(&hi, 0) }
        }
        _ => Embedding::Vector(Tensor::cat(
            &parts
                .into_iter()
                .filter_map(|p| match p {
                    Embedding::Vector(v) => Some(v),
                    Embedding::Box { .. } => None,
                })
                .collect::<Vec<_>>(),
            0,
        )),
    }
}

/// The predicted overlaps of every query with every gallery image, row-major
/// `[query][gallery]`: (O(q→g), O(g→q)), as a retrieval ranks by them. `images` holds the
/// `queries` first, then the gallery. The blocks are computed a few queries at a time, so
/// that memory stays at 64 × gallery × D however many queries there are.
pub fn query_gallery_overlaps(
    net: &OverlapNet,
    images: &ImageSet,
    queries: usize,
    batch: usize,
) -> Result<(Vec<f32>, Vec<f32>)> {
    const QUERY_CHUNK: i64 = 64;
    let embedding = embed_images(net, images, batch);
    let (nq, n) = (queries as i64, images.len() as i64);
    let block = |t: Tensor| -> Result<Vec<f32>> {
        Ok(Vec::<f32>::try_from(t.to_kind(Kind::Float).contiguous().flatten(0, -1))?)
    };
    let head = &net.config.head;
    let (mut forward, mut backward) = (Vec::new(), Vec::new());
    for start in (0..nq).step_by(QUERY_CHUNK as usize) {
        let chunk = start..(start + QUERY_CHUNK).min(nq);
        forward.extend(block(embedding.overlap_between(head, chunk.clone(), nq..n))?);
        backward.extend(block(embedding.overlap_between(head, nq..n, chunk).transpose(0, 1))?);
    }
    Ok((forward, backward))
}

/// Predicted overlaps (a→b), (b→a) for index pairs into an embedded set.
#[must_use]
pub fn predict_pairs(embedding: &Embedding, head: &HeadKind, pairs: &[(usize, usize)]) -> Vec<[f32; 2]> {
    if pairs.is_empty() {
        return Vec::new();
    }
    let a = Tensor::from_slice(&pairs.iter().map(|p| p.0 as i64).collect::<Vec<_>>());
    let b = Tensor::from_slice(&pairs.iter().map(|p| p.1 as i64).collect::<Vec<_>>());
    let (ab, ba) = tch::no_grad(|| match (embedding, head) {
        (Embedding::Box { lower, upper }, HeadKind::Box { volume }) => {
            let ea = (lower.index_select(0, &a), upper.index_select(0, &a));
            let eb = (lower.index_select(0, &b), upper.index_select(0, &b));
            (volume.nbo((&ea.0, &ea.1), (&eb.0, &eb.1)), volume.nbo((&eb.0, &eb.1), (&ea.0, &ea.1)))
        }
        (Embedding::Vector(v), _) => {
            let d = (v.index_select(0, &a) - v.index_select(0, &b))
                .square()
                .sum_dim_intlist(-1, false, Kind::Float)
                .sqrt();
            let o = crate::algebra::overlap_from_distance(&d);
            (o.shallow_clone(), o)
        }
        (Embedding::Box { .. }, HeadKind::Vector) => unreachable!("a vector head makes vectors"),
    });
    #[allow(clippy::expect_used, reason = "1-D float tensors made above")]
    let ab = Vec::<f32>::try_from(ab.to_kind(Kind::Float)).expect("a float vector");
    #[allow(clippy::expect_used, reason = "1-D float tensors made above")]
    let ba = Vec::<f32>::try_from(ba.to_kind(Kind::Float)).expect("a float vector");
    ab.into_iter().zip(ba).map(|(x, y)| [x, y]).collect()
}

/// Pairs with their true values and the network's predictions, ready for
/// [`crate::metrics::Metrics::of`].
#[must_use]
pub fn evaluate_pairs(
    net: &OverlapNet,
    images: &ImageSet,
    pairs: &[(usize, usize, [f32; 2])],
    batch: usize,
) -> Vec<PairPrediction> {
    pair_predictions(&embed_images(net, images, batch), &net.config.head, pairs)
}

/// [`evaluate_pairs`] of `pairs` of frames of `scene` (indices into its frames): only the
/// frames of the pairs are decoded (cached in `cache`) and embedded.
pub fn evaluate_scene_pairs(
    net: &OverlapNet,
    scene: &scenes::Scene,
    pairs: &[(usize, usize, [f32; 2])],
    cache: &Path,
    batch: usize,
) -> Result<Vec<PairPrediction>> {
    let used = scenes::ground_truth::frames_of(&pairs.iter().map(|p| (p.0, p.1)).collect::<Vec<_>>());
    let slot: std::collections::HashMap<usize, usize> =
        used.iter().enumerate().map(|(k, &i)| (i, k)).collect();
    let names: Vec<String> = used.iter().map(|&i| scene.frames[i].name.clone()).collect();
    let images = ImageSet::load_frames(scene, &names, net.config.input, Some(cache))?;
    let local: Vec<_> = pairs.iter().map(|&(a, b, truth)| (slot[&a], slot[&b], truth)).collect();
    Ok(evaluate_pairs(net, &images, &local, batch))
}

/// [`evaluate_pairs`] for images already embedded.
#[must_use]
pub fn pair_predictions(
    embedding: &Embedding,
    head: &HeadKind,
    pairs: &[(usize, usize, [f32; 2])],
) -> Vec<PairPrediction> {
    let index: Vec<(usize, usize)> = pairs.iter().map(|p| (p.0, p.1)).collect();
    predict_pairs(embedding, head, &index)
        .into_iter()
        .zip(pairs)
        .map(|(predicted, p)| PairPrediction { truth: p.2, predicted })
        .collect()
}

/// [`crate::metrics::top1_retrieval`] of `embedding` (the frames of `targets`, in order) on
/// the NSO of `targets`, for the frames `queries`: every pair known both ways is predicted.
#[must_use]
pub fn retrieval_quality(
    embedding: &Embedding,
    head: &HeadKind,
    targets: &OverlapTargets,
    queries: &[usize],
) -> crate::metrics::Top1 {
    let n = targets.len();
    let known: Vec<(usize, usize)> = (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .filter(|&(i, j)| {
            targets.value(Target::Nso, i, j).is_finite() && targets.value(Target::Nso, j, i).is_finite()
        })
        .collect();
    let mut predicted = vec![f32::NAN; n * n];
    for (&(i, j), [ab, ba]) in known.iter().zip(predict_pairs(embedding, head, &known)) {
        predicted[i * n + j] = ab;
        predicted[j * n + i] = ba;
    }
    crate::metrics::top1_retrieval(n, targets.matrix(Target::Nso), &predicted, queries.iter().copied())
}
