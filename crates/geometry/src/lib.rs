//! Geometry of posed RGB-D frames: cameras, rigid poses, depth maps, back-projection,
//! surface normals, the normalized surface overlap (NSO), the frustum-overlap baseline, the
//! geometric relative scale of two frames, and the field's other overlap measures:
//! reprojection covisibility of depth maps and SfM covisibility of sparse tracks.
//!
//! Conventions used throughout (see `../shared/DESIGN.md`):
//! - poses are `world_from_camera` rigid transforms; camera axes x right, y down, z forward;
//! - image coordinates follow COLMAP: (0, 0) is the top-left *corner* of the first pixel,
//!   so the centre of pixel (u, v) is at (u + 0.5, v + 0.5). Readers of data sets whose
//!   intrinsics put pixel centres at integers (OpenCV, TUM, 7-Scenes) shift cx, cy by +0.5;
//! - depth is z-depth in metres (or the data set's units); 0 or non-finite is invalid.
// User-controlled values never reach an unwrap; the few invariants that do are marked.
#![warn(clippy::unwrap_used, clippy::expect_used)]

mod camera;
mod cells;
mod central_match;
mod cloud;
mod depth;
mod error;
mod footprint;
mod frustum;
mod neighbours;
mod normals;
mod nso;
mod pose;
mod radius;
mod reprojection;
mod scale;
mod sfm;
mod surface;

pub use camera::{Camera, Intrinsics};
pub use cells::{CellGrid, CellOverlap};
pub use central_match::{central_match, pixels_by_centre, CENTRAL_MATCH_TOLERANCE};
pub use cloud::{CloudOptions, PointSampling, SurfaceCloud};
pub use depth::DepthMap;
pub use error::{GeometryError, Result};
pub use footprint::Footprint;
pub use frustum::{frustum_overlap, frustum_overlap_monte_carlo, ConvexPolyhedron, Frustum};
pub use neighbours::{BruteForce, CloudIndex, KdTree, Neighbour, NeighbourIndex, PixelIndex, VoxelGrid};
pub use normals::{NormalSupport, DEPTH_JUMP};
pub use nso::{
    directed_overlap, pair_overlap, DirectedOverlap, NormalWeighting, NsoParams, PairOverlap, BATCH_QUERIES,
    QUERY_BYTES,
};
pub use pose::{Pose, RIGIDITY_TOLERANCE};
pub use radius::Radius;
pub use reprojection::{
    reprojection_covisibility, resize_like_mapanything, Covisibility, Denominator, DepthTest, InvalidTarget,
    ReprojectionOptions, ReprojectionSource,
};
pub use scale::{surface_scale, SurfaceScale};
pub use sfm::{
    sfm_covisibility, synthetic_model, SfmConventions, SfmCovisibility, SfmDenominator, SfmImage, SfmOptions,
};
pub use surface::IndexedSurface;

/// A 3D point or direction in single precision (clouds are large; poses stay f64).
pub type Point3 = [f32; 3];
