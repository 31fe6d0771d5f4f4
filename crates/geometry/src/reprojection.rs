//! Reprojection covisibility: the share of a source depth map's pixels that, moved into a
//! target camera with the source depth and both poses, land inside the target image in
//! front of it and agree with the target's depth. The pair score of SuperGlue's and LoFTR's
//! ScanNet training sets and of MapAnything's covisibility matrices.
//!
//! No neighbour search: one transform and one lookup per pixel, so it is far cheaper than
//! NSO, and a surface hidden in the target (behind what the target sees) does not count.
//!
//! Sources, as surveyed in `docs/experiments/overlap-measures-sources.md` (§1, §2):
//! - *SG-reimpl*: mkhorr/supergluetraining `scripts/compute_overlap_scores.py` @ bc49263, the
//!   third-party re-implementation that matches every detail SuperGlue's authors stated
//!   (magicleap/SuperGluePretrainedNetwork#31: one pixel in 10, 10 % relative depth error);
//! - *MapAnything*: facebookresearch/map-anything @ f7ebafb,
//!   `data_processing/wai_processing/scripts/covisibility.py` and `utils/covis_utils.py`;
//! - *RefinedMegaDepth*: fyangch/RefinedMegaDepth `megadepth/metrics/overlap.py` @ 7a02fdd.
//!
//! What every variant shares here, in this crate's pixel convention (centre of pixel (u, v)
//! at (u + 0.5, v + 0.5)): a sample is back-projected at its pixel centre with its own depth,
//! moved into the target camera, rejected unless its depth there z exceeds
//! [`ReprojectionOptions::min_depth`] and its projection (x, y) lies in 0 ≤ x < W,
//! 0 ≤ y < H; the target depth D is read at pixel (⌊x⌋, ⌊y⌋), the pixel whose centre is
//! nearest. The sources put pixel centres at integers and round differently (SG-reimpl
//! truncates the integer-centred coordinate, `:159-163`, which reads the pixel whose centre
//! is up to one pixel up-left; MapAnything rounds it half to even and clamps,
//! `covis_utils.py:303-317`): each moves a sample at most one pixel across a boundary.
//! Invalid source pixels (depth 0 or not finite) are never covisible; SG-reimpl does not
//! test them (`:148-156`: depth 0 back-projects to the source camera's centre) and keeps
//! them in its denominator, which [`Denominator::AllSampled`] reproduces.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::depth::DepthMap;
use crate::error::{GeometryError, Result};

/// When the target's depth D agrees with the point's depth z in the target camera.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum DepthTest {
    /// |z − D| / D ≤ `tolerance`: relative error divided by the **target's** depth, accepted
    /// at equality. SG-reimpl `compute_overlap_scores.py:12-14, :164-166` (0.10, SuperGlue's
    /// 10 %, magicleap/SuperGluePretrainedNetwork#31); LoFTR's ScanNet scores used 0.15
    /// (zju3dv/LoFTR#29, code not released).
    Relative { tolerance: f64 },
    /// |D / z − 1| < `tolerance`: relative error divided by the **projected** depth z,
    /// strictly less. RefinedMegaDepth `megadepth/metrics/overlap.py:135-153` (0.03).
    RelativeToProjected { tolerance: f64 },
    /// |z − D| < a + r·z: an absolute error against a tolerance that grows with z, strictly
    /// less. MapAnything `covisibility.py:106-115` writes the constant as
    /// `depth_assoc_error_thres + (−ln 0.5)·depth_assoc_error_temp`; see
    /// [`DepthTest::mapanything`].
    Absolute { a: f64, r: f64 },
}

impl DepthTest {
    /// MapAnything's test from its configuration's three numbers
    /// (`configs/covisibility/*.yaml`): a = `threshold` + (−ln 0.5)·`temperature`,
    /// r = `relative`. Its ground-truth-depth configs use (0.1, 0.005, 0.1), the MVS ones
    /// (0.5, 0.005, 0.5).
    pub fn mapanything(threshold: f64, relative: f64, temperature: f64) -> Self {
        Self::Absolute { a: threshold - 0.5f64.ln() * temperature, r: relative }
    }

    fn validate(&self) -> Result<()> {
        let ok = match *self {
            Self::Relative { tolerance } | Self::RelativeToProjected { tolerance } => {
                tolerance.is_finite() && tolerance >= 0.0
            }
            Self::Absolute { a, r } => a.is_finite() && r.is_finite() && a >= 0.0 && r >= 0.0,
        };
        if ok {
            Ok(())
        } else {
            Err(GeometryError::InvalidParameter(format!(
                "reprojection depth test {self:?}: tolerances must be finite and non-negative"
            )))
        }
    }

    /// Whether depth `target` at the landing pixel agrees with the point's depth `z` (> 0).
    #[inline]
    fn accepts(&self, z: f64, target: f64) -> bool {
        match *self {
            Self::Relative { tolerance } => (z - target).abs() / target <= tolerance,
            Self::RelativeToProjected { tolerance } => (target / z - 1.0).abs() < tolerance,
            Self::Absolute { a, r } => (z - target).abs() < a + r * z,
        }
    }
}

/// What a covisible count is divided by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Denominator {
    /// The sampled source pixels with valid depth: a share of the surface the source sees.
    /// RefinedMegaDepth `overlap.py:92-102`.
    ValidSource,
    /// Every sampled source pixel, valid or not: SG-reimpl `compute_overlap_scores.py:182-185`
    /// ((H/s)·(W/s)) and MapAnything's `full` (`covisibility.py:117-134`, H·W), the
    /// denominator of all their shipped configurations.
    AllSampled,
    /// The sampled *target* pixels with valid depth (at least 1), the share clamped to at most
    /// 1: MapAnything's `valid_target_depth` (`covisibility.py:117-134`).
    ValidTarget,
}

/// How an invalid target depth (0 or not finite) at the landing pixel is treated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum InvalidTarget {
    /// The sample is not covisible. SG-reimpl rejects D ≤ 1e-9
    /// (`compute_overlap_scores.py:164-166`); here D ≤ 0 or not finite.
    Reject,
    /// The depth test runs with D = 0, as MapAnything's does: it never checks the target's
    /// validity (`covis_utils.py:303-317`, `covisibility.py:106-115`), so under
    /// [`DepthTest::Absolute`] a point with z < a / (1 − r) passes on an invalid target
    /// (z ≲ 0.17 m with its ground-truth config). For parity only: a quirk, not a choice.
    AsZero,
}

/// How [`reprojection_covisibility`] samples, tests and normalises.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReprojectionOptions {
    pub test: DepthTest,
    /// Every `stride`-th pixel in both directions, rows and columns 0, s, 2s, … below
    /// ⌊H/s⌋·s and ⌊W/s⌋·s: SG-reimpl's grid of (H/s)·(W/s) samples
    /// (`compute_overlap_scores.py:83, :99-105`); 1 samples every pixel, SuperGlue used 10.
    pub stride: u32,
    pub denominator: Denominator,
    /// Points at z ≤ `min_depth` in the target camera (behind it or too close to its plane)
    /// are not covisible: 1e-9 in SG-reimpl (`:159-163`), 0.04 in MapAnything
    /// (`min_depth`, `covis_utils.py:271-275`).
    pub min_depth: f64,
    pub invalid_target: InvalidTarget,
}

impl Default for ReprojectionOptions {
    /// Relative to the target's depth within 10 %, every pixel, over the valid source
    /// pixels, z > 1e-9, invalid targets rejected.
    fn default() -> Self {
        Self {
            test: DepthTest::Relative { tolerance: 0.10 },
            stride: 1,
            denominator: Denominator::ValidSource,
            min_depth: 1e-9,
            invalid_target: InvalidTarget::Reject,
        }
    }
}

impl ReprojectionOptions {
    /// SuperGlue's ScanNet score as SG-reimpl computes it (`compute_overlap_scores.py`):
    /// relative 0.10 by the target's depth, stride 10, all sampled pixels, z > 1e-9. (SG-reimpl
    /// then averages both directions, `:182-185`.)
    pub fn superglue() -> Self {
        Self { stride: 10, denominator: Denominator::AllSampled, ..Self::default() }
    }

    /// LoFTR's ScanNet score: SuperGlue's with a relative tolerance of 0.15, as LoFTR's
    /// authors stated it (zju3dv/LoFTR#29; their score code is not released, so the rest is
    /// SuperGlue's as SG-reimpl computes it).
    pub fn loftr() -> Self {
        Self { test: DepthTest::Relative { tolerance: 0.15 }, ..Self::superglue() }
    }

    /// MapAnything's configuration for depth from multi-view stereo
    /// (`covisibility_gt_depth_mvs.yaml:18-20`: 0.5, 0.005, 0.5), otherwise
    /// [`ReprojectionOptions::mapanything_gt`]'s: |z − D| < 0.5 + 0.347 + 0.005·z.
    pub fn mapanything_mvs() -> Self {
        Self { test: DepthTest::mapanything(0.5, 0.005, 0.5), ..Self::mapanything_gt() }
    }

    /// MapAnything's ground-truth-depth configuration (`covisibility_gt_depth*.yaml:17-19`):
    /// |z − D| < 0.1 + 0.0693 + 0.005·z, z > 0.04, all pixels, invalid targets as 0. Its
    /// resize to a long side of 224 is the caller's ([`resize_like_mapanything`]).
    pub fn mapanything_gt() -> Self {
        Self {
            test: DepthTest::mapanything(0.1, 0.005, 0.1),
            stride: 1,
            denominator: Denominator::AllSampled,
            min_depth: 0.04,
            invalid_target: InvalidTarget::AsZero,
        }
    }

    /// Errors on a zero stride, a negative or non-finite tolerance or `min_depth`.
    pub fn validate(&self) -> Result<()> {
        self.test.validate()?;
        if self.stride == 0 {
            return Err(GeometryError::InvalidParameter("reprojection stride must be at least 1".into()));
        }
        if !(self.min_depth.is_finite() && self.min_depth >= 0.0) {
            return Err(GeometryError::InvalidParameter(format!(
                "reprojection min_depth must be finite and non-negative, got {}",
                self.min_depth
            )));
        }
        Ok(())
    }
}

/// The counts of one direction of [`reprojection_covisibility`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Covisibility {
    /// Sampled source pixels found covisible in the target.
    pub covisible: u64,
    /// Sampled source pixels, valid or not.
    pub sampled: u64,
    /// Sampled source pixels with valid depth.
    pub valid: u64,
    /// What the share divides by, per [`ReprojectionOptions::denominator`].
    pub denominator: u64,
}

impl Covisibility {
    /// `covisible / denominator`, at most 1; 0 when the denominator is 0.
    pub fn share(&self) -> f64 {
        if self.denominator == 0 {
            0.0
        } else {
            (self.covisible as f64 / self.denominator as f64).min(1.0)
        }
    }
}

/// A source depth map as [`reprojection_covisibility`] reads it: its samples on the stride
/// grid (valid or not) and its camera. A job keeps one per frame resident, 1/s² of the depth
/// map, and moves it into every target.
#[derive(Debug, Clone, PartialEq)]
pub struct ReprojectionSource {
    camera: Camera,
    stride: u32,
    columns: u32,
    rows: u32,
    /// Depth at pixel (c·s, r·s), row-major over the grid.
    depths: Vec<f32>,
    valid: u64,
}

impl ReprojectionSource {
    /// The samples of `depth` (of `camera`) every `stride` pixels, as
    /// [`ReprojectionOptions::stride`] defines them.
    pub fn new(depth: &DepthMap, camera: &Camera, stride: u32) -> Result<Self> {
        if stride == 0 {
            return Err(GeometryError::InvalidParameter("reprojection stride must be at least 1".into()));
        }
        depth.check_size(camera.width, camera.height)?;
        let (columns, rows) = (depth.width() / stride, depth.height() / stride);
        let width = depth.width() as usize;
        let depths: Vec<f32> = (0..rows)
            .flat_map(|r| (0..columns).map(move |c| ((r * stride) as usize, (c * stride) as usize)))
            .map(|(v, u)| depth.values()[v * width + u])
            .collect();
        let valid = depths.iter().filter(|d| d.is_finite() && **d > 0.0).count() as u64;
        Ok(Self { camera: *camera, stride, columns, rows, depths, valid })
    }

    /// The stride it was sampled with.
    pub fn stride(&self) -> u32 {
        self.stride
    }

    /// Bytes it holds.
    pub fn bytes(&self) -> u64 {
        (self.depths.len() * std::mem::size_of::<f32>() + std::mem::size_of::<Self>()) as u64
    }

    /// Its covisibility in `target` (a depth map of `target_camera`), counted per `options`,
    /// whose stride must be the source's.
    pub fn covisibility(
        &self,
        target: &DepthMap,
        target_camera: &Camera,
        options: &ReprojectionOptions,
    ) -> Result<Covisibility> {
        options.validate()?;
        if options.stride != self.stride {
            return Err(GeometryError::InvalidParameter(format!(
                "the source was sampled every {} pixels, the options ask for {}",
                self.stride, options.stride
            )));
        }
        target.check_size(target_camera.width, target_camera.height)?;
        let source_camera = &self.camera;
        let target_from_source =
            target_camera.world_from_camera.inverse().compose(&source_camera.world_from_camera);
        let s = self.stride;
        let (tw, th) = (target.width() as f64, target.height() as f64);
        let target_width = target.width() as usize;
        let covisible = (0..self.rows)
            .into_par_iter()
            .map(|r| {
                let v = r * s;
                let row = &self.depths[(r * self.columns) as usize..((r + 1) * self.columns) as usize];
                let mut covisible = 0u64;
                for (c, &d) in (0..self.columns).zip(row) {
                    if !(d.is_finite() && d > 0.0) {
                        continue;
                    }
                    let u = c * s;
                    let p = target_from_source.transform(&source_camera.back_project_pixel(u, v, d as f64));
                    // (A NaN z fails `project`.)
                    if p.z <= options.min_depth {
                        continue;
                    }
                    let Some((x, y)) = target_camera.intrinsics.project(&p) else { continue };
                    if !(x >= 0.0 && x < tw && y >= 0.0 && y < th) {
                        continue;
                    }
                    let depth = target.values()[y as usize * target_width + x as usize];
                    let depth = if depth.is_finite() && depth > 0.0 {
                        depth as f64
                    } else if options.invalid_target == InvalidTarget::AsZero {
                        0.0
                    } else {
                        continue;
                    };
                    if options.test.accepts(p.z, depth) {
                        covisible += 1;
                    }
                }
                covisible
            })
            .sum::<u64>();
        let sampled = self.depths.len() as u64;
        let denominator = match options.denominator {
            Denominator::ValidSource => self.valid,
            Denominator::AllSampled => sampled,
            Denominator::ValidTarget => {
                let (tc, tr) = (target.width() / s, target.height() / s);
                let count = (0..tr)
                    .into_par_iter()
                    .map(|r| (0..tc).filter(|&c| target.get(c * s, r * s).is_some()).count() as u64)
                    .sum::<u64>();
                count.max(1)
            }
        };
        Ok(Covisibility { covisible, sampled, valid: self.valid, denominator })
    }
}

/// `depth` (of `camera`) resized as MapAnything resizes depth before its covisibility
/// (`covis_utils.py:78-94`, `ops.py:410-436`, facebookresearch/map-anything @ the commit in
/// docs/experiments/overlap-measures-sources.md): to a long side of `long_side` pixels, the
/// short side `⌊short·long_side/long⌋`, by PyTorch's nearest interpolation (output pixel i
/// reads input pixel min(⌊i·(in/out)⌋, in − 1), the ratio and product in float32), and the
/// intrinsics scaled by W'/W and H'/H with MapAnything's pixel centres at integers (here at
/// +0.5: c' = (c − 0.5)·s + 0.5).
pub fn resize_like_mapanything(
    depth: &DepthMap,
    camera: &Camera,
    long_side: u32,
) -> Result<(DepthMap, Camera)> {
    depth.check_size(camera.width, camera.height)?;
    let (w, h) = (depth.width(), depth.height());
    if long_side == 0 || w == 0 || h == 0 {
        return Err(GeometryError::InvalidParameter(format!(
            "cannot resize {w}×{h} to a long side of {long_side}"
        )));
    }
    // `int(w * long_side / h)` in Python: the product first, then the quotient, truncated.
    let (out_w, out_h) = if h > w {
        ((u64::from(w) * u64::from(long_side) / u64::from(h)) as u32, long_side)
    } else {
        (long_side, (u64::from(h) * u64::from(long_side) / u64::from(w)) as u32)
    };
    if out_w == 0 || out_h == 0 {
        return Err(GeometryError::InvalidParameter(format!(
            "{w}×{h} resized to a long side of {long_side} is empty"
        )));
    }
    let nearest = |input: u32, output: u32| -> Vec<usize> {
        let scale = input as f32 / output as f32;
        (0..output).map(|i| ((i as f32 * scale).floor() as u32).min(input - 1) as usize).collect()
    };
    let (columns, rows) = (nearest(w, out_w), nearest(h, out_h));
    let values = depth.values();
    let resized: Vec<f32> =
        rows.iter().flat_map(|&r| columns.iter().map(move |&c| values[r * w as usize + c])).collect();
    let (sx, sy) = (f64::from(out_w) / f64::from(w), f64::from(out_h) / f64::from(h));
    let k = camera.intrinsics;
    let intrinsics =
        crate::Intrinsics::new(k.fx * sx, k.fy * sy, (k.cx - 0.5) * sx + 0.5, (k.cy - 0.5) * sy + 0.5)?;
    let camera = Camera { intrinsics, width: out_w, height: out_h, ..*camera };
    Ok((DepthMap::new(out_w, out_h, resized)?, camera))
}

/// Reprojection covisibility of `source` (a depth map of `source_camera`) in `target` (of
/// `target_camera`): which sampled source pixels are covisible in the target, as the module
/// describes, counted per [`ReprojectionOptions`]. Directional: i→j is normalised by i.
/// Parallel over sampled rows; no allocation per pixel beyond the source's samples.
pub fn reprojection_covisibility(
    source: &DepthMap,
    source_camera: &Camera,
    target: &DepthMap,
    target_camera: &Camera,
    options: &ReprojectionOptions,
) -> Result<Covisibility> {
    options.validate()?;
    ReprojectionSource::new(source, source_camera, options.stride)?.covisibility(
        target,
        target_camera,
        options,
    )
}
