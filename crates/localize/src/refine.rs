//! Pose-guided re-retrieval: a first pose, from whatever frame retrieval picked, says where
//! the query was taken; the map's poses then give the gallery view nearest to it, which an
//! appearance-based ranking need not put first. Localizing against that view, and again from
//! the new pose, converges in a round or two.

use geometry::Pose;
use scenes::Frame;

use crate::pipeline::{localize_query, GalleryCache, LocalizeConfig, Query, QueryResult};
use crate::retrieval;

/// Rounds of [`refine_by_pose`] at most.
pub const REFINE_ROUNDS: usize = 3;

/// Gallery frames with their poses gathered once, for searches by pose.
#[derive(Debug, Clone)]
pub struct PosedGallery<'a> {
    frames: Vec<&'a Frame>,
    poses: Vec<Pose>,
}

impl<'a> PosedGallery<'a> {
    pub fn new(frames: Vec<&'a Frame>) -> Self {
        let poses = frames.iter().map(|f| f.camera.world_from_camera).collect();
        Self { frames, poses }
    }

    pub fn frames(&self) -> &[&'a Frame] {
        &self.frames
    }

    /// `world_from_camera` of each frame, in the same order.
    pub fn poses(&self) -> &[Pose] {
        &self.poses
    }

    /// The frame with the camera centre nearest to `pose` among those looking within
    /// `max_angle_deg` of it ([`retrieval::by_pose`]).
    pub fn nearest(&self, pose: &Pose, max_angle_deg: f64) -> Option<&'a Frame> {
        retrieval::by_pose(pose, &self.poses, 1, max_angle_deg).map(|g| self.frames[g])
    }
}

/// What [`refine_by_pose`] ended with.
#[derive(Debug, Clone)]
pub struct Refined {
    /// The last localization PnP solved (the first one when nothing better was found); its
    /// timings add up the first localization's and every round's.
    pub result: QueryResult,
    /// The frames localized against before `result`'s, the first localization's first; empty
    /// when the first pose stays.
    pub path: Vec<String>,
    /// Seconds spent searching the gallery by pose.
    pub search_seconds: f64,
}

/// Refines `first`, a localization of `query`: the gallery camera nearest to its estimate
/// (centre, viewing direction within `max_angle_deg`) is localized against, and again from
/// that pose, until the nearest camera is one already tried, PnP fails on it, or
/// [`REFINE_ROUNDS`] have run. A first localization without an estimate stays as it is.
pub fn refine_by_pose(
    query: &Query<'_>,
    first: &QueryResult,
    gallery: &PosedGallery<'_>,
    max_angle_deg: f64,
    cfg: &LocalizeConfig,
    cache: &GalleryCache,
) -> Refined {
    let mut current = first.clone();
    let mut tried = vec![first.gallery.clone()];
    let (mut timings, mut search_seconds) = (first.timings, 0.0);
    for _ in 0..REFINE_ROUNDS {
        let Some(estimate) = current.estimate else { break };
        let started = std::time::Instant::now();
        let nearest = gallery.nearest(&estimate, max_angle_deg);
        search_seconds += started.elapsed().as_secs_f64();
        let Some(frame) = nearest.filter(|f| !tried.contains(&f.name)) else { break };
        tried.push(frame.name.clone());
        let next = localize_query(query, frame, cfg, cache);
        timings += next.timings;
        if next.estimate.is_none() {
            break;
        }
        current = next;
    }
    let path = tried.into_iter().take_while(|name| *name != current.gallery).collect();
    Refined { result: QueryResult { timings, ..current }, path, search_seconds }
}
