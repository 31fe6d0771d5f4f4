//! The native half of the `boxoverlap` Python package: thin PyO3 wrappers over the pure-Rust
//! crates (`geometry`, `scenes`, `boxes`), one module per domain (surfaces, scenes, embeddings,
//! the files of other tools). Arrays arrive with the
//! dtypes and shapes the Python half (`boxoverlap/__init__.py`) has already made them; long
//! calls release the GIL.

mod args;
mod embeddings;
mod formats;
mod scene;
mod surfaces;

use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyValueError};
use pyo3::prelude::*;

use crate::embeddings::{_nbo, _relation, _relation_margin, _relative_scale, Gallery};
use crate::formats::{_central_matches, _read_overlap_matrix, _write_bytes_atomic};
use crate::scene::{_open_scene, _overlap_matrix, _surface_scales, Frame, Scene};
use crate::surfaces::{_cloud, _frustum_overlap, _normals, _nso};

pub(crate) fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

pub(crate) fn scenes_error(e: scenes::ScenesError) -> PyErr {
    match &e {
        scenes::ScenesError::Io { error, .. } if error.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        scenes::ScenesError::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => value_error(e),
    }
}

pub(crate) fn boxes_error(e: boxes::BoxesError) -> PyErr {
    match &e {
        boxes::BoxesError::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => value_error(e),
    }
}

#[pymodule]
fn _boxoverlap(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // The defaults the CLI has, from the one place that holds them.
    m.add("DEFAULT_POINTS", scenes::ground_truth::DEFAULT_POINTS)?;
    m.add("DEFAULT_FRUSTUM_FAR", scenes::ground_truth::DEFAULT_FRUSTUM_FAR)?;
    m.add("CENTRAL_MATCH_TOLERANCE", geometry::CENTRAL_MATCH_TOLERANCE)?;
    m.add_function(wrap_pyfunction!(_nso, m)?)?;
    m.add_function(wrap_pyfunction!(_frustum_overlap, m)?)?;
    m.add_function(wrap_pyfunction!(_cloud, m)?)?;
    m.add_function(wrap_pyfunction!(_normals, m)?)?;
    m.add_function(wrap_pyfunction!(_open_scene, m)?)?;
    m.add_function(wrap_pyfunction!(_overlap_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(_surface_scales, m)?)?;
    m.add_function(wrap_pyfunction!(_read_overlap_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(_central_matches, m)?)?;
    m.add_function(wrap_pyfunction!(_write_bytes_atomic, m)?)?;
    m.add_function(wrap_pyfunction!(_nbo, m)?)?;
    m.add_function(wrap_pyfunction!(_relation, m)?)?;
    m.add_function(wrap_pyfunction!(_relation_margin, m)?)?;
    m.add_function(wrap_pyfunction!(_relative_scale, m)?)?;
    m.add_class::<Scene>()?;
    m.add_class::<Frame>()?;
    m.add_class::<Gallery>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
