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
    /// f, cx, cy, k (Fitzgibbon's one-parameter division model)
    SimpleDivision = 12,
    /// fx, fy, cx, cy, k
    Division = 13,
    /// f, cx, cy (equidistant fisheye without distortion)
    SimpleFisheye = 14,
    /// fx, fy, cx, cy
    Fisheye = 15,
    /// fx, fy, cx, cy, alpha, beta (enhanced unified camera model)
    Eucm = 16,
    /// w, h (a 360° × 180° spherical panorama)
    Equirectangular = 17,
}

impl CameraModel {
    /// Every model COLMAP 4 knows, in id order.
    pub const ALL: [CameraModel; 18] = [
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
        Self::SimpleDivision,
        Self::Division,
        Self::SimpleFisheye,
        Self::Fisheye,
        Self::Eucm,
        Self::Equirectangular,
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

    /// Name, parameter count and projection.
    fn spec(self) -> (&'static str, usize, Projection) {
        use Projection::{Fisheye, Perspective, Spherical};
        let one = |zero| Perspective { shared_focal: true, zero };
        let two = |zero| Perspective { shared_focal: false, zero };
        match self {
            Self::SimplePinhole => ("SIMPLE_PINHOLE", 3, one(3..3)),
            Self::Pinhole => ("PINHOLE", 4, two(4..4)),
            Self::SimpleRadial => ("SIMPLE_RADIAL", 4, one(3..4)),
            Self::Radial => ("RADIAL", 5, one(3..5)),
            Self::OpenCv => ("OPENCV", 8, two(4..8)),
            Self::OpenCvFisheye => ("OPENCV_FISHEYE", 8, Fisheye),
            Self::FullOpenCv => ("FULL_OPENCV", 12, two(4..12)),
            // FOV's distortion is a pinhole only as the limit ω → 0 (its formula is 0/0 there).
            Self::Fov => ("FOV", 5, Projection::Fov),
            Self::SimpleRadialFisheye => ("SIMPLE_RADIAL_FISHEYE", 4, Fisheye),
            Self::RadialFisheye => ("RADIAL_FISHEYE", 5, Fisheye),
            Self::ThinPrismFisheye => ("THIN_PRISM_FISHEYE", 12, Fisheye),
            Self::RadTanThinPrismFisheye => ("RAD_TAN_THIN_PRISM_FISHEYE", 16, Fisheye),
            // Division: x_d = f·X / (Z/2 + sqrt(Z²/4 − k·r²)) + c, the pinhole at k = 0.
            Self::SimpleDivision => ("SIMPLE_DIVISION", 4, one(3..4)),
            Self::Division => ("DIVISION", 5, two(4..5)),
            // Equidistant (r = f·θ): not a pinhole at any parameters.
            Self::SimpleFisheye => ("SIMPLE_FISHEYE", 3, Fisheye),
            Self::Fisheye => ("FISHEYE", 4, Fisheye),
            // EUCM divides by α·sqrt(β·(X² + Y²) + Z²) + (1 − α)·Z: the pinhole at α = 0, any β.
            Self::Eucm => ("EUCM", 6, two(4..5)),
            Self::Equirectangular => ("EQUIRECTANGULAR", 2, Spherical),
        }
    }
}

/// How a camera model maps rays to pixels, as far as telling pinholes apart needs.
#[derive(Debug, Clone)]
enum Projection {
    /// x = f·X/Z + c when the parameters in `zero` are all 0; the parameters start
    /// with one focal length (f, cx, cy) when `shared_focal`, else two (fx, fy, cx, cy).
    Perspective { shared_focal: bool, zero: std::ops::Range<usize> },
    /// A fisheye projection (θ-based), never a pinhole.
    Fisheye,
    /// COLMAP's FOV model.
    Fov,
    /// A spherical panorama.
    Spherical,
}

impl Projection {
    /// Why a camera of this projection is not a pinhole, for error messages.
    fn why_not_pinhole(&self) -> &'static str {
        match self {
            Self::Perspective { .. } => "with non-zero distortion",
            Self::Fisheye => "(a fisheye projection, not a pinhole at any parameters)",
            Self::Fov => "(the field-of-view model, not a pinhole)",
            Self::Spherical => "(a spherical panorama, not a pinhole)",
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
    /// `SIMPLE_PINHOLE` or `PINHOLE` camera, or of a perspective camera whose distortion
    /// parameters are all exactly 0 (`SIMPLE_RADIAL`, `RADIAL`, `OPENCV`, `FULL_OPENCV`,
    /// `SIMPLE_DIVISION`, `DIVISION`; `EUCM` with α = 0); `None` for any other camera
    /// (fisheye, FOV and spherical models are not pinholes even without distortion).
    pub fn pinhole_params(&self) -> Option<[f64; 4]> {
        let Projection::Perspective { shared_focal, zero } = self.model.spec().2 else {
            return None;
        };
        let p = &self.params;
        if p.len() < zero.end || p[zero].iter().any(|&d| d != 0.0) {
            return None;
        }
        Some(if shared_focal { [p[0], p[0], p[1], p[2]] } else { [p[0], p[1], p[2], p[3]] })
    }

    /// `[fx, fy, cx, cy]`, the leading parameters of every model but the panorama: its
    /// pinhole part, distortion left out. What a sparse model alone gives a frame (its tracks
    /// need no projection) and D2-Net's focal normaliser of the scale ratio, which is a
    /// ratio of depths over focal lengths and so unaffected by lens distortion.
    pub fn focal_and_centre(&self) -> Option<[f64; 4]> {
        let shared_focal = match self.model.spec().2 {
            Projection::Spherical => return None,
            Projection::Perspective { shared_focal, .. } => shared_focal,
            // The one-focal fisheyes start f, cx, cy; the others and FOV fx, fy, cx, cy.
            Projection::Fisheye | Projection::Fov => matches!(
                self.model,
                CameraModel::SimpleRadialFisheye | CameraModel::RadialFisheye | CameraModel::SimpleFisheye
            ),
        };
        let p = &self.params;
        Some(if shared_focal { [p[0], p[0], p[1], p[2]] } else { [p[0], p[1], p[2], p[3]] })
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
        self.frames_with(image_dir, Self::pinhole_camera, depth)
    }

    /// What each image observes, by image name (the frames' names): the ids of the 3D points
    /// of its 2D points and their z-depths in its camera, with the SfM camera's focal lengths
    /// (D2-Net's focal normaliser, `preprocess_scene.py:145-152`; any camera model but the
    /// panorama, see [`ColmapCamera::focal_and_centre`]). A 2D point of an id that points3D
    /// lacks is an error naming the image.
    pub fn tracks(&self) -> Result<crate::SceneTracks> {
        let frames = self
            .images
            .values()
            .map(|image| {
                let k = self.any_camera(image.camera_id)?.0;
                let named = |message: String| {
                    ScenesError::invalid(
                        self.file("images"),
                        format!("image {} ({}): {message}", image.id, image.name),
                    )
                };
                let camera_from_world =
                    image.world_from_camera().map_err(|e| named(e.to_string()))?.inverse();
                let (mut points, mut depths) = (Vec::new(), Vec::new());
                for id in image.points2d.iter().filter_map(|p| p.point3d_id) {
                    let point = self.points3d.get(&id).ok_or_else(|| {
                        named(format!("observes 3D point {id}, which points3D does not define"))
                    })?;
                    points.push(id);
                    depths.push(camera_from_world.transform(&nalgebra::Vector3::from(point.xyz)).z);
                }
                Ok((image.name.clone(), geometry::SfmImage::new(points, depths, &k)))
            })
            .collect::<Result<_>>()?;
        Ok(crate::SceneTracks::new(frames))
    }

    /// One frame per image, sorted by image name, as [`ColmapModel::frames`] makes them but
    /// without depth ([`DepthSource::Absent`]) and from any camera model but the panorama
    /// (its pinhole part, [`ColmapCamera::focal_and_centre`]; undistorted or not, the tracks
    /// do not care): the frames of a sparse model alone, for the SfM measures.
    pub fn sparse_frames(&self, image_dir: &Path) -> Result<Vec<Frame>> {
        self.frames_with(image_dir, Self::any_camera, |image| {
            let camera = self.camera(image.camera_id)?;
            let size = |v: u64| {
                u32::try_from(v).map_err(|_| {
                    ScenesError::invalid(self.file("cameras"), format!("camera {}: size {v}", camera.id))
                })
            };
            Ok((DepthSource::Absent(self.file("images")), size(camera.width)?, size(camera.height)?))
        })
    }

    /// One frame per image, sorted by image name, its intrinsics from `camera` (of the SfM
    /// camera's size) rescaled to the size `depth` gives with the depth source.
    fn frames_with<C, F>(&self, image_dir: &Path, camera: C, depth: F) -> Result<Vec<Frame>>
    where
        C: Fn(&Self, u32) -> Result<(Intrinsics, u64, u64)> + Sync + Send,
        F: Fn(&ColmapImage) -> Result<(DepthSource, u32, u32)> + Sync + Send,
    {
        let mut images: Vec<&ColmapImage> = self.images.values().collect();
        images.sort_by(|a, b| a.name.cmp(&b.name));
        super::par_try_map(&images, |image| {
            let (k, sfm_width, sfm_height) = camera(self, image.camera_id)?;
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

    /// Camera `id`, defined and sized: the camera itself.
    fn camera(&self, id: u32) -> Result<&ColmapCamera> {
        let path = self.file("cameras");
        let camera = self
            .cameras
            .get(&id)
            .ok_or_else(|| ScenesError::invalid(&path, format!("camera {id} is not defined")))?;
        if camera.width == 0 || camera.height == 0 {
            return Err(ScenesError::invalid(
                &path,
                format!("camera {id} has size {}×{}", camera.width, camera.height),
            ));
        }
        Ok(camera)
    }

    /// The pinhole part of camera `id` of any model but the panorama, and its size.
    fn any_camera(&self, id: u32) -> Result<(Intrinsics, u64, u64)> {
        let path = self.file("cameras");
        let camera = self.camera(id)?;
        let [fx, fy, cx, cy] = camera.focal_and_centre().ok_or_else(|| ScenesError::Unsupported {
            path: path.clone(),
            message: format!("camera {id} is a {} panorama, which has no focal length", camera.model),
        })?;
        let k = Intrinsics::new(fx, fy, cx, cy)
            .map_err(|e| ScenesError::invalid(&path, format!("camera {id}: {e}")))?;
        Ok((k, camera.width, camera.height))
    }

    /// The validated pinhole intrinsics and size of camera `id`.
    fn pinhole_camera(&self, id: u32) -> Result<(Intrinsics, u64, u64)> {
        let path = self.file("cameras");
        let camera = self.camera(id)?;
        let [fx, fy, cx, cy] = camera.pinhole_params().ok_or_else(|| ScenesError::Unsupported {
            path: path.clone(),
            message: format!(
                "camera {id} uses the {} model {}; only pinhole cameras can be used: undistort the images first \
                 (COLMAP `image_undistorter`)",
                camera.model,
                camera.model.spec().2.why_not_pinhole()
            ),
        })?;
        let k = Intrinsics::new(fx, fy, cx, cy)
            .map_err(|e| ScenesError::invalid(&path, format!("camera {id}: {e}")))?;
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

impl ColmapDepthKind {
    /// The name in the depth maps' file names (`geometric`, `photometric`), which
    /// [`std::str::FromStr`] reads.
    pub fn name(self) -> &'static str {
        bounds::Choice::name(self)
    }
}

impl bounds::Choice for ColmapDepthKind {
    const WHAT: &'static str = "kind of COLMAP depth maps";
    const CHOICES: &'static [(&'static str, &'static str, Self)] = &[
        (
            "geometric",
            "`stereo/depth_maps/<image>.geometric.bin`: filtered for multi-view consistency",
            Self::Geometric,
        ),
        (
            "photometric",
            "`stereo/depth_maps/<image>.photometric.bin`: unfiltered, denser and noisier",
            Self::Photometric,
        ),
    ];
}

bounds::choice_text!(ColmapDepthKind);

/// Reads a COLMAP dense workspace (the output of `image_undistorter` + `patch_match_stereo`):
/// the sparse model in `sparse/` (or `sparse/0/`), images in `images/`, depth maps
/// `stereo/depth_maps/<image name>.{geometric,photometric}.bin`. Every image needs its depth
/// map; the camera size is the depth map's (read from its header), with the intrinsics
/// rescaled when the map is smaller than the image.
pub fn read_colmap_workspace(workspace: &Path, kind: ColmapDepthKind) -> Result<Scene> {
    let model = read_colmap_model(&find_model_dir(workspace)?)?;
    let suffix = kind.name();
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
        tracks: Some(model.tracks()?),
    })
}

/// Reads a COLMAP sparse model alone (`cameras`, `images`, `points3D` in `dir`, `dir/sparse`
/// or `dir/sparse/0`, text or binary): one frame per registered image without depth, images
/// looked for in `dir/images`, and the model's tracks — a scene for `--measure sfm` and
/// `sfm-scale` and `sfm-count` only. Any camera model but the panorama.
pub fn read_colmap_sparse(dir: &Path) -> Result<Scene> {
    let model = read_colmap_model(&find_model_dir(dir)?)?;
    Ok(Scene {
        name: super::folder_name(dir),
        root: dir.to_path_buf(),
        frames: model.sparse_frames(&dir.join("images"))?,
        units: Units::Arbitrary,
        tracks: Some(model.tracks()?),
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
