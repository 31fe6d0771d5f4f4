use opencv::core::{DMatch, Mat, Ptr, Vector};
use opencv::prelude::*;
use opencv::{features2d, flann};

use crate::error::Result;
use crate::features::{Features, DESCRIPTOR_LEN};

/// FLANN matching with Lowe's ratio test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchParams {
    /// KD-tree index trees (5).
    pub trees: i32,
    /// Leaves checked per search (50).
    pub checks: i32,
    /// Lowe's ratio: keep a match when best < ratio · second best (0.8).
    pub ratio: f32,
}

impl Default for MatchParams {
    fn default() -> Self {
        Self { trees: 5, checks: 50, ratio: 0.8 }
    }
}

fn descriptor_mat(f: &Features) -> Result<Mat> {
    let rows = f.len() as i32;
    Ok(Mat::new_rows_cols_with_data(rows, DESCRIPTOR_LEN as i32, &f.descriptors)?.try_clone()?)
}

/// Matches each `query` descriptor to its two nearest `train` descriptors (FLANN KD-tree,
/// L2) and keeps those passing the ratio test. Returns (query index, train index) pairs.
/// Fewer than two train descriptors give no matches.
pub fn match_features(
    query: &Features,
    train: &Features,
    params: &MatchParams,
) -> Result<Vec<(usize, usize)>> {
    if query.is_empty() || train.len() < 2 {
        return Ok(Vec::new());
    }
    let index: Ptr<flann::IndexParams> = Ptr::new(flann::KDTreeIndexParams::new(params.trees)?).into();
    let search = Ptr::new(flann::SearchParams::new_1(params.checks, 0.0, true)?);
    let matcher = features2d::FlannBasedMatcher::new(&index, &search)?;
    let q = descriptor_mat(query)?;
    let t = descriptor_mat(train)?;
    let mut knn = Vector::<Vector<DMatch>>::new();
    matcher.knn_train_match_def(&q, &t, &mut knn, 2)?;
    let mut out = Vec::new();
    for pair in knn.iter() {
        if pair.len() < 2 {
            continue;
        }
        let (a, b) = (pair.get(0)?, pair.get(1)?);
        if a.distance < params.ratio * b.distance {
            out.push((a.query_idx as usize, a.train_idx as usize));
        }
    }
    Ok(out)
}
