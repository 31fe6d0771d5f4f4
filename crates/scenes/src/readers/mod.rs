//! Readers of posed RGB-D data sets. Every reader yields [`Frame`](crate::Frame)s with
//! intrinsics in COLMAP's pixel convention (the centre of pixel (u, v) at (u + 0.5, v + 0.5))
//! and `world_from_camera` poses, collected into a [`Scene`](crate::Scene):
//!
//! - [`read_frame_folder`]: one folder of `frame-NNNNNN.{color,depth,pose}` files (the
//!   7-Scenes layout of `shared/data/7scenes-redkitchen`, and the synthetic scenes);
//! - [`read_seven_scenes`]: an original 7-Scenes scene with `seq-XX` folders and its splits;
//! - [`read_tum`]: a TUM RGB-D sequence, associating depth, colour and ground truth by time;
//! - [`read_colmap_model`] and [`read_colmap_workspace`]: COLMAP sparse models (text or
//!   binary) and dense workspaces; [`read_colmap_sparse`]: a sparse model alone, as a scene
//!   without depth for the SfM measures;
//! - [`read_megadepth`] and [`read_megadepth_scene`]: MegaDepth `dense*` folders.
//!
//! Intrinsics whose pixel centres sit at integers (7-Scenes, TUM) are shifted by +0.5 on read;
//! COLMAP's (and so MegaDepth's) are already in this convention.

mod colmap;
mod folder;
mod megadepth;
mod text;
mod tum;

pub use colmap::{
    read_colmap_model, read_colmap_sparse, read_colmap_workspace, CameraModel, ColmapCamera, ColmapDepthKind,
    ColmapImage, ColmapModel, ColmapPoint3D, ModelFormat, Point2D, TrackElement,
};
pub use folder::{
    read_frame_folder, read_frame_folder_with, read_intrinsics, read_seven_scenes, FolderOptions,
    SevenScenes, MILLIMETRES_PER_METRE, SEVEN_SCENES_INTRINSICS,
};
pub use megadepth::{read_megadepth, read_megadepth_scene};
pub use tum::{read_tum, tum_intrinsics, TumOptions, TUM_MAX_TIME_DIFFERENCE};

use std::path::Path;

use crate::error::{Result, ScenesError};

/// Maps `items` in parallel; the error returned is that of the first failing item, so that
/// messages do not depend on thread timing.
fn par_try_map<T: Sync, U: Send>(items: &[T], f: impl Fn(&T) -> Result<U> + Sync + Send) -> Result<Vec<U>> {
    use rayon::prelude::*;
    items.par_iter().map(f).collect::<Vec<_>>().into_iter().collect()
}

/// Width and height of an image from its header, without decoding the pixels.
fn image_size(path: &Path) -> Result<(u32, u32)> {
    image::ImageReader::open(path)
        .map_err(|e| ScenesError::io(path, e))?
        .into_dimensions()
        .map_err(|error| ScenesError::Image { path: path.into(), error })
}

/// Errors naming `path` unless it is an existing file.
fn require_file(path: &Path, what: &str) -> Result<()> {
    if path.is_file() {
        Ok(())
    } else {
        Err(ScenesError::io(
            path,
            std::io::Error::new(std::io::ErrorKind::NotFound, format!("{what} not found")),
        ))
    }
}

/// The final component of `path` (after resolving `.` and `..`), for scene names.
fn folder_name(path: &Path) -> String {
    let resolved = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    resolved.file_name().map_or_else(|| resolved.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// The data set layouts [`open_scene`] reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SceneFormat {
    /// Guess from the files present.
    #[default]
    Auto,
    /// `frame-NNNNNN.{color.png|jpg, depth.png, pose.txt}` + `camera-intrinsics.txt`.
    Folder,
    /// Original 7-Scenes: `seq-XX/` folders with `TrainSplit.txt` / `TestSplit.txt`.
    SevenScenes,
    /// TUM RGB-D: `rgb.txt`, `depth.txt`, `groundtruth.txt`.
    Tum,
    /// A COLMAP dense workspace: `sparse/`, `images/`, `stereo/depth_maps/`.
    Colmap,
    /// A MegaDepth `dense*` folder: `imgs/`, `depths/*.h5`, `sparse/`.
    Megadepth,
    /// A COLMAP sparse model alone, without depth maps: the SfM measures only.
    ColmapSparse,
}

impl bounds::Choice for SceneFormat {
    const WHAT: &'static str = "scene format";
    const CHOICES: &'static [(&'static str, &'static str, Self)] = &[
        ("auto", "Guess from the files present", Self::Auto),
        (
            "folder",
            "`frame-NNNNNN.{color.png|jpg, depth.png, pose.txt}` + `camera-intrinsics.txt` (the redkitchen \
             folder, the synthetic scenes)",
            Self::Folder,
        ),
        (
            "seven-scenes",
            "Original 7-Scenes: `seq-XX/` folders with `TrainSplit.txt` / `TestSplit.txt`",
            Self::SevenScenes,
        ),
        ("tum", "TUM RGB-D: `rgb.txt`, `depth.txt`, `groundtruth.txt`", Self::Tum),
        ("colmap", "A COLMAP dense workspace: `sparse/`, `images/`, `stereo/depth_maps/`", Self::Colmap),
        ("megadepth", "A MegaDepth `dense*` folder: `imgs/`, `depths/*.h5`, `sparse/`", Self::Megadepth),
        (
            "colmap-sparse",
            "A COLMAP sparse model alone (`cameras`, `images`, `points3D`, here or in `sparse/` or \
             `sparse/0/`; any camera model): no depth maps, so only the SfM measures (`overlap --measure sfm`, `sfm-scale`, `sfm-count`)",
            Self::ColmapSparse,
        ),
    ];
}

bounds::choice_text!(SceneFormat);

/// The choices some layouts offer when opened by [`open_scene_with`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OpenOptions {
    /// Which dense depth maps of a COLMAP workspace to read.
    pub colmap_depth: ColmapDepthKind,
    /// Intrinsics and depth units of a folder of frames (other layouts refuse them).
    pub folder: FolderOptions,
}

/// Opens `path` as a scene in `format` with the default [`OpenOptions`] (7-Scenes: train and
/// test frames together; COLMAP: geometric depth maps). Refuses a missing path, an
/// undetectable layout and a scene without frames, by name.
pub fn open_scene(path: &Path, format: SceneFormat) -> Result<crate::Scene> {
    open_scene_with(path, format, &OpenOptions::default())
}

/// [`open_scene`] with the layouts' choices made in `options`.
pub fn open_scene_with(path: &Path, format: SceneFormat, options: &OpenOptions) -> Result<crate::Scene> {
    if !path.exists() {
        return Err(ScenesError::io(
            path,
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder"),
        ));
    }
    let format = if format == SceneFormat::Auto { detect_format(path)? } else { format };
    if !matches!(format, SceneFormat::Auto | SceneFormat::Folder)
        && options.folder != FolderOptions::default()
    {
        let name = bounds::Choice::name(format);
        return Err(ScenesError::invalid(
            path,
            format!(
                "intrinsics and a depth scale apply to folders of frame-NNNNNN files; this is a {name} \
                 scene, whose files give both"
            ),
        ));
    }
    let scene = match format {
        SceneFormat::Auto | SceneFormat::Folder => read_frame_folder_with(path, None, &options.folder)?,
        SceneFormat::SevenScenes => {
            let s = read_seven_scenes(path, None)?;
            let mut all = s.train;
            all.frames.extend(s.test.frames);
            all
        }
        SceneFormat::Tum => read_tum(path, &TumOptions::default())?,
        SceneFormat::Colmap => read_colmap_workspace(path, options.colmap_depth)?,
        SceneFormat::Megadepth => read_megadepth(path)?,
        SceneFormat::ColmapSparse => read_colmap_sparse(path)?,
    };
    if scene.frames.is_empty() {
        return Err(ScenesError::invalid(path, "the scene has no frames"));
    }
    Ok(scene)
}

/// The layout of the data set at `path`, from the files present.
pub fn detect_format(path: &Path) -> Result<SceneFormat> {
    let has = |p: &str| path.join(p).exists();
    // Frames without camera-intrinsics.txt (given by the caller) count too, in either folder.
    let frames_in = |dir: &Path| {
        std::fs::read_dir(dir).is_ok_and(|entries| {
            entries.filter_map(std::result::Result::ok).any(|e| {
                e.file_name().to_str().is_some_and(|n| n.starts_with("frame-") && n.ends_with(".pose.txt"))
            })
        })
    };
    let folder = has("camera-intrinsics.txt")
        || has("data/camera-intrinsics.txt")
        || frames_in(path)
        || frames_in(&path.join("data"));
    Ok(if folder {
        SceneFormat::Folder
    } else if has("TrainSplit.txt") {
        SceneFormat::SevenScenes
    } else if has("groundtruth.txt") && has("depth.txt") {
        SceneFormat::Tum
    } else if has("depths") && has("imgs") {
        SceneFormat::Megadepth
    } else if has("stereo") && has("sparse") {
        SceneFormat::Colmap
    } else if colmap::find_model_dir(path).is_ok() {
        SceneFormat::ColmapSparse
    } else {
        return Err(ScenesError::invalid(
            path,
            "cannot tell the data set layout; pass a format (folder, seven-scenes, tum, colmap, megadepth, \
             colmap-sparse)",
        ));
    })
}
