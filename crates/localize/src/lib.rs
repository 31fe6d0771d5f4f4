//! Camera relocalization from a retrieved gallery frame, as in the paper's Table 2: SIFT
//! features (OpenCV defaults), FLANN matching with Lowe's ratio test, gallery keypoints lifted
//! to 3D with the gallery frame's depth and pose, `solvePnPRansac`, and pose errors against
//! the true query pose. Retrieval helpers that need no model (by pose, by time, random, by a
//! score matrix) pick the gallery frame; [`refine_by_pose`] re-localizes against the gallery
//! view nearest to a first estimate.
//!
//! Pixel conventions: [`geometry::Intrinsics`] put pixel centres at (u + 0.5, v + 0.5)
//! (COLMAP); OpenCV puts them at integers. Keypoint coordinates returned by OpenCV are
//! shifted by +0.5 before they become rays, and the K handed to OpenCV has cx, cy shifted by
//! −0.5.
// User-controlled values never reach an unwrap; the few invariants that do are marked.
#![warn(clippy::unwrap_used, clippy::expect_used)]

mod error;
mod features;
mod lift;
mod matching;
mod pipeline;
mod pnp;
mod pose_error;
pub mod protocol;
pub mod recall;
mod refine;
pub mod retrieval;

pub use error::{LocalizeError, Result};
pub use features::{colour_intrinsics, detect, ColourIntrinsics, Features};
pub use lift::{lift_gallery, GalleryPoints};
pub use matching::{match_features, MatchParams};
pub use pipeline::{
    localize_detected, localize_query, localize_query_pooled, DetectedQuery, GalleryCache, LocalizeConfig,
    Query, QueryResult, Timings,
};
pub use pnp::{solve_pnp, PnpParams, PnpSolution};
pub use pose_error::{pose_errors, PoseErrors};
pub use refine::{refine_by_pose, PosedGallery, Refined, REFINE_ROUNDS};
