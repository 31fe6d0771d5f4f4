//! Posed RGB-D data sets in and out: readers for 7-Scenes-style folders, original 7-Scenes,
//! TUM RGB-D, COLMAP sparse models and dense depth, MegaDepth; the synthetic scene renderer;
//! splits and pair lists.
// User-controlled values never reach an unwrap; the few invariants that do are marked.
#![warn(clippy::unwrap_used, clippy::expect_used)]

pub mod atomic;
pub mod bench;
mod depth_io;
mod error;
mod frame;
pub mod ground_truth;
pub mod images;
pub mod localization;
mod measure;
pub mod pairs;
pub mod readers;
pub mod retrieval;
pub mod split;
pub mod synth;

pub use depth_io::{read_colmap_bin, read_megadepth_h5, read_png16, write_png16};
pub use error::{Result, ScenesError};
pub use frame::{DepthSource, Frame, Scene, Units};
pub use measure::{Measure, MeasureValues, SceneTracks};
pub use split::Split;

/// The CSV cell of an optional number: six decimals, empty when absent (queries.csv, the
/// evaluation tables).
pub fn csv_number(value: Option<f64>) -> String {
    value.map_or(String::new(), |v| format!("{v:.6}"))
}
