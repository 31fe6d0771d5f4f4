use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

use geometry::{Camera, Pose};
use scenes::Frame;

use crate::error::{LocalizeError, Result};
use crate::features::{detect, ColourIntrinsics};
use crate::lift::{lift_gallery, GalleryPoints};
use crate::matching::{match_features, MatchParams};
use crate::pnp::{solve_pnp, PnpParams};
use crate::pose_error::{pose_errors, PoseErrors};

/// Everything that decides one localization.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalizeConfig {
    /// Resize factor of the query image before detection (pre-scaling; 1 = none).
    pub query_scale: f64,
    /// Resize factor of the gallery image before detection (1 = none).
    pub gallery_scale: f64,
    /// Colour intrinsics of both images (default: the depth K).
    pub colour: ColourIntrinsics,
    pub matching: MatchParams,
    pub pnp: PnpParams,
}

impl Default for LocalizeConfig {
    fn default() -> Self {
        Self {
            query_scale: 1.0,
            gallery_scale: 1.0,
            colour: ColourIntrinsics::default(),
            matching: MatchParams::default(),
            pnp: PnpParams::default(),
        }
    }
}

/// Seconds spent per stage of one query.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Timings {
    /// SIFT on the query, plus on the gallery frame and its lifting when not cached.
    pub features: f64,
    pub matching: f64,
    pub pnp: f64,
}

impl Timings {
    pub fn total(&self) -> f64 {
        self.features + self.matching + self.pnp
    }
}

impl std::ops::AddAssign for Timings {
    /// Stage by stage, for work that runs several localizations.
    fn add_assign(&mut self, other: Timings) {
        self.features += other.features;
        self.matching += other.matching;
        self.pnp += other.pnp;
    }
}

/// The outcome of one query; failures are recorded, not raised.
#[derive(Debug, Clone)]
pub struct QueryResult {
    pub query: String,
    pub gallery: String,
    /// The estimated `world_from_camera`, when PnP succeeded.
    pub estimate: Option<Pose>,
    /// Errors against the query's true pose, when PnP succeeded and the pose is known.
    pub errors: Option<PoseErrors>,
    /// Ratio-test matches with a 3D point.
    pub matches: usize,
    /// RANSAC inliers.
    pub inliers: usize,
    /// Why this query has no estimate.
    pub failure: Option<String>,
    pub timings: Timings,
}

/// Gallery features lifted to 3D, computed once per (frame, gallery scale, colour intrinsics)
/// and shared between threads: the first caller of a key computes it, concurrent callers of
/// the same key wait for that result. A gallery frame that fails (unreadable image, no depth)
/// is cached as its error message.
#[derive(Debug, Default)]
pub struct GalleryCache {
    entries: Mutex<HashMap<CacheKey, Arc<OnceLock<CachedGallery>>>>,
}

type CacheKey = (String, u64, String);
type CachedGallery = Result<Arc<GalleryPoints>, String>;

impl GalleryCache {
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of cached gallery frames.
    pub fn len(&self) -> usize {
        self.lock().len()
    }

    pub fn is_empty(&self) -> bool {
        self.lock().is_empty()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<CacheKey, Arc<OnceLock<CachedGallery>>>> {
        self.entries.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The lifted features of `frame`, computing them on first use.
    pub fn get(&self, frame: &Frame, cfg: &LocalizeConfig) -> CachedGallery {
        let key = (frame.name.clone(), cfg.gallery_scale.to_bits(), format!("{:?}", cfg.colour));
        // The map lock is held only to find the slot; the work runs outside it.
        let slot = Arc::clone(self.lock().entry(key).or_default());
        slot.get_or_init(|| build_gallery(frame, cfg).map(Arc::new).map_err(|e| e.to_string())).clone()
    }
}

fn build_gallery(frame: &Frame, cfg: &LocalizeConfig) -> Result<GalleryPoints> {
    let features = detect(&frame.image, &frame.camera, cfg.gallery_scale, cfg.colour)?;
    let depth =
        frame.load_depth().map_err(|error| LocalizeError::Depth { frame: frame.name.clone(), error })?;
    Ok(lift_gallery(frame, features, &depth))
}

/// An image to localize: its camera (intrinsics and size; the pose is not used) and, when
/// known, its true `world_from_camera` to measure errors against.
#[derive(Debug, Clone, Copy)]
pub struct Query<'a> {
    pub name: &'a str,
    pub image: &'a std::path::Path,
    pub camera: &'a Camera,
    pub truth: Option<&'a Pose>,
}

impl<'a> From<&'a Frame> for Query<'a> {
    /// A posed frame: its pose is the truth.
    fn from(frame: &'a Frame) -> Self {
        Query {
            name: &frame.name,
            image: &frame.image,
            camera: &frame.camera,
            truth: Some(&frame.camera.world_from_camera),
        }
    }
}

/// Localizes `query` against one retrieved `gallery` frame: SIFT on both (the gallery's from
/// `cache`), FLANN + ratio test, PnP RANSAC on the gallery's world points, and errors against
/// the query's true pose when it has one.
pub fn localize_query(
    query: &Query<'_>,
    gallery: &Frame,
    cfg: &LocalizeConfig,
    cache: &GalleryCache,
) -> QueryResult {
    localize_query_pooled(query, &[gallery], cfg, cache)
}

/// Localizes `query` against several retrieved gallery frames at once: the query's features
/// are matched against each frame's, and one PnP RANSAC runs on all the 2D–3D matches
/// together (the frames share one world frame). More of the query's surface is covered than
/// by any single frame, so the pose rests on more, and more spread out, inliers. The
/// result's `gallery` names the frames joined by `+`.
pub fn localize_query_pooled(
    query: &Query<'_>,
    galleries: &[&Frame],
    cfg: &LocalizeConfig,
    cache: &GalleryCache,
) -> QueryResult {
    let detected = DetectedQuery::detect(query, cfg);
    let mut result = localize_detected(query, &detected, galleries, cfg, cache);
    result.timings.features += detected.seconds;
    result
}

/// A query's SIFT features at one query scale and colour intrinsics, detected once for all
/// the gallery frames it is tried against.
#[derive(Debug)]
pub struct DetectedQuery {
    features: Result<crate::Features, String>,
    scale: f64,
    colour: ColourIntrinsics,
    /// Seconds the detection took.
    pub seconds: f64,
}

impl DetectedQuery {
    /// Detects `query`'s features at `cfg.query_scale` with `cfg.colour`.
    pub fn detect(query: &Query<'_>, cfg: &LocalizeConfig) -> Self {
        let start = Instant::now();
        let features =
            detect(query.image, query.camera, cfg.query_scale, cfg.colour).map_err(|e| e.to_string());
        Self { features, scale: cfg.query_scale, colour: cfg.colour, seconds: start.elapsed().as_secs_f64() }
    }

    /// Whether these features serve `cfg`.
    pub fn fits(&self, cfg: &LocalizeConfig) -> bool {
        self.scale == cfg.query_scale && self.colour == cfg.colour
    }
}

/// [`localize_query_pooled`] with the query's features already detected (for `cfg`); the
/// result's feature seconds cover the gallery frames only.
pub fn localize_detected(
    query: &Query<'_>,
    detected: &DetectedQuery,
    galleries: &[&Frame],
    cfg: &LocalizeConfig,
    cache: &GalleryCache,
) -> QueryResult {
    let names: Vec<&str> = galleries.iter().map(|g| g.name.as_str()).collect();
    let mut result = QueryResult {
        query: query.name.to_owned(),
        gallery: names.join("+"),
        estimate: None,
        errors: None,
        matches: 0,
        inliers: 0,
        failure: None,
        timings: Timings::default(),
    };
    if let Err(e) = run(query, detected, galleries, cfg, cache, &mut result) {
        result.failure = Some(e);
    }
    result
}

/// The state OpenCV's random generator starts each localization from.
const RNG_SEED: i32 = 0x5eed;

fn run(
    query: &Query<'_>,
    detected: &DetectedQuery,
    galleries: &[&Frame],
    cfg: &LocalizeConfig,
    cache: &GalleryCache,
    out: &mut QueryResult,
) -> Result<(), String> {
    if !detected.fits(cfg) {
        return Err(format!(
            "the query's features were detected at scale {} with {:?}, not for this localization",
            detected.scale, detected.colour
        ));
    }
    let start = Instant::now();
    let lifted: Vec<CachedGallery> = galleries.iter().map(|g| cache.get(g, cfg)).collect();
    out.timings.features = start.elapsed().as_secs_f64();
    let q = detected.features.as_ref().map_err(Clone::clone)?;
    // OpenCV's random state (FLANN's trees, RANSAC's samples) is per thread: seeded here, a
    // query's matches and pose do not depend on which queries its thread ran before.
    opencv::core::set_rng_seed(RNG_SEED).map_err(|e| e.to_string())?;

    // A frame that fails (unreadable, no features) is left out of the pool; the query fails
    // with the first such error only when no frame gave matches.
    let (mut image, mut world): (Vec<[f64; 2]>, Vec<[f64; 3]>) = (Vec::new(), Vec::new());
    let mut first_error = None;
    for g in lifted {
        let start = Instant::now();
        let matches = g.and_then(|g| {
            let m = match_features(q, &g.features, &cfg.matching).map_err(|e| e.to_string())?;
            Ok(m.into_iter().map(|(qi, gi)| (q.points[qi], g.world[gi])).collect::<Vec<_>>())
        });
        out.timings.matching += start.elapsed().as_secs_f64();
        match matches {
            Ok(pairs) => pairs.into_iter().for_each(|(p, w)| {
                image.push(p);
                world.push(w);
            }),
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    out.matches = image.len();
    if let (true, Some(e)) = (image.is_empty(), first_error) {
        return Err(e);
    }

    let start = Instant::now();
    let solved = solve_pnp(&image, &world, &q.intrinsics, &cfg.pnp);
    out.timings.pnp = start.elapsed().as_secs_f64();
    let solved = solved.map_err(|e| e.to_string())?;
    out.inliers = solved.inliers;
    out.estimate = Some(solved.world_from_camera);
    out.errors = query.truth.map(|truth| pose_errors(&solved.world_from_camera, truth));
    Ok(())
}
