//! `pairs --recall-gt`: the recall of a retrieval beside reference rankings on the same
//! queries (the frustum overlap of the true poses, capture order, random, an off-the-shelf
//! ImageNet descriptor, the ground truth itself).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use boxes::Gallery;
use scenes::retrieval::{recall_at, relevant_images, symmetric_overlaps, Recall};
use scenes::Scene;

use super::{PairsArgs, RANDOM_SEED};
use crate::ui;

/// The images a recall is measured on.
pub(super) struct RecallSets<'a> {
    pub gallery: &'a Gallery,
    pub queries: &'a Gallery,
    pub exclude_same: bool,
    pub scene: Option<&'a Scene>,
}

/// One row of the recall table.
#[derive(Debug, serde::Serialize)]
struct RecallRow {
    method: String,
    /// (N, recall at N) for each --recall-at.
    recall: Vec<(usize, Option<f64>)>,
}

/// The recall of a retrieval and of the reference rankings on the same queries.
pub(super) struct RecallTable {
    truth: PathBuf,
    queries: usize,
    gallery: usize,
    /// True best images per query.
    relevant: Vec<usize>,
    rows: Vec<RecallRow>,
}

impl RecallTable {
    pub(super) fn measure(
        args: &PairsArgs,
        gt: &Path,
        sets: &RecallSets<'_>,
        label: &str,
        retrieved: Vec<Vec<usize>>,
    ) -> Result<Self> {
        match sets.scene {
            Some(scene) => crate::data::check_ground_truth_scene(gt, scene)?,
            // Galleries embedded from a scene record whose frames they hold.
            None => {
                for gallery in [sets.gallery, sets.queries] {
                    if let Some(fingerprint) = gallery.scene_fingerprint() {
                        scenes::ground_truth::Origin::check_fingerprint(
                            gt,
                            fingerprint,
                            "the gallery's scene",
                        )?;
                    }
                }
            }
        }
        let (truth, npy) = crate::data::read_overlap_matrix(gt)?;
        let query_names: Vec<&str> = sets.queries.names().iter().map(String::as_str).collect();
        let gallery_names: Vec<&str> = sets.gallery.names().iter().map(String::as_str).collect();
        let relevant = relevant_images(&truth, &npy, &query_names, &gallery_names, args.recall_threshold)?;
        // Every reference ranks the whole gallery; a gallery against itself leaves the query out.
        let without_self = |q: usize, order: Vec<usize>| -> Vec<usize> {
            order.into_iter().filter(|&g| !(sets.exclude_same && g == q)).collect()
        };
        let by_scores = |rows: Vec<Vec<f32>>| -> Vec<Vec<usize>> {
            rows.iter()
                .enumerate()
                .map(|(q, row)| without_self(q, localize::retrieval::ranked_by_score(row)))
                .collect()
        };
        let mut rankings: Vec<(String, Vec<Vec<usize>>)> = vec![(label.to_owned(), retrieved)];
        let listed = gt.join("pairs.csv");
        if gt.is_dir() && listed.exists() {
            let frustum = scenes::pairs::ListedPairs::read(gt)
                .and_then(|l| l.frustum_matrix())
                .with_context(|| format!("frustum overlaps of {}", listed.display()))?;
            let overlaps = symmetric_overlaps(&frustum, &listed, &query_names, &gallery_names)?;
            rankings.push(("frustum overlap of the true poses (oracle)".into(), by_scores(overlaps)));
        } else {
            eprintln!("note: {} has no pairs.csv: no frustum-overlap row", gt.display());
        }
        match sets.scene.map(|s| capture_order(s, &query_names, &gallery_names)) {
            Some(Some((query_at, gallery_at))) => rankings.push((
                "nearest in capture order (time oracle)".into(),
                query_at
                    .iter()
                    .enumerate()
                    .map(|(q, &at)| without_self(q, localize::retrieval::ranked_by_time(at, &gallery_at)))
                    .collect(),
            )),
            Some(None) => eprintln!("note: not every image is a frame of --scene: no capture-order row"),
            None => eprintln!("note: no --scene: no capture-order row"),
        }
        if args.recall_imagenet {
            let scores = imagenet_scores(args, sets.scene, &query_names, &gallery_names)?;
            let rows = scores.chunks(gallery_names.len()).map(<[f32]>::to_vec).collect();
            rankings.push(("ImageNet EfficientNet-Lite0, GeM, cosine (no training)".into(), by_scores(rows)));
        }
        rankings.push((
            format!("random (seed {RANDOM_SEED})"),
            (0..query_names.len())
                .map(|q| {
                    without_self(
                        q,
                        localize::retrieval::random_order(gallery_names.len(), RANDOM_SEED, q as u64),
                    )
                })
                .collect(),
        ));
        let truth_rows = symmetric_overlaps(&truth, &npy, &query_names, &gallery_names)?;
        rankings.push(("NSO_sym itself (the ceiling)".into(), by_scores(truth_rows)));
        let rows = rankings
            .into_iter()
            .map(|(method, ranked)| RecallRow {
                method,
                recall: args
                    .recall_at
                    .iter()
                    .map(|&n| {
                        let r: Recall = recall_at(&ranked, &relevant, n);
                        (r.n, r.recall)
                    })
                    .collect(),
            })
            .collect();
        Ok(Self {
            truth: npy,
            queries: query_names.len(),
            gallery: gallery_names.len(),
            relevant: relevant.iter().map(Vec::len).collect(),
            rows,
        })
    }

    /// Prints the table (and with --recall-json writes it).
    pub(super) fn print(&self, args: &PairsArgs) -> Result<()> {
        let mut counts: Vec<usize> = self.relevant.iter().copied().filter(|&n| n > 0).collect();
        counts.sort_unstable();
        println!(
            "recall of each query's true best images (NSO_sym ≥ {} in {}): {} of {} queries have any, median \
             {} of {} gallery images",
            args.recall_threshold,
            self.truth.display(),
            counts.len(),
            self.queries,
            counts.get(counts.len() / 2).copied().unwrap_or(0),
            self.gallery
        );
        let mut header = vec!["retrieval".to_owned()];
        header.extend(args.recall_at.iter().map(|n| format!("recall@{n}")));
        let mut table = ui::table(header);
        for row in &self.rows {
            let mut cells = vec![row.method.clone()];
            cells.extend(
                row.recall.iter().map(|(_, r)| r.map_or("–".into(), |v| format!("{:.1}%", 100.0 * v))),
            );
            table.add_row(cells);
        }
        println!("{table}");
        if let Some(path) = &args.recall_json {
            let json = serde_json::json!({
                "ground_truth": self.truth,
                "threshold": args.recall_threshold,
                "queries": self.queries,
                "queries_with_true_best": counts.len(),
                "gallery": self.gallery,
                "true_best_per_query": self.relevant,
                "rows": self.rows,
            });
            scenes::atomic::write_bytes_atomic(path, &serde_json::to_vec_pretty(&json)?)?;
        }
        Ok(())
    }
}

/// The capture-order positions (index in the scene) of the queries and the gallery images,
/// or None when one is not a frame of the scene.
fn capture_order(scene: &Scene, queries: &[&str], gallery: &[&str]) -> Option<(Vec<usize>, Vec<usize>)> {
    let at: HashMap<&str, usize> =
        scene.frames.iter().enumerate().map(|(i, f)| (f.name.as_str(), i)).collect();
    let positions = |names: &[&str]| names.iter().map(|n| at.get(n).copied()).collect::<Option<Vec<_>>>();
    Some((positions(queries)?, positions(gallery)?))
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
    let images: HashMap<&str, &Path> =
        scene.frames.iter().map(|f| (f.name.as_str(), f.image.as_path())).collect();
    let items = queries
        .iter()
        .chain(gallery)
        .map(|&n| match images.get(n) {
            Some(path) => Ok((n.to_owned(), path.to_path_buf())),
            None => bail!("--recall-imagenet: image {n} is not a frame of {}", scene.root.display()),
        })
        .collect::<Result<Vec<(String, PathBuf)>>>()?;
    let descriptor = crate::data::imagenet_descriptor(args.descriptor_weights.as_deref())?;
    let bar = ui::spinner("ImageNet descriptors");
    let set = model::data::ImageSet::load(&items, model::descriptor::INPUT, None)?;
    let scores = descriptor.query_gallery_scores(&set, queries.len(), args.batch)?;
    bar.finish_and_clear();
    Ok(scores)
}
