//! MegaDepth: `<scene>/dense*/` folders with `imgs/`, `depths/*.h5` and a COLMAP model.

use std::path::{Path, PathBuf};

use super::colmap::{find_model_dir, read_colmap_model};
use super::folder_name;
use crate::depth_io::megadepth_h5_size;
use crate::error::{Result, ScenesError};
use crate::frame::{DepthSource, Scene, Units};

/// Reads one MegaDepth `dense*` folder: the (undistorted, pinhole) COLMAP model in `sparse/`
/// (text or binary; `sparse/0/` or the folder itself also work), images `imgs/<name>` and
/// depth `depths/<name without extension>.h5` (see [`read_megadepth_h5`](crate::read_megadepth_h5)).
/// Every image needs its depth file. The camera size is the depth map's (read from the HDF5
/// metadata only), and the intrinsics are rescaled from the SfM image size to it. Frames are
/// named by image name. The scene is named `<scene>/<dense folder>`.
pub fn read_megadepth(dense_dir: &Path) -> Result<Scene> {
    let model = read_colmap_model(&find_model_dir(dense_dir)?)?;
    let depth_dir = dense_dir.join("depths");
    let frames = model.frames(&dense_dir.join("imgs"), |image| {
        let stem = Path::new(&image.name).file_stem().unwrap_or_default();
        let path = depth_dir.join(stem).with_extension("h5");
        let (w, h) = megadepth_h5_size(&path)?;
        Ok((DepthSource::MegaDepthH5(path), w, h))
    })?;
    let resolved = dense_dir.canonicalize().unwrap_or_else(|_| dense_dir.to_path_buf());
    let name = match resolved.parent() {
        Some(scene) => format!("{}/{}", folder_name(scene), folder_name(&resolved)),
        None => folder_name(&resolved),
    };
    let tracks = Some(model.tracks()?);
    Ok(Scene { name, root: dense_dir.to_path_buf(), frames, units: Units::Arbitrary, tracks })
}

/// Reads every `dense*` folder of a MegaDepth scene folder (e.g. `0015/dense0`, `0015/dense1`),
/// in name order, with [`read_megadepth`].
pub fn read_megadepth_scene(scene_dir: &Path) -> Result<Vec<Scene>> {
    let entries = std::fs::read_dir(scene_dir).map_err(|e| ScenesError::io(scene_dir, e))?;
    let mut dense: Vec<PathBuf> = entries
        .map(|e| e.map(|e| e.path()).map_err(|e| ScenesError::io(scene_dir, e)))
        .collect::<Result<Vec<_>>>()?
        .into_iter()
        .filter(|p| {
            p.is_dir() && p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("dense"))
        })
        .collect();
    if dense.is_empty() {
        return Err(ScenesError::invalid(scene_dir, "no dense* folders"));
    }
    dense.sort();
    dense.iter().map(|d| read_megadepth(d)).collect()
}
