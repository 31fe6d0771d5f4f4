//! What the job needs of each frame: a cheap survey of every frame, kept for the whole job
//! (the measured points, the frustum, footprints for pruning, a fingerprint of the inputs),
//! and the expensive searched surface, built on demand and dropped after use.

use std::path::Path;

use geometry::{
    Camera, CloudOptions, DepthMap, Footprint, Frustum, IndexedSurface, NormalSupport, PointSampling,
    ReprojectionSource, SurfaceCloud,
};

use super::OverlapConfig;
use crate::error::{Result, ScenesError};
use crate::frame::Frame;

/// Salt of the target sample's seed, so that a sampled target differs from the source.
const TARGET_SALT: u64 = 0x007a_67e7;
/// Every `COARSE_STRIDE`-th source point estimates a pair's overlap for stratified sampling.
pub(crate) const COARSE_STRIDE: usize = 10;

/// One frame's survey: everything about it that stays in memory for the whole job.
#[derive(Debug)]
pub struct FrameSurvey {
    /// The measured points (the source of NSO(x→y)), when the job keeps them resident.
    pub source: Option<SurfaceCloud>,
    /// The depth samples the job's reprojection measures move into other frames, one per
    /// stride they use, when the job keeps its sources resident.
    pub reprojection: Option<Vec<ReprojectionSource>>,
    /// Every `COARSE_STRIDE`-th source point, when pairs are sampled by a coarse estimate.
    pub coarse: Option<SurfaceCloud>,
    /// How many points the source has.
    pub source_points: u32,
    /// Valid depth pixels.
    pub valid_pixels: u32,
    /// Pixels of the depth image (valid or not).
    pub image_pixels: u32,
    pub frustum: Frustum,
    /// Where the source points lie.
    pub source_footprint: Footprint,
    /// The largest search radius of the source points.
    pub max_radius: f32,
    /// Where the searched points lie, dilated ([`Footprint::may_reach`]).
    pub target_footprint: Footprint,
    /// FNV-1a of the frame's name, depth values, intrinsics, size and pose: what decides its
    /// overlaps. Part of every resume and merge key.
    pub fingerprint: u64,
}

/// FNV-1a over bytes, continuing from `hash`.
pub(crate) fn fnv1a(hash: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(hash, |h, &b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

pub(crate) const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// FNV-1a of a name, so a frame's sample does not depend on which other frames are in the job.
pub(crate) fn name_hash(name: &str) -> u64 {
    fnv1a(FNV_OFFSET, name.as_bytes())
}

fn fingerprint(frame: &Frame, depth: &geometry::DepthMap) -> u64 {
    let camera = &frame.camera;
    let k = &camera.intrinsics;
    let pose = &camera.world_from_camera;
    let mut h = name_hash(&frame.name);
    h = fnv1a(h, &camera.width.to_le_bytes());
    h = fnv1a(h, &camera.height.to_le_bytes());
    for v in [k.fx, k.fy, k.cx, k.cy].iter().chain(pose.rotation.iter()).chain(pose.translation.iter()) {
        h = fnv1a(h, &v.to_bits().to_le_bytes());
    }
    // The depth values as the job sees them (after unit conversion and invalid marks).
    depth.values().iter().fold(h, |h, d| fnv1a(h, &d.to_bits().to_le_bytes()))
}

/// A frame's cloud for `sampling`, seeded per frame name (and `salt`); errors name `path`.
fn cloud(
    (name, camera, path): (&str, &Camera, &Path),
    depth: &geometry::DepthMap,
    sampling: PointSampling,
    normals: Option<NormalSupport>,
    salt: u64,
) -> Result<SurfaceCloud> {
    let sampling = match sampling {
        PointSampling::Random { count, seed } => {
            PointSampling::Random { count, seed: seed ^ name_hash(name) ^ salt }
        }
        all => all,
    };
    let mut cloud = SurfaceCloud::from_depth(depth, camera, &CloudOptions { sampling, normals })
        .map_err(|e| ScenesError::geometry(path, e))?;
    cloud.points.shrink_to_fit();
    cloud.normals.shrink_to_fit();
    cloud.pixels.shrink_to_fit();
    cloud.depths.shrink_to_fit();
    Ok(cloud)
}

/// A frame's name, camera and depth path: what its clouds are made of besides the depth.
pub(crate) fn parts(frame: &Frame) -> (&str, &Camera, &Path) {
    (&frame.name, &frame.camera, frame.depth.path())
}

/// The measured points of a frame given by [`parts`].
pub(crate) fn source_cloud(
    frame: (&str, &Camera, &Path),
    depth: &geometry::DepthMap,
    config: &OverlapConfig,
) -> Result<SurfaceCloud> {
    cloud(frame, depth, config.sampling, config.normal_support(), 0)
}

/// The frame's surface, searched for other frames' points.
pub fn build_target(frame: &Frame, config: &OverlapConfig) -> Result<IndexedSurface> {
    target_from_depth(parts(frame), &frame.load_depth()?, config)
}

/// How a reprojection measure samples its source: every `stride`-th pixel of the depth map,
/// resized first to a long side of `resize` pixels when given.
pub(crate) type Sampling = (u32, Option<u32>);

/// The distinct samplings of `config`'s reprojection measures, in order.
pub(crate) fn reprojection_samplings(config: &OverlapConfig) -> Vec<Sampling> {
    let mut samplings: Vec<Sampling> =
        config.measures.iter().filter_map(|m| Some((m.reprojection()?.stride, m.resize()))).collect();
    samplings.sort_unstable();
    samplings.dedup();
    samplings
}

/// `depth` and `frame`'s camera, resized to a long side of `side` as MapAnything does.
fn resized(frame: &Frame, depth: &DepthMap, side: u32) -> Result<(DepthMap, Camera)> {
    geometry::resize_like_mapanything(depth, &frame.camera, side)
        .map_err(|e| ScenesError::geometry(frame.depth.path(), e))
}

/// A target's depth maps for the measures on request: its own, and one per long side that
/// `samplings` ([`reprojection_samplings`]) resize to, each resized once per target build.
pub(crate) struct TargetDepth {
    full: DepthMap,
    resized: Vec<(u32, (DepthMap, Camera))>,
}

impl TargetDepth {
    pub(crate) fn new(frame: &Frame, full: DepthMap, samplings: &[Sampling]) -> Result<Self> {
        let mut sides: Vec<u32> = samplings.iter().filter_map(|&(_, resize)| resize).collect();
        sides.sort_unstable();
        sides.dedup();
        let resized =
            sides.into_iter().map(|side| Ok((side, resized(frame, &full, side)?))).collect::<Result<_>>()?;
        Ok(Self { full, resized })
    }

    /// The map of `frame` (this target) and its camera that a measure resizing to `resize`
    /// (or not) reads.
    pub(crate) fn at<'a>(
        &'a self,
        frame: &'a Frame,
        resize: Option<u32>,
    ) -> Option<(&'a DepthMap, &'a Camera)> {
        match resize {
            None => Some((&self.full, &frame.camera)),
            Some(side) => self.resized.iter().find(|(s, _)| *s == side).map(|(_, (d, c))| (d, c)),
        }
    }
}

/// A frame's depth samples for each of [`reprojection_samplings`].
pub(crate) fn reprojection_sources(
    frame: &Frame,
    depth: &DepthMap,
    config: &OverlapConfig,
) -> Result<Vec<ReprojectionSource>> {
    reprojection_samplings(config)
        .into_iter()
        .map(|(stride, resize)| {
            let small = resize.map(|side| resized(frame, depth, side)).transpose()?;
            let (depth, camera) = small.as_ref().map_or((depth, &frame.camera), |(d, c)| (d, c));
            ReprojectionSource::new(depth, camera, stride)
                .map_err(|e| ScenesError::geometry(frame.depth.path(), e))
        })
        .collect()
}

/// Bytes the reprojection sources of an image of `image_pixels` pixels hold (at most).
pub(crate) fn reprojection_bytes(image_pixels: u64, config: &OverlapConfig) -> u64 {
    let pixels = |resize: Option<u32>| resize.map_or(image_pixels, |l| u64::from(l) * u64::from(l));
    reprojection_samplings(config).iter().map(|&(s, resize)| pixels(resize) / u64::from(s * s) * 4).sum()
}
/// The searched surface of a frame given by [`parts`] and its depth map.
pub(crate) fn target_from_depth(
    frame: (&str, &Camera, &Path),
    depth: &geometry::DepthMap,
    config: &OverlapConfig,
) -> Result<IndexedSurface> {
    let salt = if config.target_sampling == config.sampling { 0 } else { TARGET_SALT };
    let cloud = cloud(frame, depth, config.target_sampling, config.normal_support(), salt)?;
    let (_, camera, _) = frame;
    Ok(IndexedSurface::new(cloud, camera))
}

/// Loads `frame` once and surveys it; keeps the source points when `keep_source`.
/// `cell` is the side of the pruning grid ([`OverlapConfig::footprint_cell`]).
pub fn survey(
    frame: &Frame,
    config: &OverlapConfig,
    cell: f32,
    keep_source: bool,
    coarse: bool,
) -> Result<FrameSurvey> {
    let depth = frame.load_depth()?;
    let path = frame.depth.path();
    let frustum =
        Frustum::new(frame.camera, 0.0, config.frustum_far).map_err(|e| ScenesError::geometry(path, e))?;
    // Every valid pixel bounds the searched points, whatever the target sample.
    let all = cloud(parts(frame), &depth, PointSampling::All, None, 0)?;
    let target_footprint = Footprint::of(&all.points, cell).dilated();
    let source = if config.sampling == PointSampling::All && !config.nso.weighting.needs_normals() {
        all
    } else {
        drop(all);
        source_cloud(parts(frame), &depth, config)?
    };
    let reprojection = keep_source.then(|| reprojection_sources(frame, &depth, config)).transpose()?;
    let coarse = coarse.then(|| SurfaceCloud {
        points: source.points.iter().step_by(COARSE_STRIDE).copied().collect(),
        normals: source.normals.iter().step_by(COARSE_STRIDE).copied().collect(),
        valid_pixels: source.valid_pixels,
        pixels: source.pixels.iter().step_by(COARSE_STRIDE).copied().collect(),
        depths: source.depths.iter().step_by(COARSE_STRIDE).copied().collect(),
    });
    Ok(FrameSurvey {
        source_points: source.len() as u32,
        valid_pixels: source.valid_pixels as u32,
        image_pixels: frame.camera.width * frame.camera.height,
        source_footprint: Footprint::of(&source.points, cell),
        max_radius: config.nso.radius.max_over(&source),
        source: keep_source.then_some(source),
        reprojection,
        coarse,
        frustum,
        target_footprint,
        fingerprint: fingerprint(frame, &depth),
    })
}

/// Bytes a source cloud of `points` points holds (points and normals, 12 each; pixel index
/// and depth, 4 each).
pub(crate) fn source_bytes(points: u64) -> u64 {
    points * 32
}

/// Bytes a searched surface of an image of `image_pixels` pixels needs at most while it is
/// built (depth map, the full cloud with normals and pixel indices, the pixel lookup, the
/// index): measured ~60 per pixel, with room for allocator slack.
pub(crate) fn target_peak_bytes(image_pixels: u64) -> u64 {
    image_pixels * 96
}
