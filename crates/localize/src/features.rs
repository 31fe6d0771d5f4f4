use std::path::Path;

use geometry::{Camera, Intrinsics};
use opencv::core::{KeyPoint, Mat, Size, Vector};
use opencv::prelude::*;
use opencv::{features2d, imgcodecs, imgproc};

use crate::error::{LocalizeError, Result};

/// Which intrinsics describe the colour image. 7-Scenes' colour and depth cameras are not
/// registered; the data set documents one K (fx = fy = 585, centre (320, 240)) for both,
/// while the colour camera's own focal length is about 525.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum ColourIntrinsics {
    /// The frame's depth intrinsics (scaled to the colour image's size if it differs): treats
    /// colour and depth as registered. The default, as documented for 7-Scenes.
    #[default]
    DepthK,
    /// fx = fy = `focal` (at the depth image's width; scaled with the colour image) about the
    /// image centre; depth is looked up by projecting each colour ray into the depth camera,
    /// assumed to share the colour camera's centre and axes. `Focal(525.0)` for 7-Scenes.
    Focal(f64),
}

impl std::fmt::Display for ColourIntrinsics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::DepthK => write!(f, "the depth K (as documented for the data set)"),
            Self::Focal(focal) => write!(f, "f = {focal} px about the image centre"),
        }
    }
}

/// The colour image's intrinsics at its native size `width` × `height`, for a frame whose
/// (depth) camera is `camera`.
pub fn colour_intrinsics(
    camera: &Camera,
    choice: ColourIntrinsics,
    width: u32,
    height: u32,
) -> Result<Intrinsics> {
    let sx = width as f64 / camera.width as f64;
    let sy = height as f64 / camera.height as f64;
    match choice {
        ColourIntrinsics::DepthK => Ok(camera.intrinsics.scaled(sx, sy)),
        ColourIntrinsics::Focal(f) => {
            Ok(Intrinsics::new(f * sx, f * sy, width as f64 / 2.0, height as f64 / 2.0)?)
        }
    }
}

/// SIFT keypoints and descriptors of one (possibly resized) grey image.
#[derive(Debug, Clone)]
pub struct Features {
    /// Keypoint positions in the resized image, in COLMAP's convention (pixel centres at
    /// u + 0.5), i.e. OpenCV's coordinates + 0.5.
    pub points: Vec<[f64; 2]>,
    /// 128 floats per keypoint, row-major.
    pub descriptors: Vec<f32>,
    /// Intrinsics of the resized colour image (COLMAP convention).
    pub intrinsics: Intrinsics,
    /// Size of the resized image.
    pub width: u32,
    pub height: u32,
}

/// SIFT descriptor length.
pub const DESCRIPTOR_LEN: usize = 128;

impl Features {
    /// Number of keypoints.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether no keypoint was found.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The descriptor of keypoint `i`.
    pub fn descriptor(&self, i: usize) -> &[f32] {
        &self.descriptors[i * DESCRIPTOR_LEN..(i + 1) * DESCRIPTOR_LEN]
    }
}

/// Reads `image` as grey, resizes it by `scale` (1 keeps it; area interpolation when
/// shrinking, linear when enlarging) and detects SIFT with OpenCV's default parameters.
/// The returned intrinsics are the colour intrinsics chosen by `colour` for a frame with
/// `camera`, scaled to the resized image.
pub fn detect(image: &Path, camera: &Camera, scale: f64, colour: ColourIntrinsics) -> Result<Features> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(LocalizeError::Config(format!("scale must be positive, got {scale}")));
    }
    let grey = read_grey(image)?;
    let (w0, h0) = (grey.cols() as u32, grey.rows() as u32);
    let k0 = colour_intrinsics(camera, colour, w0, h0)?;
    let (img, w, h) = if (scale - 1.0).abs() < 1e-12 {
        (grey, w0, h0)
    } else {
        let w = ((w0 as f64 * scale).round() as u32).max(1);
        let h = ((h0 as f64 * scale).round() as u32).max(1);
        let mut out = Mat::default();
        let interpolation = if scale < 1.0 { imgproc::INTER_AREA } else { imgproc::INTER_LINEAR };
        imgproc::resize(&grey, &mut out, Size::new(w as i32, h as i32), 0.0, 0.0, interpolation)?;
        (out, w, h)
    };
    let intrinsics = k0.scaled(w as f64 / w0 as f64, h as f64 / h0 as f64);
    let mut sift = features2d::SIFT::create_def()?;
    let mut keypoints = Vector::<KeyPoint>::new();
    let mut desc = Mat::default();
    sift.detect_and_compute(&img, &opencv::core::no_array(), &mut keypoints, &mut desc, false)?;
    let points: Vec<[f64; 2]> =
        keypoints.iter().map(|k| [k.pt().x as f64 + 0.5, k.pt().y as f64 + 0.5]).collect();
    let descriptors = if points.is_empty() { Vec::new() } else { desc.data_typed::<f32>()?.to_vec() };
    if descriptors.len() != points.len() * DESCRIPTOR_LEN {
        return Err(LocalizeError::Config(format!(
            "SIFT returned {} descriptor values for {} keypoints",
            descriptors.len(),
            points.len()
        )));
    }
    Ok(Features { points, descriptors, intrinsics, width: w, height: h })
}

fn read_grey(path: &Path) -> Result<Mat> {
    let bad = |message: &str| LocalizeError::Image { path: path.to_path_buf(), message: message.to_owned() };
    let s = path.to_str().ok_or_else(|| bad("path is not UTF-8"))?;
    if !path.is_file() {
        return Err(bad("not found"));
    }
    let img = imgcodecs::imread(s, imgcodecs::IMREAD_GRAYSCALE)?;
    if img.empty() {
        return Err(bad("OpenCV could not decode it"));
    }
    Ok(img)
}
