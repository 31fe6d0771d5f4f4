use std::path::PathBuf;

/// Everything that can go wrong while drawing or writing a picture.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// plotters failed to draw (its text is the message, not a `source`: plotters' error is
    /// generic over the backend's error type, so only its message is kept).
    #[error("drawing failed: {0}")]
    Draw(String),
    /// The font embedded in the crate does not load.
    #[error("the embedded font does not load")]
    Font,
    /// plotters drew something other than expected (no `</svg>`, a bitmap of the wrong size).
    #[error("{0}")]
    Backend(&'static str),
    /// A photo for a thumbnail could not be opened or its format read (`what`: "open",
    /// "read"; the message names the file).
    #[error("{}: cannot {what} the image: {error}", path.display())]
    ReadImage { path: PathBuf, what: &'static str, error: std::io::Error },
    /// A photo for a thumbnail could not be decoded (the message names the file).
    #[error("{}: cannot decode the image: {error}", path.display())]
    DecodeImage { path: PathBuf, error: image::ImageError },
    /// A result to draw has no image file.
    #[error("gallery image `{name}` is not in {}", folder.display())]
    MissingImage { name: String, folder: PathBuf },
    /// An image could not be encoded (into the PNG, or as the SVG's embedded PNG or JPEG).
    #[error(transparent)]
    Encode(#[from] image::ImageError),
    /// A picture could not be written (the message names the file).
    #[error(transparent)]
    Output(#[from] scenes::ScenesError),
}

impl<E: std::error::Error + Send + Sync> From<plotters::drawing::DrawingAreaErrorKind<E>> for PlotError {
    fn from(e: plotters::drawing::DrawingAreaErrorKind<E>) -> Self {
        PlotError::Draw(e.to_string())
    }
}

/// This crate's result type.
pub type Result<T, E = PlotError> = std::result::Result<T, E>;
