//! Scenes and their frames, and ground truth over a scene (`overlap_matrix`,
//! `surface_scales`).

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;
use scenes::ground_truth::{GroundTruth, InMemory, JobOptions, MemoryBudget, OverlapJob, Shard};

use crate::args::*;
use crate::{scenes_error, value_error};

/// One frame of a scene.
#[pyclass(frozen, module = "boxoverlap")]
pub(crate) struct Frame {
    inner: scenes::Frame,
}

#[pymethods]
impl Frame {
    /// Unique within its scene (e.g. `frame-000123`).
    #[getter]
    fn name(&self) -> &str {
        &self.inner.name
    }

    /// The colour image.
    #[getter]
    fn image(&self) -> PathBuf {
        self.inner.image.clone()
    }

    /// The depth file.
    #[getter]
    fn depth_path(&self) -> PathBuf {
        self.inner.depth.path().to_path_buf()
    }

    /// The depth image's (width, height).
    #[getter]
    fn size(&self) -> (u32, u32) {
        (self.inner.camera.width, self.inner.camera.height)
    }

    /// 3×3 intrinsics of the depth image, pixel (u, v) centred at (u + 0.5, v + 0.5).
    #[getter]
    #[allow(non_snake_case)]
    fn K<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let k = &self.inner.camera.intrinsics;
        numpy::ndarray::arr2(&[[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]]).into_pyarray(py)
    }

    /// 4×4 world_from_camera.
    #[getter]
    fn pose<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let m = self.inner.camera.world_from_camera.to_matrix4();
        Array2::from_shape_fn((4, 4), |(i, j)| m[(i, j)]).into_pyarray(py)
    }

    /// The depth map in scene units (H×W float32, 0 where invalid), checked against the size.
    fn depth<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let d = py.detach(|| self.inner.load_depth()).map_err(scenes_error)?;
        let (w, h) = (d.width() as usize, d.height() as usize);
        Ok(Array2::from_shape_vec((h, w), d.into_values()).expect("h × w values").into_pyarray(py))
    }

    fn __repr__(&self) -> String {
        format!("Frame({:?}, {}×{})", self.inner.name, self.inner.camera.width, self.inner.camera.height)
    }
}

/// A posed RGB-D scene ([`scenes::readers::open_scene`]).
#[pyclass(frozen, module = "boxoverlap")]
pub(crate) struct Scene {
    pub(crate) inner: scenes::Scene,
}

#[pymethods]
impl Scene {
    #[getter]
    fn name(&self) -> &str {
        &self.inner.name
    }

    #[getter]
    fn root(&self) -> PathBuf {
        self.inner.root.clone()
    }

    /// `"metric"` (metres) or `"arbitrary"` (a reconstruction's own units).
    #[getter]
    fn units(&self) -> &'static str {
        match self.inner.units {
            scenes::Units::Metric => "metric",
            scenes::Units::Arbitrary => "arbitrary",
        }
    }

    #[getter]
    fn frames(&self) -> Vec<Frame> {
        self.inner.frames.iter().map(|f| Frame { inner: f.clone() }).collect()
    }

    #[getter]
    fn names(&self) -> Vec<String> {
        self.inner.frames.iter().map(|f| f.name.clone()).collect()
    }

    fn __len__(&self) -> usize {
        self.inner.frames.len()
    }

    fn __getitem__(&self, key: &Bound<'_, PyAny>) -> PyResult<Frame> {
        let frame = if let Ok(i) = key.extract::<isize>() {
            let n = self.inner.frames.len() as isize;
            let j = if i < 0 { i + n } else { i };
            // IndexError, as a sequence's: `for frame in scene` ends there.
            let frame = (0..n).contains(&j).then(|| &self.inner.frames[j as usize]).ok_or_else(|| {
                pyo3::exceptions::PyIndexError::new_err(format!("frame {i} of a scene of {n} frames"))
            })?;
            Some(frame)
        } else {
            let name: String = key.extract()?;
            self.inner.frame(&name)
        };
        frame.map(|f| Frame { inner: f.clone() }).ok_or_else(|| {
            pyo3::exceptions::PyKeyError::new_err(format!("{key} is not a frame of {}", self.inner.name))
        })
    }

    /// The frames in order.
    fn __iter__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyIterator>> {
        let frames: Vec<Frame> = self.inner.frames.iter().map(|f| Frame { inner: f.clone() }).collect();
        pyo3::types::PyList::new(py, frames)?.as_any().try_iter()
    }

    fn __repr__(&self) -> String {
        format!("Scene({:?}, {} frames, {})", self.inner.name, self.inner.frames.len(), self.units())
    }
}

#[pyfunction]
#[pyo3(signature = (path, format, depth_maps, k = None, depth_scale = None))]
pub(crate) fn _open_scene(
    py: Python<'_>,
    path: PathBuf,
    format: &str,
    depth_maps: &str,
    k: Option<PyReadonlyArray2<'_, f64>>,
    depth_scale: Option<f64>,
) -> PyResult<Scene> {
    let format: scenes::readers::SceneFormat = format.parse().map_err(value_error)?;
    let intrinsics = k.map(|k| intrinsics(&k, "K")).transpose()?;
    let options = scenes::readers::OpenOptions {
        colmap_depth: depth_maps.parse().map_err(value_error)?,
        folder: scenes::readers::FolderOptions { intrinsics, depth_units_per_metre: depth_scale },
    };
    let inner =
        py.detach(|| scenes::readers::open_scene_with(&path, format, &options)).map_err(scenes_error)?;
    Ok(Scene { inner })
}

pub(crate) fn frame_named<'a>(scene: &'a scenes::Scene, name: &str) -> PyResult<&'a scenes::Frame> {
    scene.frame(name).ok_or_else(|| value_error(format!("{name} is not a frame of {}", scene.name)))
}

/// The geometric relative scale of each (x, y) pair of frame names
/// ([`scenes::ground_truth::pair_scales`]), NaN where x shares no point with y.
#[pyfunction]
pub(crate) fn _surface_scales<'py>(
    py: Python<'py>,
    scene: &Scene,
    pairs: Vec<(String, String)>,
    radius: Option<&Bound<'_, PyAny>>,
    points: Option<&Bound<'_, PyAny>>,
    target_points: Option<&Bound<'_, PyAny>>,
    seed: &Bound<'_, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let scene = &scene.inner;
    let config = overlap_config(scene.units, radius, "cos01", points, target_points, None, None, seed)?;
    let mut frames: Vec<&scenes::Frame> = Vec::new();
    let mut index = std::collections::HashMap::new();
    let mut slot = |name: &str| -> PyResult<usize> {
        if let Some(&i) = index.get(name) {
            return Ok(i);
        }
        frames.push(frame_named(scene, name)?);
        index.insert(name.to_owned(), frames.len() - 1);
        Ok(frames.len() - 1)
    };
    let by_index: Vec<(usize, usize)> =
        pairs.iter().map(|(x, y)| Ok((slot(x)?, slot(y)?))).collect::<PyResult<_>>()?;
    let scales = py
        .detach(|| scenes::ground_truth::pair_scales(&frames, &by_index, &config, &|| ()))
        .map_err(scenes_error)?;
    Ok(scales.into_iter().map(|s| s.map_or(f64::NAN, |s| s.scale)).collect::<Vec<_>>().into_pyarray(py))
}

/// Frame names and two n×n matrices, as `overlap_matrix` returns them.
type Matrices<'py> = (Vec<String>, Bound<'py, PyArray2<f32>>, Bound<'py, PyArray2<f32>>);

/// `measure` (`sfm`, `sfm-scale` or `sfm-count`) of a sparse model alone, from its tracks, and a frustum
/// matrix of NaN (no depth range to truncate frustums with).
fn tracks_only_matrix<'py>(
    py: Python<'py>,
    scene: &scenes::Scene,
    frames: &[&scenes::Frame],
    measure: scenes::Measure,
) -> PyResult<Matrices<'py>> {
    let tracks = scene.tracks.as_ref().filter(|_| measure.needs_tracks()).ok_or_else(|| {
        value_error(format!(
            "measure {measure} needs depth maps; {} is a sparse model alone: use measure=\"sfm\" or \"sfm-scale\"",
            scene.name
        ))
    })?;
    let sfm = scenes::ground_truth::SfmMatrices::compute(frames, tracks, geometry::SfmConventions::Nan)
        .map_err(scenes_error)?;
    let n = frames.len();
    let array = |values: Vec<f32>| -> PyResult<Bound<'py, PyArray2<f32>>> {
        Ok(Array2::from_shape_vec((n, n), values).map_err(value_error)?.into_pyarray(py))
    };
    let values = sfm.matrix(measure).values;
    Ok((sfm.names, array(values)?, array(vec![f32::NAN; n * n])?))
}

/// The overlap job of `boxoverlap overlap` on a scene: (names, `measure` n×n (NSO by
/// default), frustum n×n).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
pub(crate) fn _overlap_matrix<'py>(
    py: Python<'py>,
    scene: &Scene,
    frames: Option<Vec<String>>,
    radius: Option<&Bound<'_, PyAny>>,
    weighting: &str,
    points: Option<&Bound<'_, PyAny>>,
    target_points: Option<&Bound<'_, PyAny>>,
    normal_support: Option<&Bound<'_, PyAny>>,
    frustum_far: Option<f64>,
    memory: Option<&str>,
    seed: &Bound<'_, PyAny>,
    progress: bool,
    measure: &str,
) -> PyResult<Matrices<'py>> {
    let scene = &scene.inner;
    let measure: scenes::Measure = measure.parse().map_err(|e| value_error(format!("measure: {e}")))?;
    let mut config = overlap_config(
        scene.units,
        radius,
        weighting,
        points,
        target_points,
        normal_support,
        frustum_far,
        seed,
    )?;
    config.measures = scenes::Measure::extras(&[measure]);
    let chosen: Vec<&scenes::Frame> = match &frames {
        None => scene.frames.iter().collect(),
        Some(names) => names.iter().map(|n| frame_named(scene, n)).collect::<PyResult<_>>()?,
    };
    let memory = match memory {
        Some(text) => MemoryBudget::parse(text).map_err(value_error)?,
        None => MemoryBudget::for_this_machine(),
    };
    let options = JobOptions { memory, ..JobOptions::default() };
    if scene.is_tracks_only() {
        return tracks_only_matrix(py, scene, &chosen, measure);
    }
    let truth = py.detach(|| -> PyResult<GroundTruth> {
        let job = OverlapJob::prepare_with_tracks(chosen, scene.tracks.as_ref(), config, options, &|| ())
            .map_err(scenes_error)?;
        // A Python call has nothing to resume: no log, the results stay in memory.
        let total = job.shard_pairs(Shard::WHOLE).max(1);
        let counted = AtomicU64::new(0);
        let tick = |n: u64| {
            let before = counted.fetch_add(n, Ordering::Relaxed);
            // A line at every 5 %, not per pair.
            if progress && (before * 20 / total) != ((before + n) * 20 / total) {
                eprint!("\rboxoverlap: {} of {total} directed pairs", before + n);
            }
        };
        let (results, _stats) =
            job.run(Shard::WHOLE, &mut InMemory, Default::default(), &tick).map_err(scenes_error)?;
        if progress {
            eprintln!();
        }
        Ok(GroundTruth { names: job.names(), pairs: job.pairs().to_vec(), results })
    })?;
    truth.check().map_err(scenes_error)?;
    let n = truth.names.len();
    let array = |m: scenes::Measure| -> PyResult<Bound<'py, PyArray2<f32>>> {
        let values = Array2::from_shape_vec((n, n), truth.matrix_of(m).values).map_err(value_error)?;
        Ok(values.into_pyarray(py))
    };
    Ok((truth.names.clone(), array(measure)?, array(scenes::Measure::Frustum)?))
}
