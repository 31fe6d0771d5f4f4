use std::path::PathBuf;

use thiserror::Error;

/// Errors of the scenes crate. Every variant names the file it is about. The underlying
/// error is part of the message and deliberately not a `source`, so that a printed chain
/// (`{:#}`) says it once.
#[derive(Debug, Error)]
pub enum ScenesError {
    #[error("{path}: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    #[error("{path}:{line}: {message}")]
    Parse { path: PathBuf, line: usize, message: String },
    #[error("{path}: cannot decode image: {error}")]
    Image { path: PathBuf, error: image::ImageError },
    #[error("{path}: {error}")]
    Geometry { path: PathBuf, error: geometry::GeometryError },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("{path}: unsupported: {message}")]
    Unsupported { path: PathBuf, message: String },
}

impl ScenesError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), error: source }
    }

    pub fn parse(path: impl Into<PathBuf>, line: usize, message: impl Into<String>) -> Self {
        Self::Parse { path: path.into(), line, message: message.into() }
    }

    pub fn invalid(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Invalid { path: path.into(), message: message.into() }
    }

    pub fn geometry(path: impl Into<PathBuf>, source: geometry::GeometryError) -> Self {
        Self::Geometry { path: path.into(), error: source }
    }
}

/// Result alias of the scenes crate.
pub type Result<T, E = ScenesError> = std::result::Result<T, E>;
