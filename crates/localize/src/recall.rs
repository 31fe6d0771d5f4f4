//! The recall of a retrieval beside reference rankings on the same queries (`pairs
//! --recall-gt`): the frustum overlap of the true poses, capture order, an off-the-shelf
//! descriptor, random, and the ground truth itself.

use std::path::{Path, PathBuf};

use scenes::pairs::OverlapMatrix;
use scenes::retrieval::{recall_at, relevant_images, symmetric_overlaps};
use serde::Serialize;

use crate::retrieval::{random_order, ranked_by_score, ranked_by_time};
use crate::Result;

/// Seed of the `random` row.
pub const RANDOM_SEED: u64 = 0;

/// What the reference rows are measured from, beside the ground truth.
#[derive(Debug)]
pub struct References<'a> {
    /// The frustum overlaps of the true poses (an `overlap` output's pairs.csv) and the file.
    pub frustum: Option<(&'a OverlapMatrix, &'a Path)>,
    /// The capture-order positions of the queries and of the gallery images.
    pub capture_order: Option<(Vec<usize>, Vec<usize>)>,
    /// An off-the-shelf descriptor's name and its query × gallery scores (row-major).
    pub descriptor: Option<(&'a str, Vec<f32>)>,
}

/// The capture-order positions (index in `scene`) of the queries and the gallery images, for
/// [`References::capture_order`]; None when one is not a frame of the scene.
pub fn capture_order(
    scene: &scenes::Scene,
    queries: &[&str],
    gallery: &[&str],
) -> Option<(Vec<usize>, Vec<usize>)> {
    let at: std::collections::HashMap<&str, usize> =
        scene.frames.iter().enumerate().map(|(i, f)| (f.name.as_str(), i)).collect();
    let positions = |names: &[&str]| names.iter().map(|n| at.get(n).copied()).collect::<Option<Vec<_>>>();
    Some((positions(queries)?, positions(gallery)?))
}

/// One row: (N, recall at N) for each N asked.
#[derive(Debug, Serialize)]
pub struct RecallRow {
    pub method: String,
    pub recall: Vec<(usize, Option<f64>)>,
}

/// The recall of a retrieval and of the reference rankings on the same queries.
#[derive(Debug)]
pub struct RecallTable {
    /// The ground truth's file.
    pub truth: PathBuf,
    pub threshold: f32,
    pub queries: usize,
    pub gallery: usize,
    /// True best images per query.
    pub relevant: Vec<usize>,
    pub rows: Vec<RecallRow>,
}

/// The images and the question of a recall table.
#[derive(Debug, Clone, Copy)]
pub struct RecallQuestion<'a> {
    pub queries: &'a [&'a str],
    pub gallery: &'a [&'a str],
    /// The gallery is the queries themselves: each query leaves itself out.
    pub exclude_same: bool,
    /// A query's true best images: NSO_sym at least this.
    pub threshold: f32,
    /// Recall at each of these N.
    pub at: &'a [usize],
}

impl RecallTable {
    /// The recall of `retrieved` (gallery indices per query, best first; named `label`) and
    /// of every reference that `references` allows, against the true NSO_sym of `truth`
    /// (read from `truth_file`).
    pub fn measure(
        question: RecallQuestion<'_>,
        (truth, truth_file): (&OverlapMatrix, &Path),
        label: &str,
        retrieved: Vec<Vec<usize>>,
        references: References<'_>,
    ) -> Result<Self> {
        let RecallQuestion { queries, gallery, exclude_same, threshold, at } = question;
        let relevant = relevant_images(truth, truth_file, queries, gallery, threshold)?;
        // Every reference ranks the whole gallery; a gallery against itself leaves the query out.
        let without_self = |q: usize, order: Vec<usize>| -> Vec<usize> {
            order.into_iter().filter(|&g| !(exclude_same && g == q)).collect()
        };
        let by_scores = |rows: Vec<Vec<f32>>| -> Vec<Vec<usize>> {
            rows.iter().enumerate().map(|(q, row)| without_self(q, ranked_by_score(row))).collect()
        };
        let mut rankings: Vec<(String, Vec<Vec<usize>>)> = vec![(label.to_owned(), retrieved)];
        if let Some((frustum, file)) = references.frustum {
            let overlaps = symmetric_overlaps(frustum, file, queries, gallery)?;
            rankings.push(("frustum overlap of the true poses (oracle)".into(), by_scores(overlaps)));
        }
        if let Some((query_at, gallery_at)) = &references.capture_order {
            let ranked =
                query_at.iter().enumerate().map(|(q, &at)| without_self(q, ranked_by_time(at, gallery_at)));
            rankings.push(("nearest in capture order (time oracle)".into(), ranked.collect()));
        }
        if let Some((name, scores)) = &references.descriptor {
            let rows = scores.chunks(gallery.len().max(1)).map(<[f32]>::to_vec).collect();
            rankings.push(((*name).to_owned(), by_scores(rows)));
        }
        let random = (0..queries.len())
            .map(|q| without_self(q, random_order(gallery.len(), RANDOM_SEED, q as u64)))
            .collect();
        rankings.push((format!("random (seed {RANDOM_SEED})"), random));
        let truth_rows = symmetric_overlaps(truth, truth_file, queries, gallery)?;
        rankings.push(("NSO_sym itself (the ceiling)".into(), by_scores(truth_rows)));
        let rows = rankings
            .into_iter()
            .map(|(method, ranked)| RecallRow {
                method,
                recall: at
                    .iter()
                    .map(|&n| {
                        let r = recall_at(&ranked, &relevant, n);
                        (r.n, r.recall)
                    })
                    .collect(),
            })
            .collect();
        Ok(Self {
            truth: truth_file.to_owned(),
            threshold,
            queries: queries.len(),
            gallery: gallery.len(),
            relevant: relevant.iter().map(Vec::len).collect(),
            rows,
        })
    }

    /// The queries that have any true best image.
    pub fn queries_with_true_best(&self) -> usize {
        self.relevant.iter().filter(|&&n| n > 0).count()
    }

    /// The median number of true best images over the queries that have any.
    pub fn median_true_best(&self) -> usize {
        let mut counts: Vec<usize> = self.relevant.iter().copied().filter(|&n| n > 0).collect();
        counts.sort_unstable();
        counts.get(counts.len() / 2).copied().unwrap_or(0)
    }

    /// The table as `pairs --recall-json` writes it.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "ground_truth": self.truth,
            "threshold": self.threshold,
            "queries": self.queries,
            "queries_with_true_best": self.queries_with_true_best(),
            "gallery": self.gallery,
            "true_best_per_query": self.relevant,
            "rows": self.rows,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn matrix(names: &[&str], values: &[f32]) -> OverlapMatrix {
        let mut m = OverlapMatrix::new(names.iter().map(|n| (*n).to_owned()).collect());
        let n = names.len();
        for (i, &v) in values.iter().enumerate() {
            m.set(i / n, i % n, v);
        }
        m
    }

    #[test]
    fn a_perfect_retrieval_reaches_the_ceiling_and_the_rows_follow_the_references() {
        // Queries q0, q1; gallery g0, g1, g2. q0's true best is g1, q1's is g2.
        let names = ["q0", "q1", "g0", "g1", "g2"];
        #[rustfmt::skip]
        let truth = matrix(&names, &[
            1.0, 0.0, 0.1, 0.9, 0.0,
            0.0, 1.0, 0.0, 0.1, 0.8,
            0.1, 0.0, 1.0, 0.0, 0.0,
            0.9, 0.1, 0.0, 1.0, 0.0,
            0.0, 0.8, 0.0, 0.0, 1.0,
        ]);
        let question = RecallQuestion {
            queries: &["q0", "q1"],
            gallery: &["g0", "g1", "g2"],
            exclude_same: false,
            threshold: 0.5,
            at: &[1, 3],
        };
        let references = References {
            frustum: None,
            capture_order: Some((vec![0, 1], vec![2, 3, 4])),
            descriptor: Some(("backwards", vec![1.0, 0.5, 0.0, 1.0, 0.5, 0.0])),
        };
        let table = RecallTable::measure(
            question,
            (&truth, Path::new("nso.npy")),
            "boxes",
            vec![vec![1, 0, 2], vec![2, 1, 0]],
            references,
        )
        .unwrap();
        let methods: Vec<&str> = table.rows.iter().map(|r| r.method.as_str()).collect();
        assert_eq!(
            methods,
            [
                "boxes",
                "nearest in capture order (time oracle)",
                "backwards",
                "random (seed 0)",
                "NSO_sym itself (the ceiling)"
            ]
        );
        assert_eq!(table.rows[0].recall, vec![(1, Some(1.0)), (3, Some(1.0))]);
        // The descriptor ranks g0 first for both: recall@1 0, recall@3 1.
        assert_eq!(table.rows[2].recall, vec![(1, Some(0.0)), (3, Some(1.0))]);
        assert_eq!(table.rows[4].recall[0], (1, Some(1.0)));
        assert_eq!((table.queries_with_true_best(), table.median_true_best()), (2, 1));
        assert_eq!(table.to_json()["true_best_per_query"], serde_json::json!([1, 1]));
    }
}
