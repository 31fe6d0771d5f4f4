//! COLMAP sparse models (text and binary), their conversion into frames, and dense workspaces.

mod binary;
mod text;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use geometry::{Camera, Intrinsics, Pose};

use crate::depth_io::colmap_bin_size;
use crate::error::{Result, ScenesError};
use crate::frame::{DepthSource, Frame, Scene, Units};

/// COLMAP's camera models, with COLMAP's numeric ids as discriminants.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CameraModel {
    /// f, cx, cy
    SimplePinhole = 0,
    /// fx, fy, cx, cy
    Pinhole = 1,
    /// f, cx, cy, k
    SimpleRadial = 2,
    /// f, cx, cy, k1, k2
    Radial = 3,
    /// fx, fy, cx, cy, k1, k2, p1, p2
    OpenCv = 4,
    /// fx, fy, cx, cy, k1, k2, k3, k4
    OpenCvFisheye = 5,
    /// fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6
    FullOpenCv = 6,
    /// fx, fy, cx, cy, omega
    Fov = 7,
    /// f, cx, cy, k
    SimpleRadialFisheye = 8,
    /// f, cx, cy, k1, k2
    RadialFisheye = 9,
    /// fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, sx1, sy1
    ThinPrismFisheye = 10,
    /// fx, fy, cx, cy, k0…k5, p0, p1, s0…s3
    RadTanThinPrismFisheye = 11,
}

impl CameraModel {
    /// Every model, in id order.
    pub const ALL: [CameraModel; 12] = [
        Self::SimplePinhole,
        Self::Pinhole,
        Self::SimpleRadial,
        Self::Radial,
        Self::OpenCv,
        Self::OpenCvFisheye,
        Self::FullOpenCv,
        Self::Fov,
        Self::SimpleRadialFisheye,
        Self::RadialFisheye,
        Self::ThinPrismFisheye,
        Self::RadTanThinPrismFisheye,
    ];

    /// COLMAP's numeric model id (as stored in `cameras.bin`).
    pub fn id(self) -> i32 {
        self as i32
    }

    pub fn from_id(id: i32) -> Option<Self> {
        usize::try_from(id).ok().and_then(|i| Self::ALL.get(i).copied())
    }

    /// COLMAP's model name (as written in `cameras.txt`).
    pub fn name(self) -> &'static str {
        self.spec().0
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// How many parameters the model takes.
    pub fn num_params(self) -> usize {
        self.spec().1
    }

    /// Name, parameter count, and — for the perspective models, which are pinholes when their
    /// distortion parameters are 0 — whether they start with one focal length (f, cx, cy)
    /// rather than two (fx, fy, cx, cy).
    fn spec(self) -> (&'static str, usize, Option<bool>) {
        match self {
            Self::SimplePinhole => ("SIMPLE_PINHOLE", 3, Some(true)),
            Self::Pinhole => ("PINHOLE", 4, Some(false)),
            Self::SimpleRadial => ("SIMPLE_RADIAL", 4, Some(true)),
            Self::Radial => ("RADIAL", 5, Some(true)),
            Self::OpenCv => ("OPENCV", 8, Some(false)),
            Self::OpenCvFisheye => ("OPENCV_FISHEYE", 8, None),
            Self::FullOpenCv => ("FULL_OPENCV", 12, Some(false)),
            Self::Fov => ("FOV", 5, None),
            Self::SimpleRadialFisheye => ("SIMPLE_RADIAL_FISHEYE", 4, None),
            Self::RadialFisheye => ("RADIAL_FISHEYE", 5, None),
            Self::ThinPrismFisheye => ("THIN_PRISM_FISHEYE", 12, None),
            Self::RadTanThinPrismFisheye => ("RAD_TAN_THIN_PRISM_FISHEYE", 16, None),
        }
    }
}

impl std::fmt::Display for CameraModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A camera of a COLMAP model. `params` has exactly `model.num_params()` values.
#[derive(Debug, Clone, PartialEq)]
pub struct ColmapCamera {
    pub id: u32,
    pub model: CameraModel,
    pub width: u64,
    pub height: u64,
    pub params: Vec<f64>,
}

impl ColmapCamera {
    /// `[fx, fy, cx, cy]` (COLMAP's, already in this crate's pixel convention) of a
    /// `SIMPLE_PINHOLE` or `PINHOLE` camera, or of a `SIMPLE_RADIAL`, `RADIAL`, `OPENCV` or
    /// `FULL_OPENCV` camera whose distortion parameters are all exactly 0; `None` for any
    /// other camera (fisheye and FOV models are not pinholes even without distortion).
    pub fn pinhole_params(&self) -> Option<[f64; 4]> {
        let (_, _, shared_focal) = self.model.spec();
        let shared_focal = shared_focal?;
        let (k, distortion) = self.params.split_at(if shared_focal { 3 } else { 4 });
        if distortion.iter().any(|&d| d != 0.0) {
            return None;
        }
        Some(if shared_focal { [k[0], k[0], k[1], k[2]] } else { [k[0], k[1], k[2], k[3]] })
    }
}

/// One 2D feature of an image, and the 3D point it observes if any.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point2D {
    pub xy: [f64; 2],
    pub point3d_id: Option<u64>,
}

/// A registered image of a COLMAP model. `qvec` (w, x, y, z) and `tvec` are COLMAP's
/// world→camera transform.
#[derive(Debug, Clone, PartialEq)]
pub struct ColmapImage {
    pub id: u32,
    pub qvec: [f64; 4],
    pub tvec: [f64; 3],
    pub camera_id: u32,
    pub name: String,
    pub points2d: Vec<Point2D>,
}

impl ColmapImage {
    /// The camera-to-world pose: COLMAP's world→camera (`qvec`, `tvec`) inverted.
    pub fn world_from_camera(&self) -> geometry::Result<Pose> {
        Ok(Pose::from_quaternion(self.qvec, self.tvec)?.inverse())
    }
}

/// One observation of a 3D point: image id and index into that image's `points2d`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrackElement {
    pub image_id: u32,
    pub point2d_idx: u32,
}

/// A triangulated point of a COLMAP model.
#[derive(Debug, Clone, PartialEq)]
pub struct ColmapPoint3D {
    pub id: u64,
    pub xyz: [f64; 3],
    pub rgb: [u8; 3],
    pub error: f64,
    pub track: Vec<TrackElement>,
}

/// Whether a model was read from `.txt` or `.bin` files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelFormat {
    Text,
    Binary,
}

impl ModelFormat {
    fn extension(self) -> &'static str {
        match self {
            Self::Text => "txt",
            Self::Binary => "bin",
        }
    }
}

/// A COLMAP sparse model, keyed by ids, with the folder and format it was read from.
#[derive(Debug, Clone, PartialEq)]
pub struct ColmapModel {
    pub cameras: BTreeMap<u32, ColmapCamera>,
    pub images: BTreeMap<u32, ColmapImage>,
    pub points3d: BTreeMap<u64, ColmapPoint3D>,
    pub dir: PathBuf,
    pub format: ModelFormat,
}

/// Reads a COLMAP sparse model folder: `cameras`, `images` and `points3D`, binary (`.bin`,
/// little-endian, the layout of COLMAP's `read_write_model`) when `cameras.bin` exists, else
/// text (`.txt`). Every camera model is parsed and its parameter count checked; images must
/// refer to defined cameras and have unit quaternions (to 5%).
pub fn read_colmap_model(dir: &Path) -> Result<ColmapModel> {
    let format = if dir.join("cameras.bin").is_file() { ModelFormat::Binary } else { ModelFormat::Text };
    let mut model = ColmapModel {
        cameras: BTreeMap::new(),
        images: BTreeMap::new(),
        points3d: BTreeMap::new(),
        dir: dir.to_path_buf(),
        format,
    };
    let (cameras, images, points) = (model.file("cameras"), model.file("images"), model.file("points3D"));
    match format {
        ModelFormat::Text => {
            model.cameras = text::read_cameras(&cameras)?;
            model.images = text::read_images(&images, &model.cameras)?;
            model.points3d = text::read_points3d(&points)?;
        }
        ModelFormat::Binary => {
            model.cameras = binary::read_cameras(&cameras)?;
            model.images = binary::read_images(&images, &model.cameras)?;
            model.points3d = binary::read_points3d(&points)?;
        }
    }
    Ok(model)
}

impl ColmapModel {
    /// The path of one of the model's files (`cameras`, `images`, `points3D`).
    pub fn file(&self, stem: &str) -> PathBuf {
        self.dir.join(format!("{stem}.{}", self.format.extension()))
    }

    /// One frame per image, sorted by image name: image `image_dir/<name>`, pose inverted to
    /// `world_from_camera`, and the depth source and its size (width, height) that `depth`
    /// gives for the image. When the depth's size differs from the COLMAP camera's, the
    /// intrinsics are rescaled to it. Cameras that are not pinholes (see
    /// [`ColmapCamera::pinhole_params`]) are refused: undistort the images first.
    pub fn frames<F>(&self, image_dir: &Path, depth: F) -> Result<Vec<Frame>>
    where
        F: Fn(&ColmapImage) -> Result<(DepthSource, u32, u32)> + Sync + Send,
    {
        let mut images: Vec<&ColmapImage> = self.images.values().collect();
        images.sort_by(|a, b| a.name.cmp(&b.name));
        super::par_try_map(&images, |image| {
            let (k, sfm_width, sfm_height) = self.pinhole_camera(image.camera_id)?;
            let (source, width, height) = depth(image)?;
            let k = k.scaled(f64::from(width) / sfm_width as f64, f64::from(height) / sfm_height as f64);
            let world_from_camera = image.world_from_camera().map_err(|e| {
                ScenesError::invalid(self.file("images"), format!("image {} ({}): {e}", image.id, image.name))
            })?;
            Ok(Frame {
                name: image.name.clone(),
                image: image_dir.join(&image.name),
                depth: source,
                camera: Camera { intrinsics: k, width, height, world_from_camera },
            })
        })
    }

    /// The validated pinhole intrinsics and size of camera `id`.
    fn pinhole_camera(&self, id: u32) -> Result<(Intrinsics, u64, u64)> {
        let path = self.file("cameras");
        let camera = self
            .cameras
            .get(&id)
            .ok_or_else(|| ScenesError::invalid(&path, format!("camera {id} is not defined")))?;
        let [fx, fy, cx, cy] = camera.pinhole_params().ok_or_else(|| ScenesError::Unsupported {
            path: path.clone(),
            message: format!(
                "camera {id} uses the {} model{}; only pinhole cameras can be used: undistort the images first \
                 (COLMAP `image_undistorter`)",
                camera.model,
                if camera.model.spec().2.is_some() { " with non-zero distortion" } else { "" }
            ),
        })?;
        let k = Intrinsics::new(fx, fy, cx, cy)
            .map_err(|e| ScenesError::invalid(&path, format!("camera {id}: {e}")))?;
        if camera.width == 0 || camera.height == 0 {
            return Err(ScenesError::invalid(
                &path,
                format!("camera {id} has size {}×{}", camera.width, camera.height),
            ));
        }
        Ok((k, camera.width, camera.height))
    }
}

/// Which of COLMAP's dense depth maps to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ColmapDepthKind {
    /// `<image>.geometric.bin`, filtered for multi-view consistency.
    #[default]
    Geometric,
    /// `<image>.photometric.bin`.
    Photometric,
}

/// Reads a COLMAP dense workspace (the output of `image_undistorter` + `patch_match_stereo`):
/// the sparse model in `sparse/` (or `sparse/0/`), images in `images/`, depth maps
/// `stereo/depth_maps/<image name>.{geometric,photometric}.bin`. Every image needs its depth
/// map; the camera size is the depth map's (read from its header), with the intrinsics
/// rescaled when the map is smaller than the image.
pub fn read_colmap_workspace(workspace: &Path, kind: ColmapDepthKind) -> Result<Scene> {
    let model = read_colmap_model(&find_model_dir(workspace)?)?;
    let suffix = match kind {
        ColmapDepthKind::Geometric => "geometric",
        ColmapDepthKind::Photometric => "photometric",
    };
    let depth_dir = workspace.join("stereo").join("depth_maps");
    let frames = model.frames(&workspace.join("images"), |image| {
        let path = depth_dir.join(format!("{}.{suffix}.bin", image.name));
        let (w, h) = colmap_bin_size(&path)?;
        Ok((DepthSource::ColmapBin(path), w, h))
    })?;
    Ok(Scene {
        name: super::folder_name(workspace),
        root: workspace.to_path_buf(),
        frames,
        units: Units::Arbitrary,
    })
}

/// The folder holding a model under `dir`: `dir/sparse`, `dir/sparse/0` or `dir` itself.
pub(crate) fn find_model_dir(dir: &Path) -> Result<PathBuf> {
    [dir.join("sparse"), dir.join("sparse").join("0"), dir.to_path_buf()]
        .into_iter()
        .find(|d| ["cameras.bin", "cameras.txt"].iter().any(|f| d.join(f).is_file()))
        .ok_or_else(|| {
            ScenesError::invalid(
                dir,
                "no COLMAP model (cameras.bin or cameras.txt) in sparse/, sparse/0/ or here",
            )
        })
}
