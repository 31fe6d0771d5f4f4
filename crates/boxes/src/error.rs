use std::path::PathBuf;

use thiserror::Error;

/// Errors of the boxes crate.
#[derive(Debug, Error)]
pub enum BoxesError {
    #[error("invalid box: {0}")]
    InvalidBox(String),
    #[error("dimension mismatch: expected {expected}, got {got}")]
    DimensionMismatch { expected: usize, got: usize },
    #[error("the gallery is empty")]
    EmptyGallery,
    #[error("k must be at least 1")]
    ZeroK,
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    #[error("relative scale is undefined: {0}")]
    ScaleUndefined(String),
    #[error(
        "gallery {path} was made by checkpoint {found:?}, not by {expected:?}; embed it again with that \
         checkpoint or query with the one that made it"
    )]
    CheckpointMismatch { path: PathBuf, expected: String, found: String },
    #[error("gallery {path}: {reason}")]
    CorruptGallery { path: PathBuf, reason: String },
    #[error("gallery: image name {0:?} is already in the gallery")]
    DuplicateName(String),
    #[error("gallery holds {found} embeddings, not {expected}")]
    WrongKind { expected: String, found: String },
    /// The OS error is part of the message, not a `source`, so a printed chain says it once.
    #[error("{path}: {error}")]
    Io { path: PathBuf, error: std::io::Error },
}

impl BoxesError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        BoxesError::Io { path: path.into(), error: source }
    }

    pub(crate) fn corrupt(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        BoxesError::CorruptGallery { path: path.into(), reason: reason.into() }
    }
}

/// Result alias of the boxes crate.
pub type Result<T, E = BoxesError> = std::result::Result<T, E>;
