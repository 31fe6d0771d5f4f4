//! SfM covisibility from a sparse reconstruction's tracks: D2-Net's MegaDepth
//! `overlap_matrix` and `scale_ratio_matrix` (mihaidusmanu/d2-net
//! `megadepth_utils/preprocess_scene.py` @ 0a3356c), which LoFTR's and glue-factory's
//! MegaDepth pair lists reuse, and glue-factory's shared-point counts (`datasets/eth3d.py`).
//! No depth maps: any COLMAP model's per-image 3D point ids will do. See
//! `docs/experiments/overlap-measures-sources.md` §3, §3b and §4.
//!
//! The computation inverts the observations (3D point → the images that see it) and fills
//! each image's row from the tracks of its points, in parallel over rows: the cost is the sum
//! over points of their track length squared, not the number of pairs times the points.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::Intrinsics;
use crate::error::{GeometryError, Result};

/// One image of a sparse model: the 3D points it observes.
#[derive(Debug, Clone, PartialEq)]
pub struct SfmImage {
    /// Ids of the 3D points its 2D points observe (COLMAP's `POINT3D_ID`, −1 already left
    /// out). An id listed twice counts once: D2-Net keys them by id
    /// (`preprocess_scene.py:88-105`).
    pub points: Vec<u64>,
    /// Each point's z-depth in this camera, in the order of `points`, for the scale ratio;
    /// empty when the scale ratio is not wanted (it is then undefined for this image).
    pub depths: Vec<f64>,
    /// D2-Net's depth normaliser: the *arithmetic* mean focal length (fx + fy)/2 in pixels
    /// (`preprocess_scene.py:145-152`); unused without `depths`.
    pub focal: f64,
    /// Whether the image takes part. D2-Net keeps only images with a MegaDepth depth file
    /// over 100 KiB (`:108-131`, `:205-210`); an image that does not gets its whole row and
    /// column undefined.
    pub valid: bool,
}

impl SfmImage {
    /// A valid image with its points, their depths (or none) and its camera's intrinsics.
    pub fn new(points: Vec<u64>, depths: Vec<f64>, intrinsics: &Intrinsics) -> Self {
        Self { points, depths, focal: 0.5 * (intrinsics.fx + intrinsics.fy), valid: true }
    }
}

/// What the shared-point count of i→j is divided by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum SfmDenominator {
    /// |P_i|: D2-Net's overlap, normalised by the source image i (`preprocess_scene.py:211-219`).
    #[default]
    Source,
    /// min(|P_i|, |P_j|): D2-Net's commented-out alternative (`:215-217`), symmetric.
    Min,
}

/// How undefined entries are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum SfmConventions {
    /// NaN where an entry is undefined (an invalid image's row and column, a 0/0 overlap, a
    /// scale ratio without a shared point with positive depths in both); the diagonal is
    /// computed like any entry (overlap 1, scale 1).
    #[default]
    Nan,
    /// D2-Net's −1 (`preprocess_scene.py:203-204, :205-210, :220-221`): both matrices start
    /// at −1 and stay so on the **diagonal** (its loop is j > i), in every row and column of
    /// an **invalid image**, and in the scale ratio of pairs with **no shared point** (their
    /// overlap is 0). An image with no points, where D2-Net divides by zero, gets −1 too.
    D2Net,
}

impl bounds::Choice for SfmConventions {
    const WHAT: &'static str = "convention for undefined SfM entries";
    const CHOICES: &'static [(&'static str, &'static str, Self)] = &[
        (
            "nan",
            "NaN where an entry is undefined (an image with no points, a scale ratio without a shared point); \
             the diagonal is 1",
            Self::Nan,
        ),
        (
            "d2net",
            "D2-Net's -1 (mihaidusmanu/d2-net megadepth_utils/preprocess_scene.py:203-204, :220-221): on the \
             diagonal, for an image with no points, and in the scale ratio of pairs without a shared point",
            Self::D2Net,
        ),
    ];
}

bounds::choice_text!(SfmConventions);

/// How [`sfm_covisibility`] normalises and writes undefined entries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SfmOptions {
    pub denominator: SfmDenominator,
    pub conventions: SfmConventions,
}

/// The n×n matrices of [`sfm_covisibility`], row-major, row i the source image.
#[derive(Debug, Clone, PartialEq)]
pub struct SfmCovisibility {
    /// How many images (rows and columns).
    pub images: usize,
    /// Which images took part ([`SfmImage::valid`]).
    pub valid: Vec<bool>,
    /// |P_i ∩ P_j| (glue-factory's `n_covisible`, `eth3d.py:132-147`), symmetric; the diagonal
    /// is |P_i|; 0 in the rows and columns of invalid images.
    pub shared: Vec<u32>,
    /// D2-Net's `overlap_matrix`: |P_i ∩ P_j| / |P_i| (or the [`SfmDenominator::Min`]).
    pub overlap: Vec<f64>,
    /// D2-Net's `scale_ratio_matrix` (`:145-152, :189-193, :222-228`), symmetric: the minimum
    /// over shared points of max(nd_i/nd_j, nd_j/nd_i), nd = z / focal the point's
    /// normalised depth, so ≥ 1. Points with a depth ≤ 0 or not finite in either image are
    /// left out (D2-Net does not test them; triangulated points are in front of their cameras).
    pub scale: Vec<f64>,
}

impl SfmCovisibility {
    /// |P_i ∩ P_j|.
    pub fn shared(&self, i: usize, j: usize) -> u32 {
        self.shared[i * self.images + j]
    }

    /// glue-factory's count of i and j, where both images took part and i ≠ j (its matrix
    /// holds pairs only).
    pub fn count(&self, i: usize, j: usize) -> Option<u32> {
        (i != j && self.valid[i] && self.valid[j]).then(|| self.shared(i, j))
    }

    /// Overlap i→j.
    pub fn overlap(&self, i: usize, j: usize) -> f64 {
        self.overlap[i * self.images + j]
    }

    /// Scale ratio of i and j.
    pub fn scale(&self, i: usize, j: usize) -> f64 {
        self.scale[i * self.images + j]
    }
}

/// D2-Net's SfM covisibility of every ordered pair of `images`: which 3D points each pair
/// shares, the share of i's points that j also observes (no visibility, depth or
/// front-of-camera test: membership in the track is the criterion), and the scale ratio
/// over the shared points.
///
/// Errors if an image has depths but not one per point, or depths and a focal length that
/// is not positive and finite.
pub fn sfm_covisibility(images: &[SfmImage], options: &SfmOptions) -> Result<SfmCovisibility> {
    for (i, image) in images.iter().enumerate() {
        if !image.depths.is_empty() && image.depths.len() != image.points.len() {
            return Err(GeometryError::InvalidParameter(format!(
                "sfm image {i}: {} depths for {} points",
                image.depths.len(),
                image.points.len()
            )));
        }
        let usable = image.focal.is_finite() && image.focal > 0.0;
        if !image.depths.is_empty() && !usable {
            return Err(GeometryError::InvalidParameter(format!(
                "sfm image {i}: focal length {} must be positive and finite",
                image.focal
            )));
        }
    }
    let n = images.len();
    // Each valid image's distinct points with their normalised depths (NaN: none usable).
    let observed: Vec<Vec<(u64, f64)>> = images
        .par_iter()
        .map(|image| {
            if !image.valid {
                return Vec::new();
            }
            let mut points: Vec<(u64, f64)> = image
                .points
                .iter()
                .enumerate()
                .map(|(k, &id)| {
                    let z = image.depths.get(k).copied().unwrap_or(f64::NAN);
                    (id, if z.is_finite() && z > 0.0 { z / image.focal } else { f64::NAN })
                })
                .collect();
            points.sort_unstable_by_key(|p| p.0);
            points.dedup_by_key(|p| p.0);
            points
        })
        .collect();
    let mut ids: Vec<u64> = observed.iter().flatten().map(|p| p.0).collect();
    ids.par_sort_unstable();
    ids.dedup();
    // Each observation's rank among all ids, then dense point numbers in the order the
    // images first see them: the tracks of the points an image sees then lie close together
    // in memory (points first seen by the same image are neighbours), which the row loop
    // below reads far faster than tracks in id order.
    let mut dense: Vec<Vec<u32>> = observed
        .par_iter()
        .map(|points| {
            let mut at = 0;
            points
                .iter()
                .map(|p| {
                    at = gallop(&ids, at, p.0);
                    at as u32
                })
                .collect()
        })
        .collect();
    let mut number = vec![u32::MAX; ids.len()];
    let mut numbered = 0u32;
    for p in dense.iter_mut().flatten() {
        let slot = &mut number[*p as usize];
        if *slot == u32::MAX {
            *slot = numbered;
            numbered += 1;
        }
        *p = *slot;
    }
    drop(number);
    // The tracks as one array (compressed rows), each in image order.
    let mut starts = vec![0usize; ids.len() + 1];
    for &p in dense.iter().flatten() {
        starts[p as usize + 1] += 1;
    }
    for k in 1..starts.len() {
        starts[k] += starts[k - 1];
    }
    let mut tracks = vec![(0u32, 0.0f64); starts[ids.len()]];
    let mut next = starts.clone();
    for (i, (points, numbers)) in observed.iter().zip(&dense).enumerate() {
        for (&(_, nd), &p) in points.iter().zip(numbers) {
            tracks[next[p as usize]] = (i as u32, nd);
            next[p as usize] += 1;
        }
    }
    drop(next);
    let counts: Vec<usize> = observed.iter().map(Vec::len).collect();
    let d2net = options.conventions == SfmConventions::D2Net;
    let undefined = if d2net { -1.0 } else { f64::NAN };
    // The upper triangle (j ≥ i) of the counts and of the smallest ratios, row by row: each
    // track is in image order, so row i reads only its entries from image i on.
    let row = n.max(1);
    let mut shared = vec![0u32; n * n];
    let mut scale = vec![f64::INFINITY; n * n];
    shared.par_chunks_mut(row).zip(scale.par_chunks_mut(row)).enumerate().for_each(
        |(i, (shared_row, best))| {
            for (&(_, nd_i), &p) in observed[i].iter().zip(&dense[i]) {
                let track = &tracks[starts[p as usize]..starts[p as usize + 1]];
                let from = track.partition_point(|t| (t.0 as usize) < i);
                for &(j, nd_j) in &track[from..] {
                    let j = j as usize;
                    shared_row[j] += 1;
                    // max(nd_i/nd_j, nd_j/nd_i), bit for bit, with one division; a NaN (no
                    // usable depth) gives NaN, which fails the comparison below.
                    let ratio = if nd_i >= nd_j { nd_i / nd_j } else { nd_j / nd_i };
                    if ratio < best[j] {
                        best[j] = ratio;
                    }
                }
            }
        },
    );
    // Both are symmetric: the lower triangle is the upper one's mirror.
    for i in 1..n {
        let (above, rest) = shared.split_at_mut(i * n);
        let (above_scale, rest_scale) = scale.split_at_mut(i * n);
        for j in 0..i {
            rest[j] = above[j * n + i];
            rest_scale[j] = above_scale[j * n + i];
        }
    }
    let mut overlap = vec![undefined; n * n];
    overlap.par_chunks_mut(row).zip(scale.par_chunks_mut(row)).enumerate().for_each(
        |(i, (overlap_row, scale_row))| {
            for j in 0..n {
                if !(images[i].valid && images[j].valid && !(d2net && j == i)) {
                    scale_row[j] = undefined;
                    continue;
                }
                let denominator = match options.denominator {
                    SfmDenominator::Source => counts[i],
                    SfmDenominator::Min => counts[i].min(counts[j]),
                };
                if denominator > 0 {
                    overlap_row[j] = shared[i * n + j] as f64 / denominator as f64;
                }
                if !scale_row[j].is_finite() {
                    scale_row[j] = undefined;
                }
            }
        },
    );
    let valid = images.iter().map(|image| image.valid).collect();
    Ok(SfmCovisibility { images: n, valid, shared, overlap, scale })
}

/// The position of `id` in the sorted `ids`, at or after `from`, where it must be: a
/// galloping search, since an image's ids come in increasing order.
fn gallop(ids: &[u64], from: usize, id: u64) -> usize {
    let mut step = 1;
    let mut end = from;
    while end < ids.len() && ids[end] < id {
        end = from + step;
        step *= 2;
    }
    let start = from + step / 4;
    let end = end.min(ids.len());
    start + ids[start..end].partition_point(|&x| x < id)
}

/// A synthetic sparse model for benchmarks: `images` images along a path and `points` 3D
/// points, each seen by 5 to 20 consecutive images (wrapping at the end), with depths in
/// [1, 11); deterministic.
pub fn synthetic_model(images: usize, points: u64) -> Vec<SfmImage> {
    let mut model: Vec<SfmImage> = (0..images)
        .map(|_| SfmImage { points: Vec::new(), depths: Vec::new(), focal: 500.0, valid: true })
        .collect();
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for id in 0..points {
        let first = (next() % images.max(1) as u64) as usize;
        let length = 5 + (next() % 16) as usize;
        for image in model.iter_mut().skip(first).take(length) {
            image.points.push(id * 13 + 7);
            image.depths.push(1.0 + (next() % 1000) as f64 / 100.0);
        }
    }
    model
}
