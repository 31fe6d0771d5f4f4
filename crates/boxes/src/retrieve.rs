//! Top-k retrieval over a gallery of either kind: boxes through the exact [`GalleryIndex`],
//! vectors (the paper's baseline) by their overlap score, for every query at once.

use rayon::prelude::*;

use crate::error::{BoxesError, Result};
use crate::gallery::{EmbeddingKind, Gallery};
use crate::index::{Hit, Ranking};

/// The vector baseline's predicted overlap max(0, 1 − ‖a − b‖): what the vector head is
/// trained to output (`model::algebra::overlap_from_distance` on tensors), the same both ways.
#[must_use]
pub fn vector_overlap(a: &[f32], b: &[f32]) -> f32 {
    let squared: f32 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
    (1.0 - squared.sqrt()).max(0.0)
}

impl Gallery {
    /// The top `k` images of this gallery for every image of `queries` (embedded by the same
    /// checkpoint), best first: score descending, gallery order for ties. With
    /// `exclude_same` the queries are this gallery (query i is image i, as SfM pair
    /// selection asks) and each is left out of its own results.
    ///
    /// Boxes are ranked by `ranking` through the exact index. Vectors have one symmetric
    /// score, [`vector_overlap`], so only [`Ranking::Symmetric`] applies to them; its hits
    /// carry that score as enclosure and concentration too.
    pub fn top_k_each(
        &self,
        queries: &Gallery,
        k: usize,
        ranking: Ranking,
        exclude_same: bool,
    ) -> Result<Vec<Vec<Hit>>> {
        if k == 0 {
            return Err(BoxesError::ZeroK);
        }
        if queries.kind() != self.kind() {
            let name = |kind: EmbeddingKind| format!("{kind:?}").to_lowercase();
            return Err(BoxesError::WrongKind { expected: name(self.kind()), found: name(queries.kind()) });
        }
        if queries.dim() != self.dim() {
            return Err(BoxesError::DimensionMismatch { expected: self.dim(), got: queries.dim() });
        }
        match self.kind() {
            EmbeddingKind::Box => {
                let boxes: Vec<_> = (0..queries.len()).map(|i| queries.box_at(i)).collect::<Result<_>>()?;
                self.index()?.top_k_each(&boxes, k, ranking, exclude_same)
            }
            EmbeddingKind::Vector => {
                if ranking != Ranking::Symmetric {
                    return Err(BoxesError::InvalidParameter(format!(
                        "a vector gallery has one symmetric score, max(0, 1 − ‖f_q − f_g‖); ranking by \
                         {ranking:?} needs the enclosure and concentration of a box gallery"
                    )));
                }
                (0..queries.len())
                    .into_par_iter()
                    .map(|q| self.vector_top_k(queries, q, k, exclude_same))
                    .collect()
            }
        }
    }

    /// A flat scan: vector overlaps are not bounded by any index here.
    fn vector_top_k(&self, queries: &Gallery, q: usize, k: usize, exclude_same: bool) -> Result<Vec<Hit>> {
        let query = queries.vector_at(q)?;
        let mut scored = Vec::with_capacity(self.len());
        for g in (0..self.len()).filter(|&g| !(exclude_same && g == q)) {
            scored.push((vector_overlap(query, self.vector_at(g)?), g));
        }
        let order = |a: &(f32, usize), b: &(f32, usize)| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1));
        if scored.len() > k {
            scored.select_nth_unstable_by(k - 1, order);
            scored.truncate(k);
        }
        scored.sort_unstable_by(order);
        Ok(scored
            .into_iter()
            .map(|(score, index)| Hit { index, enclosure: score, concentration: score, score })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algebra::BoxEmbedding;

    fn vectors(rows: &[[f32; 2]]) -> Gallery {
        let mut g = Gallery::new(EmbeddingKind::Vector, 2, "ck", "test").unwrap();
        for (i, r) in rows.iter().enumerate() {
            g.push_vector(&format!("v{i}"), r).unwrap();
        }
        g
    }

    #[test]
    fn vector_overlap_is_one_minus_the_distance_clamped_at_zero() {
        assert_eq!(vector_overlap(&[0.0, 0.0], &[0.3, 0.4]), 0.5);
        assert_eq!(vector_overlap(&[0.3, 0.4], &[0.0, 0.0]), 0.5);
        assert_eq!(vector_overlap(&[1.0, 1.0], &[1.0, 1.0]), 1.0);
        assert_eq!(vector_overlap(&[0.0, 0.0], &[3.0, 4.0]), 0.0);
    }

    #[test]
    fn vectors_rank_by_overlap_with_ties_in_gallery_order() {
        // Distances from (0, 0): 0.5, 0.1, 0.5, 2.0, 0.2.
        let gallery = vectors(&[[0.3, 0.4], [0.1, 0.0], [0.0, 0.5], [2.0, 0.0], [0.0, 0.2]]);
        let queries = vectors(&[[0.0, 0.0]]);
        let hits = gallery.top_k_each(&queries, 4, Ranking::Symmetric, false).unwrap();
        let order: Vec<usize> = hits[0].iter().map(|h| h.index).collect();
        assert_eq!(order, [1, 4, 0, 2]);
        assert!((hits[0][0].score - 0.9).abs() < 1e-6);
        assert_eq!(hits[0][0].enclosure, hits[0][0].score);
        assert_eq!(hits[0][0].concentration, hits[0][0].score);
        // More than the gallery holds: all of it.
        assert_eq!(gallery.top_k_each(&queries, 9, Ranking::Symmetric, false).unwrap()[0].len(), 5);
    }

    #[test]
    fn a_gallery_against_itself_leaves_each_image_out() {
        let g = vectors(&[[0.0, 0.0], [0.1, 0.0], [0.5, 0.0]]);
        let hits = g.top_k_each(&g, 2, Ranking::Symmetric, true).unwrap();
        let order: Vec<Vec<usize>> = hits.iter().map(|h| h.iter().map(|h| h.index).collect()).collect();
        assert_eq!(order, [vec![1, 2], vec![0, 2], vec![1, 0]]);
    }

    #[test]
    fn vectors_refuse_directional_rankings_and_kinds_must_agree() {
        let g = vectors(&[[0.0, 0.0]]);
        for ranking in [Ranking::Enclosure, Ranking::Concentration] {
            let err = g.top_k_each(&g, 1, ranking, false).unwrap_err().to_string();
            assert!(err.contains("box gallery"), "{err}");
        }
        let mut boxes = Gallery::new(EmbeddingKind::Box, 2, "ck", "test").unwrap();
        boxes.push_box("b", &BoxEmbedding::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap()).unwrap();
        assert!(matches!(
            g.top_k_each(&boxes, 1, Ranking::Symmetric, false),
            Err(BoxesError::WrongKind { .. })
        ));
        assert!(matches!(g.top_k_each(&g, 0, Ranking::Symmetric, false), Err(BoxesError::ZeroK)));
    }

    #[test]
    fn boxes_go_through_the_index() {
        let mut g = Gallery::new(EmbeddingKind::Box, 1, "ck", "test").unwrap();
        for (i, (lo, hi)) in [(0.0, 1.0), (0.5, 1.5), (3.0, 4.0)].into_iter().enumerate() {
            g.push_box(&format!("b{i}"), &BoxEmbedding::new(vec![lo], vec![hi]).unwrap()).unwrap();
        }
        let via_gallery = g.top_k_each(&g, 2, Ranking::Enclosure, true).unwrap();
        let boxes: Vec<_> = (0..3).map(|i| g.box_at(i).unwrap()).collect();
        let via_index = g.index().unwrap().top_k_each(&boxes, 2, Ranking::Enclosure, true).unwrap();
        assert_eq!(via_gallery, via_index);
        assert_eq!(via_gallery[0][0].index, 1);
        assert!((via_gallery[0][0].enclosure - 0.5).abs() < 1e-6);
    }
}
