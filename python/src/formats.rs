//! What the files of other tools (LoFTR's and D2-Net's scene-info files) are made from: an
//! `overlap` output's matrix, the central match of each pair, atomic writes.

use std::collections::HashMap;
use std::path::PathBuf;

use numpy::{IntoPyArray, PyArray2};
use pyo3::prelude::*;
use rayon::prelude::*;

use crate::scene::{frame_named, Scene};
use crate::{scenes_error, value_error};

/// (names, NSO n×n) of an `overlap` output folder, dense or sparse (NaN where unknown), or
/// of an `nso.npy` with its names file.
#[pyfunction]
pub(crate) fn _read_overlap_matrix<'py>(
    py: Python<'py>,
    path: PathBuf,
) -> PyResult<(Vec<String>, Bound<'py, PyArray2<f32>>)> {
    let (matrix, _) = py
        .detach(|| scenes::pairs::read_measure_matrix(&path, scenes::Measure::Nso))
        .map_err(scenes_error)?;
    let n = matrix.len();
    let values =
        numpy::ndarray::Array2::from_shape_vec((n, n), matrix.values.clone()).map_err(value_error)?;
    Ok((matrix.names, values.into_pyarray(py)))
}

/// The central match ([`geometry::central_match`]) of each (a, b) pair of frame names: n × 4,
/// `[x_a, y_a, x_b, y_b]` with pixel centres at +0.5, NaN where a has none in b. Each first
/// frame's depth is read once for the pairs that follow it.
#[pyfunction]
pub(crate) fn _central_matches<'py>(
    py: Python<'py>,
    scene: &Scene,
    pairs: Vec<(String, String)>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let scene = &scene.inner;
    let frames: Vec<(&scenes::Frame, &scenes::Frame)> = pairs
        .iter()
        .map(|(a, b)| Ok((frame_named(scene, a)?, frame_named(scene, b)?)))
        .collect::<PyResult<_>>()?;
    // Runs of pairs with one first frame, each run a task.
    let mut runs: Vec<std::ops::Range<usize>> = Vec::new();
    for (i, (a, _)) in frames.iter().enumerate() {
        match runs.last_mut() {
            Some(run) if frames[run.start].0.name == a.name => run.end = i + 1,
            _ => runs.push(i..i + 1),
        }
    }
    let mut orders: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
    for (a, _) in &frames {
        let size = (a.camera.width, a.camera.height);
        orders.entry(size).or_insert_with(|| geometry::pixels_by_centre(size.0, size.1));
    }
    let matches: Vec<[f64; 4]> = py
        .detach(|| -> scenes::Result<Vec<Vec<[f64; 4]>>> {
            runs.par_iter()
                .map(|run| {
                    let first = frames[run.start].0;
                    let depth_a = first.load_depth()?;
                    let order = &orders[&(first.camera.width, first.camera.height)];
                    frames[run.clone()]
                        .iter()
                        .map(|(a, b)| {
                            let depth_b = b.load_depth()?;
                            let found =
                                geometry::central_match((&depth_a, &a.camera), (&depth_b, &b.camera), order);
                            Ok(found.unwrap_or([f64::NAN; 4]))
                        })
                        .collect()
                })
                .collect()
        })
        .map_err(scenes_error)?
        .into_iter()
        .flatten()
        .collect();
    let n = matches.len();
    let values = numpy::ndarray::Array2::from_shape_vec((n, 4), matches.into_iter().flatten().collect())
        .map_err(value_error)?;
    Ok(values.into_pyarray(py))
}

/// Writes `data` to `path` atomically: a temporary file beside it, renamed over it.
#[pyfunction]
pub(crate) fn _write_bytes_atomic(py: Python<'_>, path: PathBuf, data: Vec<u8>) -> PyResult<()> {
    py.detach(|| scenes::atomic::write_bytes_atomic(&path, &data)).map_err(scenes_error)
}
