//! The model crate's errors.
use std::path::{Path, PathBuf};

/// Everything that can go wrong while building, training, loading or evaluating a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// libtorch reported an error (its text is the message, not a `source`, so a printed
    /// chain says it once).
    #[error("libtorch: {0}")]
    Torch(tch::TchError),
    /// A file could not be read or written, or its content is wrong.
    #[error("{}: {message}", path.display())]
    File { path: PathBuf, message: String },
    /// A configuration that cannot work (an unknown backbone, D = 0, an empty split, …).
    #[error("invalid configuration: {0}")]
    Config(String),
    /// Training data that cannot be used (NaN overlaps, names without images, …).
    #[error("training data: {0}")]
    Data(String),
    /// Ground truth names a frame that the scene does not have.
    #[error("frame `{frame}` of the ground truth is not in the scene {}", scene.display())]
    FrameNotInScene { frame: String, scene: PathBuf },
    /// A box was asked of a model that embeds vectors.
    #[error("this model embeds vectors; enclosure and concentration need a box model")]
    NotABoxModel,
    /// The PyTorch reference of `bench train` printed no result (its stderr is the message).
    #[error("PyTorch run failed: {0}")]
    PyTorchRun(String),
    /// The box algebra refused a value.
    #[error(transparent)]
    Boxes(#[from] boxes::BoxesError),
    /// A scene file could not be read.
    #[error(transparent)]
    Scenes(#[from] scenes::ScenesError),
}

impl From<tch::TchError> for ModelError {
    fn from(e: tch::TchError) -> Self {
        ModelError::Torch(e)
    }
}

impl ModelError {
    pub(crate) fn file(path: &Path, message: impl std::fmt::Display) -> Self {
        ModelError::File { path: path.to_owned(), message: message.to_string() }
    }
}

/// The model crate's result type.
pub type Result<T, E = ModelError> = std::result::Result<T, E>;
