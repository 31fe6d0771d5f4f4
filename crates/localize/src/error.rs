use std::path::PathBuf;

/// Everything that can go wrong while localizing one query.
#[derive(Debug, thiserror::Error)]
pub enum LocalizeError {
    /// An OpenCV call failed (its text is the message, not a `source`, so a printed chain
    /// says it once).
    #[error("OpenCV: {0}")]
    OpenCv(opencv::Error),
    /// An image could not be read (missing, unreadable or empty).
    #[error("cannot read image {path}: {message}")]
    Image { path: PathBuf, message: String },
    /// A frame's depth could not be loaded.
    #[error("depth of {frame}: {error}")]
    Depth { frame: String, error: scenes::ScenesError },
    /// Not enough correspondences for PnP (or for the ratio test).
    #[error("too few matches: {0}")]
    TooFewMatches(usize),
    /// RANSAC found no pose.
    #[error("PnP RANSAC found no pose ({matches} matches)")]
    PnpFailed { matches: usize },
    /// The frames or scores given do not fit the run (the message says which and why).
    #[error("{0}")]
    Selection(String),
    /// A configuration value is out of range.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// A geometric value (intrinsics, pose) was invalid.
    #[error(transparent)]
    Geometry(#[from] geometry::GeometryError),
    /// An output could not be written (the message names the file).
    #[error(transparent)]
    Output(#[from] scenes::ScenesError),
    /// A CSV record could not be formed.
    #[error("CSV: {0}")]
    Csv(#[from] csv::Error),
    /// The summary could not be serialized.
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// An output folder could not be created.
    #[error("cannot create {}: {error}", path.display())]
    CreateDir { path: PathBuf, error: std::io::Error },
    /// Two rows of the table would write one hloc poses file.
    #[error(
        "two rows would write {}/{stem}.txt: give the --model names that differ in letters or digits",
        dir.display()
    )]
    SameRowFile { dir: PathBuf, stem: String },
}

impl From<opencv::Error> for LocalizeError {
    fn from(e: opencv::Error) -> Self {
        LocalizeError::OpenCv(e)
    }
}

/// This crate's result type.
pub type Result<T, E = LocalizeError> = std::result::Result<T, E>;
