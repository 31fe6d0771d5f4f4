//! The 7-Scenes frame layout: a folder of `frame-NNNNNN.{color.png|color.jpg, depth.png,
//! pose.txt}` (as in `shared/data/7scenes-redkitchen/data` and the synthetic scenes), and the
//! original 7-Scenes scenes made of such `seq-XX` folders with train/test split files.

use std::path::{Path, PathBuf};

use geometry::{Camera, Intrinsics, Pose};
use nalgebra::Matrix4;

use super::text::{read_numbers, read_text, Line};
use super::{folder_name, image_size, par_try_map};
use crate::error::{Result, ScenesError};
use crate::frame::{DepthSource, Frame, Scene, Units};

/// 7-Scenes' depth-camera intrinsics fx = fy = 585, cx = 320, cy = 240 (pixel centres at
/// integers), in this crate's convention: cx = 320.5, cy = 240.5.
pub const SEVEN_SCENES_INTRINSICS: Intrinsics = Intrinsics { fx: 585.0, fy: 585.0, cx: 320.5, cy: 240.5 };

/// File holding the 3×3 K (pixel centres at integers) beside the frames.
const INTRINSICS_FILE: &str = "camera-intrinsics.txt";

/// Reads a folder of 7-Scenes-style frames:
/// - `frame-NNNNNN.color.png` or `.color.jpg` — every colour image is a frame, named
///   `frame-NNNNNN` and sorted by number;
/// - `frame-NNNNNN.depth.png` — 16-bit millimetres, 0 and 65535 invalid;
/// - `frame-NNNNNN.pose.txt` — a 4×4 camera-to-world matrix (16 numbers), projected onto a
///   rigid transform;
/// - `camera-intrinsics.txt` — a 3×3 K with pixel centres at integers; when absent,
///   `default_k` (already in this crate's convention, e.g. [`SEVEN_SCENES_INTRINSICS`]) is
///   used, and without either it is an error.
///
/// `dir` may be the folder of the frames or its parent holding them in `data/`. Each camera's
/// size comes from its depth PNG's header (the pixels are not decoded); all frames must share
/// one size. A missing depth or pose file is an error naming it.
pub fn read_frame_folder(dir: &Path, default_k: Option<Intrinsics>) -> Result<Scene> {
    read_frame_folder_with(dir, default_k, &FolderOptions::default())
}

/// Millimetres: the unit of 7-Scenes-style 16-bit depth PNGs, as depth units per metre.
pub const MILLIMETRES_PER_METRE: f64 = 1000.0;

/// What a folder of frames laid out by hand may need besides its files.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FolderOptions {
    /// Intrinsics of every frame, in this crate's convention, used instead of
    /// `camera-intrinsics.txt` (which need not exist).
    pub intrinsics: Option<Intrinsics>,
    /// Depth units per metre of the 16-bit PNGs (5000 for TUM-style files); `None`:
    /// [`MILLIMETRES_PER_METRE`].
    pub depth_units_per_metre: Option<f64>,
}

/// [`read_frame_folder`] with `options`: intrinsics given instead of the file's, and depth
/// PNGs in other units than millimetres. A depth scale that is not a positive finite number
/// is refused.
pub fn read_frame_folder_with(
    dir: &Path,
    default_k: Option<Intrinsics>,
    options: &FolderOptions,
) -> Result<Scene> {
    let units_per_metre = options.depth_units_per_metre.unwrap_or(MILLIMETRES_PER_METRE);
    if !(units_per_metre.is_finite() && units_per_metre > 0.0) {
        return Err(ScenesError::invalid(
            dir,
            format!("depth scale {units_per_metre} is not a positive number of depth units per metre"),
        ));
    }
    let mut frames_dir = dir.to_path_buf();
    let mut colour = colour_images(&frames_dir)?;
    if colour.is_empty() && dir.join("data").is_dir() {
        frames_dir = dir.join("data");
        colour = colour_images(&frames_dir)?;
    }
    if colour.is_empty() {
        return Err(ScenesError::invalid(dir, "no frame-NNNNNN.color.png or .color.jpg files"));
    }
    refuse_frames_without_colour(&frames_dir, &colour)?;
    let k_path = frames_dir.join(INTRINSICS_FILE);
    // Named in the principal-point check below: the file, or the folder when K was given.
    let (intrinsics, k_source) = if let Some(k) = options.intrinsics {
        (k, frames_dir.clone())
    } else if k_path.exists() {
        (read_intrinsics(&k_path)?, k_path.clone())
    } else {
        let k = default_k.ok_or_else(|| missing_intrinsics(&k_path, &[dir, &frames_dir]))?;
        (k, k_path.clone())
    };
    let frames = par_try_map(&colour, |(stem, image)| {
        let depth = frames_dir.join(format!("{stem}.depth.png"));
        let (width, height) = image_size(&depth)?;
        let world_from_camera = read_pose(&frames_dir.join(format!("{stem}.pose.txt")))?;
        Ok(Frame {
            name: stem.clone(),
            image: image.clone(),
            depth: DepthSource::Png16 {
                path: depth,
                metres_per_unit: (1.0 / units_per_metre) as f32,
                max_is_invalid: true,
            },
            camera: Camera { intrinsics, width, height, world_from_camera },
        })
    })?;
    let first = &frames[0].camera;
    if let Some(other) =
        frames.iter().find(|f| (f.camera.width, f.camera.height) != (first.width, first.height))
    {
        return Err(ScenesError::invalid(
            other.depth.path(),
            format!(
                "depth is {}×{} but {} is {}×{}; all frames of a folder must share one size",
                other.camera.width, other.camera.height, frames[0].name, first.width, first.height
            ),
        ));
    }
    if !first.principal_point_inside() {
        let (cx, cy) = (intrinsics.cx, intrinsics.cy);
        let whose = if options.intrinsics.is_some() { "of the intrinsics given " } else { "" };
        return Err(ScenesError::invalid(
            &k_source,
            format!(
                "the principal point ({cx}, {cy}) {whose}lies outside the {}×{} depth images: were these \
                 intrinsics written for another resolution?",
                first.width, first.height
            ),
        ));
    }
    Ok(Scene { name: folder_name(dir), root: frames_dir, frames, units: Units::Metric, tracks: None })
}

/// The error for a folder without `camera-intrinsics.txt` when no intrinsics were given. A
/// user's own data often keeps its K under another name (`intrinsics.K.txt`, `K.txt`): the
/// files in `dirs` that read as a 3×3 K are named, with the option that uses one.
fn missing_intrinsics(k_path: &Path, dirs: &[&Path]) -> ScenesError {
    let mut found: Vec<PathBuf> = dirs
        .iter()
        .filter_map(|dir| std::fs::read_dir(dir).ok())
        .flatten()
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|path| looks_like_k(path))
        .collect();
    found.sort();
    found.dedup();
    let message = "not found, and no intrinsics were given";
    match found.as_slice() {
        [] => ScenesError::invalid(k_path, message),
        [one] => ScenesError::invalid(
            k_path,
            format!(
                "{message}; {} holds a 3×3 K: pass it with --intrinsics {} (or rename it \
                 camera-intrinsics.txt)",
                one.display(),
                one.display()
            ),
        ),
        several => {
            let names: Vec<String> = several.iter().map(|p| p.display().to_string()).collect();
            ScenesError::invalid(
                k_path,
                format!(
                    "{message}; {} files hold a 3×3 K ({}): pass the depth camera's with --intrinsics FILE",
                    names.len(),
                    names.join(", ")
                ),
            )
        }
    }
}

/// A small text file other than a frame's that [`read_intrinsics`] accepts.
fn looks_like_k(path: &Path) -> bool {
    // A K is a few lines; the bound keeps a folder's logs and trajectories unread.
    const MAX_K_BYTES: u64 = 4096;
    let Some(name) = path.file_name().and_then(|n| n.to_str()) else { return false };
    name.ends_with(".txt")
        && !name.starts_with("frame-")
        && name != INTRINSICS_FILE
        && std::fs::metadata(path).is_ok_and(|m| m.is_file() && m.len() <= MAX_K_BYTES)
        && read_intrinsics(path).is_ok()
}

/// Every frame is listed by its colour image, so a frame whose colour image is missing
/// would vanish from the scene without a word: refused, naming it.
fn refuse_frames_without_colour(dir: &Path, colour: &[(String, PathBuf)]) -> Result<()> {
    let listed: std::collections::HashSet<&str> = colour.iter().map(|(stem, _)| stem.as_str()).collect();
    let entries = std::fs::read_dir(dir).map_err(|e| ScenesError::io(dir, e))?;
    let mut orphans: Vec<String> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let file = e.file_name().to_str()?.to_owned();
            let stem = file.strip_suffix(".depth.png").or_else(|| file.strip_suffix(".pose.txt"))?;
            (stem.starts_with("frame-") && !listed.contains(stem)).then(|| file.clone())
        })
        .collect();
    if orphans.is_empty() {
        return Ok(());
    }
    orphans.sort();
    let count = orphans.len();
    orphans.truncate(3);
    Err(ScenesError::invalid(
        dir,
        format!(
            "{count} file(s) of frames without a colour image ({}{}): every frame needs its \
             frame-NNNNNN.color.png or .color.jpg; restore it, or move the frame's other files away",
            orphans.join(", "),
            if count > 3 { ", …" } else { "" }
        ),
    ))
}

/// `(frame-NNNNNN, path)` of every colour image in `dir`, sorted by frame number.
fn colour_images(dir: &Path) -> Result<Vec<(String, PathBuf)>> {
    let entries = std::fs::read_dir(dir).map_err(|e| ScenesError::io(dir, e))?;
    let mut found: Vec<(u64, String, PathBuf)> = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| ScenesError::io(dir, e))?.path();
        let Some(file) = path.file_name().and_then(|n| n.to_str()) else { continue };
        let Some((stem, ext)) = file.rsplit_once(".color.") else { continue };
        let number =
            stem.strip_prefix("frame-").filter(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()));
        let (Some(number), true) = (number, matches!(ext, "png" | "jpg" | "jpeg")) else { continue };
        let number = number.parse().map_err(|_| ScenesError::invalid(&path, "frame number out of range"))?;
        found.push((number, stem.to_owned(), path));
    }
    found.sort();
    if let Some(w) = found.windows(2).find(|w| w[0].0 == w[1].0) {
        return Err(ScenesError::invalid(
            &w[1].2,
            format!("frame {} has two colour images (also {})", w[0].0, w[0].2.display()),
        ));
    }
    Ok(found.into_iter().map(|(_, stem, path)| (stem, path)).collect())
}

/// Reads a 4×4 camera-to-world matrix (16 numbers, rows) and projects its rotation onto SO(3).
pub(crate) fn read_pose(path: &Path) -> Result<Pose> {
    let (m, line) = read_numbers::<16>(path, "a 4×4 pose")?;
    Pose::from_matrix4(&Matrix4::from_row_slice(&m))
        .map_err(|e| ScenesError::parse(path, line, e.to_string()))
}

/// Reads a 3×3 K with pixel centres at integers (no skew), the form of
/// `camera-intrinsics.txt`, into this crate's convention.
pub fn read_intrinsics(path: &Path) -> Result<Intrinsics> {
    let (k, line) = read_numbers::<9>(path, "a 3×3 intrinsic matrix")?;
    if k[1] != 0.0 || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(ScenesError::parse(
            path,
            line,
            format!("K must be [fx 0 cx; 0 fy cy; 0 0 1] (no skew), found {k:?}"),
        ));
    }
    Intrinsics::from_integer_centred(k[0], k[4], k[2], k[5])
        .map_err(|e| ScenesError::parse(path, line, e.to_string()))
}

/// The train and test scenes of an original 7-Scenes scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SevenScenes {
    /// Frames of the sequences in `TrainSplit.txt`, named `seq-XX/frame-NNNNNN`.
    pub train: Scene,
    /// Frames of the sequences in `TestSplit.txt`.
    pub test: Scene,
}

/// Reads an original 7-Scenes scene folder: `seq-XX/frame-NNNNNN.{color.png, depth.png,
/// pose.txt}` (the layout of [`read_frame_folder`]) and the split files `TrainSplit.txt` and
/// `TestSplit.txt`, whose lines name sequences as `sequence1` (→ `seq-01`). Frames are named
/// `seq-XX/frame-NNNNNN`, in split-file order then frame order. `intrinsics` defaults to
/// [`SEVEN_SCENES_INTRINSICS`]; a `camera-intrinsics.txt` in a sequence folder takes precedence.
pub fn read_seven_scenes(scene_dir: &Path, intrinsics: Option<Intrinsics>) -> Result<SevenScenes> {
    let k = intrinsics.unwrap_or(SEVEN_SCENES_INTRINSICS);
    let scene_name = folder_name(scene_dir);
    let split = |file: &str, split_name: &str| -> Result<Scene> {
        let mut frames = Vec::new();
        for seq in read_split(&scene_dir.join(file))? {
            let seq_dir = scene_dir.join(&seq);
            if !seq_dir.is_dir() {
                return Err(ScenesError::invalid(&seq_dir, format!("sequence listed in {file} not found")));
            }
            let scene = read_frame_folder(&seq_dir, Some(k))?;
            frames.extend(scene.frames.into_iter().map(|f| Frame { name: format!("{seq}/{}", f.name), ..f }));
        }
        Ok(Scene {
            name: format!("{scene_name}/{split_name}"),
            root: scene_dir.to_path_buf(),
            frames,
            units: Units::Metric,
            tracks: None,
        })
    };
    Ok(SevenScenes { train: split("TrainSplit.txt", "train")?, test: split("TestSplit.txt", "test")? })
}

/// Sequence folder names (`seq-XX`) listed in a 7-Scenes split file.
fn read_split(path: &Path) -> Result<Vec<String>> {
    let text = read_text(path)?;
    Line::content(path, &text)
        .map(|line| {
            let entry = line.text.trim();
            let number: u32 =
                entry.strip_prefix("sequence").and_then(|n| n.parse().ok()).ok_or_else(|| {
                    line.error(format!("expected a sequence like `sequence1`, found `{entry}`"))
                })?;
            Ok(format!("seq-{number:02}"))
        })
        .collect()
}
