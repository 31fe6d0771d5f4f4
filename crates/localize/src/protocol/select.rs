//! What a run localizes: the gallery and query frames of a scene's splits, and the true
//! overlaps of an `overlap --against` output as a ranking.

use std::path::{Path, PathBuf};

use scenes::pairs::OverlapMatrix;
use scenes::{Scene, Split};

use super::{Frames, QueryItem, Ranker};
use crate::{LocalizeError, Result};

/// Which frames of a scene form the gallery and which are localized against it.
#[derive(Debug, Clone, Copy)]
pub struct FrameSelection {
    pub gallery: Split,
    pub queries: Split,
    /// Frames per split block (`scenes::split`).
    pub block: usize,
    /// At most this many queries, evenly spread over the split.
    pub max_queries: Option<usize>,
}

/// Images without poses to localize instead of a split, and where they came from (for the
/// message when there are none).
#[derive(Debug)]
pub struct UnposedQueries<'a> {
    pub source: &'a Path,
    pub queries: Vec<QueryItem>,
}

impl<'a> Frames<'a> {
    /// The gallery split of `scene` and its query split (or the `unposed` images), at most
    /// `max_queries` of them, evenly spread so that a short run still sees every part of
    /// the trajectory.
    pub fn select(
        scene: &'a Scene,
        selection: FrameSelection,
        unposed: Option<UnposedQueries<'_>>,
    ) -> Result<Self> {
        let indices = |split: Split| -> Vec<usize> {
            scenes::split::select_in(&scene.frames, split, selection.block)
                .into_iter()
                .map(|(i, _)| i)
                .collect()
        };
        let gallery = indices(selection.gallery);
        if gallery.is_empty() {
            return Err(selection_error(format!(
                "{}: the {} split has no frames",
                scene.root.display(),
                selection.gallery
            )));
        }
        let mut queries = match unposed {
            Some(unposed) if unposed.queries.is_empty() => {
                return Err(selection_error(format!(
                    "{}: no query images (.jpg, .jpeg or .png) there",
                    unposed.source.display()
                )))
            }
            Some(unposed) => unposed.queries,
            None => {
                if selection.gallery == selection.queries {
                    return Err(selection_error(
                        "the query split must differ from the gallery split (a query would retrieve itself)",
                    ));
                }
                let queries: Vec<QueryItem> =
                    indices(selection.queries).into_iter().map(|i| QueryItem::from_frame(scene, i)).collect();
                if queries.is_empty() {
                    return Err(selection_error(format!(
                        "{}: no query images (the {} split is empty)",
                        scene.root.display(),
                        selection.queries
                    )));
                }
                queries
            }
        };
        if let Some(n) = selection.max_queries.filter(|&n| n < queries.len()) {
            let len = queries.len();
            let keep: std::collections::HashSet<usize> = (0..n).map(|i| i * len / n).collect();
            queries =
                queries.into_iter().enumerate().filter(|(i, _)| keep.contains(i)).map(|(_, q)| q).collect();
        }
        Ok(Frames::new(scene, gallery, queries))
    }

    /// (name, image) of the queries, then of the gallery frames: the images a model embeds
    /// to rank the gallery, in the order [`Ranker::Overlaps`] rows and columns follow.
    pub fn query_then_gallery_images(&self) -> Vec<(String, PathBuf)> {
        let gallery = self.gallery.iter().map(|&i| &self.scene.frames[i]);
        self.queries
            .iter()
            .map(|q| (q.name.clone(), q.image.clone()))
            .chain(gallery.map(|f| (f.name.clone(), f.image.clone())))
            .collect()
    }
}

impl Ranker {
    /// The true overlaps of every query–gallery pair in `matrix` (read from `file`, which
    /// the errors name): a query missing from it, or without any overlap with the gallery,
    /// is an error.
    pub fn from_matrix(matrix: &OverlapMatrix, file: &Path, frames: &Frames<'_>) -> Result<Self> {
        let gallery: Vec<&str> =
            (0..frames.gallery.len()).map(|g| frames.gallery_frame(g).name.as_str()).collect();
        let (mut forward, mut backward) = (Vec::new(), Vec::new());
        for query in &frames.queries {
            let name = &query.name;
            let Some(overlaps) = matrix.overlaps_with(name, &gallery) else {
                return Err(selection_error(format!(
                    "{}: query frame {name} is not in this ground truth; make it with \
                     `boxoverlap overlap --split <queries> --against <gallery>`",
                    file.display()
                )));
            };
            if overlaps.iter().all(|o| o[0].is_nan() || o[1].is_nan()) {
                return Err(selection_error(format!(
                    "{}: no overlap of query frame {name} with any gallery frame",
                    file.display()
                )));
            }
            forward.extend(overlaps.iter().map(|o| o[0]));
            backward.extend(overlaps.iter().map(|o| o[1]));
        }
        Ok(Ranker::Overlaps { forward, backward, directional: true, seconds_per_query: 0.0 })
    }
}

fn selection_error(message: impl Into<String>) -> LocalizeError {
    LocalizeError::Selection(message.into())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(frames: usize) -> Scene {
        let camera = geometry::Camera {
            intrinsics: geometry::Intrinsics { fx: 100.0, fy: 100.0, cx: 32.0, cy: 24.0 },
            width: 64,
            height: 48,
            world_from_camera: geometry::Pose::identity(),
        };
        let frames = (0..frames)
            .map(|i| scenes::Frame {
                name: format!("frame-{i:06}"),
                image: PathBuf::from(format!("frame-{i:06}.color.png")),
                depth: scenes::DepthSource::ColmapBin(PathBuf::from(format!("frame-{i:06}.bin"))),
                camera,
            })
            .collect();
        Scene {
            name: "scene".into(),
            root: PathBuf::from("scene"),
            frames,
            units: scenes::Units::Metric,
            tracks: None,
        }
    }

    #[test]
    fn a_selection_takes_the_splits_and_spreads_a_limited_number_of_queries() {
        let scene = scene(10);
        let all = FrameSelection { gallery: Split::Train, queries: Split::Test, block: 1, max_queries: None };
        let frames = Frames::select(&scene, all, None).unwrap();
        // Blocks of one frame: frame i is a test frame where i % 5 = 4, a validation one at 2.
        assert_eq!(frames.gallery, [0, 1, 3, 5, 6, 8]);
        let test: Vec<&str> = frames.queries.iter().map(|q| q.name.as_str()).collect();
        assert_eq!(test, ["frame-000004", "frame-000009"]);
        let one = Frames::select(&scene, FrameSelection { max_queries: Some(1), ..all }, None).unwrap();
        assert_eq!(one.queries.len(), 1);
        assert_eq!(one.queries[0].name, "frame-000004");
        let same = FrameSelection { queries: Split::Train, ..all };
        assert!(Frames::select(&scene, same, None).unwrap_err().to_string().contains("must differ"));
    }

    #[test]
    fn true_overlaps_rank_queries_by_the_matrix_and_refuse_a_missing_query() {
        let scene = scene(5);
        let selection =
            FrameSelection { gallery: Split::Train, queries: Split::Test, block: 1, max_queries: None };
        let frames = Frames::select(&scene, selection, None).unwrap();
        let names: Vec<String> = scene.frames.iter().map(|f| f.name.clone()).collect();
        let n = names.len();
        let values: Vec<f32> = (0..n * n).map(|i| i as f32 / 100.0).collect();
        let mut matrix = OverlapMatrix::new(names);
        for (i, v) in values.into_iter().enumerate() {
            matrix.set(i / n, i % n, v);
        }
        let Ranker::Overlaps { forward, backward, .. } =
            Ranker::from_matrix(&matrix, Path::new("nso.npy"), &frames).unwrap()
        else {
            panic!("an overlap ranker");
        };
        let q = 4;
        let expected: Vec<f32> = frames.gallery.iter().map(|&g| matrix.get(q, g)).collect();
        assert_eq!(forward, expected);
        let expected: Vec<f32> = frames.gallery.iter().map(|&g| matrix.get(g, q)).collect();
        assert_eq!(backward, expected);
        let other = OverlapMatrix::new(vec!["a".into(), "b".into()]);
        let error = Ranker::from_matrix(&other, Path::new("nso.npy"), &frames).unwrap_err().to_string();
        assert!(error.contains("nso.npy: query frame frame-000004 is not in this ground truth"), "{error}");
    }
}
