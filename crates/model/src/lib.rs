//! Box and vector embeddings of images on libtorch (tch): backbones, heads, the
//! differentiable box algebra, training with checkpoints and resume, and the paper's
//! Table-1 metrics.
//!
//! The box algebra here mirrors the pure-Rust [`boxes`] crate (hard, smoothed, Gumbel), which
//! is what galleries and queries use; `tests/algebra.rs` checks that both give the same numbers.
// User-controlled values never reach an unwrap; the few invariants that do are marked.
#![warn(clippy::unwrap_used, clippy::expect_used)]

pub mod algebra;
pub mod backbone;
pub mod bench;
pub mod checkpoint;
pub mod crops;
pub mod data;
pub mod descriptor;
pub mod efficientnet;
pub mod error;
pub mod infer;
pub mod metrics;
pub mod net;
pub mod optim;
pub mod table;
pub mod targets;
pub mod tensors;
pub mod train;
pub mod train_set;

pub use algebra::BoxVolume;
pub use backbone::BackboneKind;
pub use error::{ModelError, Result};
pub use metrics::{Metrics, PairPrediction};
pub use net::{Embedding, HeadKind, NetConfig, OverlapNet};
pub use targets::{OverlapTargets, Target};
