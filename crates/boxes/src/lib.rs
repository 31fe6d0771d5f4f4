//! Box embeddings for image overlap (Rau et al., ECCV 2020): box algebra (hard, smoothed as
//! in the released models, Gumbel), normalized box overlap (NBO), the relation and relative
//! scale of two images, an exact top-k gallery index, top-k retrieval over box and vector
//! galleries, its benchmark, and the gallery file format. Pure Rust: no libtorch, no OpenCV.
// User-controlled values never reach an unwrap; the few invariants that do are marked.
#![warn(clippy::unwrap_used, clippy::expect_used)]

pub mod algebra;
pub mod bench;
pub mod error;
pub mod gallery;
pub mod index;
pub mod relation;
pub mod retrieve;

pub use algebra::{hard_nbo, smooth_nbo, BoxEmbedding, GumbelParams};
pub use error::{BoxesError, Result};
pub use gallery::{file_stamp, fnv1a64, EmbeddingKind, Gallery, PendingImages};
pub use index::{GalleryIndex, Hit, RankBy, Ranking, Strategy};
pub use relation::{
    relative_scale, Relation, RelationConfusion, RelationThresholds, RelativeScale, ScalePolicy, CLEAR_MARGIN,
};
pub use retrieve::vector_overlap;
