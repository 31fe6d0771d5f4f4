//! TUM RGB-D sequences: `rgb.txt`, `depth.txt` and `groundtruth.txt`, associated by time.

use std::path::{Path, PathBuf};

use geometry::{Camera, Intrinsics, Pose};
use nalgebra::{Rotation3, UnitQuaternion};

use super::text::{read_text, Line};
use super::{folder_name, image_size, par_try_map, require_file};
use crate::error::{Result, ScenesError};
use crate::frame::{DepthSource, Frame, Scene, Units};

/// Default largest time difference, in seconds, between a depth frame and the colour image
/// and ground-truth samples associated with it (the value of TUM's `associate.py`).
pub const TUM_MAX_TIME_DIFFERENCE: f64 = 0.02;

/// Options of [`read_tum`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TumOptions {
    /// Largest time difference in seconds for an association; see [`read_tum`].
    pub max_time_difference: f64,
    /// Intrinsics in this crate's convention; `None` picks them from the folder name with
    /// [`tum_intrinsics`].
    pub intrinsics: Option<Intrinsics>,
}

impl Default for TumOptions {
    fn default() -> Self {
        Self { max_time_difference: TUM_MAX_TIME_DIFFERENCE, intrinsics: None }
    }
}

/// The published intrinsics of the TUM RGB-D camera that recorded a sequence, chosen by its
/// folder name (`freiburg1`, `freiburg2`, `freiburg3`; otherwise the ROS default
/// 525, 525, 319.5, 239.5), converted from TUM's integer pixel centres to this crate's
/// convention (cx, cy + 0.5).
pub fn tum_intrinsics(folder_name: &str) -> Intrinsics {
    let (fx, fy, cx, cy) = if folder_name.contains("freiburg1") {
        (517.3, 516.5, 318.6, 255.3)
    } else if folder_name.contains("freiburg2") {
        (520.9, 521.0, 325.1, 249.7)
    } else if folder_name.contains("freiburg3") {
        (535.4, 539.2, 320.1, 247.6)
    } else {
        (525.0, 525.0, 319.5, 239.5)
    };
    Intrinsics { fx, fy, cx: cx + 0.5, cy: cy + 0.5 }
}

/// Reads a TUM RGB-D sequence folder.
///
/// `rgb.txt` and `depth.txt` hold `timestamp path` lines (paths relative to `dir`),
/// `groundtruth.txt` holds `timestamp tx ty tz qx qy qz qw` lines (camera-to-world; note that
/// the quaternion's w comes last); `#` lines are comments. Each depth image becomes a frame,
/// named by its timestamp as written, when
/// - a colour image lies within `max_time_difference` of it (the nearest one is taken), and
/// - ground truth is available: interpolated (linearly for the position, by slerp for the
///   rotation) between the two samples around the depth timestamp when both lie within
///   `max_time_difference` of it, else the nearest sample if it is that close.
///
/// Depth frames without both associations are left out (TUM's ground truth usually starts
/// and ends at other times than the images). Depth PNGs are 1/5000 m; each camera's size
/// comes from its depth PNG's header.
pub fn read_tum(dir: &Path, options: &TumOptions) -> Result<Scene> {
    let max_dt = options.max_time_difference;
    let rgb = read_file_list(&dir.join("rgb.txt"))?;
    let depth = read_file_list(&dir.join("depth.txt"))?;
    let truth = read_ground_truth(&dir.join("groundtruth.txt"))?;
    let name = folder_name(dir);
    let intrinsics = options.intrinsics.unwrap_or_else(|| tum_intrinsics(&name));
    let associated: Vec<_> = depth
        .iter()
        .filter_map(|d| {
            let colour = nearest(&rgb, d.time, |e| e.time).filter(|c| (c.time - d.time).abs() <= max_dt)?;
            Some((d, colour, pose_at(&truth, d.time, max_dt)?))
        })
        .collect();
    if associated.is_empty() && !depth.is_empty() {
        let span = |times: &mut dyn Iterator<Item = f64>| {
            let (lo, hi) =
                times.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), t| (lo.min(t), hi.max(t)));
            if lo <= hi {
                format!("{lo:.3}–{hi:.3} s")
            } else {
                "empty".to_owned()
            }
        };
        return Err(ScenesError::invalid(
            dir.join("depth.txt"),
            format!(
                "none of its {} depth frames has a colour image and a ground-truth pose within {max_dt} s \
                 (depth {}, rgb.txt {}, groundtruth.txt {}): are the lists of one recording?",
                depth.len(),
                span(&mut depth.iter().map(|e| e.time)),
                span(&mut rgb.iter().map(|e| e.time)),
                span(&mut truth.iter().map(|s| s.0)),
            ),
        ));
    }
    let frames = par_try_map(&associated, |&(d, colour, world_from_camera)| {
        let depth_path = dir.join(&d.path);
        let (width, height) = image_size(&depth_path)?;
        let image = dir.join(&colour.path);
        require_file(&image, "colour image")?;
        Ok(Frame {
            name: d.stamp.clone(),
            image,
            depth: DepthSource::Png16 {
                path: depth_path,
                metres_per_unit: 1.0 / 5000.0,
                max_is_invalid: false,
            },
            camera: Camera { intrinsics, width, height, world_from_camera },
        })
    })?;
    Ok(Scene { name, root: dir.to_path_buf(), frames, units: Units::Metric, tracks: None })
}

/// One `timestamp path` entry.
#[derive(Debug)]
struct Entry {
    time: f64,
    stamp: String,
    path: PathBuf,
}

/// Reads `timestamp path` lines, sorted by time.
fn read_file_list(path: &Path) -> Result<Vec<Entry>> {
    let text = read_text(path)?;
    let mut entries = Line::content(path, &text)
        .map(|line| match line.fields()[..] {
            [stamp, file] => {
                Ok(Entry { time: line.number(stamp, "a timestamp")?, stamp: stamp.into(), path: file.into() })
            }
            ref fields => {
                Err(line.error(format!("expected `timestamp filename`, found {} fields", fields.len())))
            }
        })
        .collect::<Result<Vec<_>>>()?;
    entries.sort_by(|a, b| a.time.total_cmp(&b.time));
    Ok(entries)
}

/// Reads `timestamp tx ty tz qx qy qz qw` lines, sorted by time.
fn read_ground_truth(path: &Path) -> Result<Vec<(f64, Pose)>> {
    let text = read_text(path)?;
    let mut samples = Line::content(path, &text)
        .map(|line| {
            let [t, tx, ty, tz, qx, qy, qz, qw] =
                line.numbers::<8>("a `timestamp tx ty tz qx qy qz qw` pose")?;
            let pose = Pose::from_quaternion([qw, qx, qy, qz], [tx, ty, tz])
                .map_err(|e| line.error(e.to_string()))?;
            Ok((t, pose))
        })
        .collect::<Result<Vec<_>>>()?;
    samples.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(samples)
}

/// The element of `sorted` (by `time`) nearest to `t`.
fn nearest<T>(sorted: &[T], t: f64, time: impl Fn(&T) -> f64) -> Option<&T> {
    let i = sorted.partition_point(|e| time(e) < t);
    let after = sorted.get(i);
    let before = i.checked_sub(1).and_then(|j| sorted.get(j));
    match (before, after) {
        (Some(b), Some(a)) => Some(if t - time(b) <= time(a) - t { b } else { a }),
        (b, a) => b.or(a),
    }
}

/// The ground-truth pose at time `t` (see [`read_tum`]).
fn pose_at(truth: &[(f64, Pose)], t: f64, max_dt: f64) -> Option<Pose> {
    let i = truth.partition_point(|s| s.0 < t);
    if let (Some(&(ta, a)), Some(&(tb, b))) = (i.checked_sub(1).and_then(|j| truth.get(j)), truth.get(i)) {
        if t - ta <= max_dt && tb - t <= max_dt {
            let alpha = if tb > ta { (t - ta) / (tb - ta) } else { 0.0 };
            let qa = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(a.rotation));
            let qb = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(b.rotation));
            if let Some(q) = qa.try_slerp(&qb, alpha, 1e-9) {
                let translation = a.translation.lerp(&b.translation, alpha);
                return Some(Pose { rotation: *q.to_rotation_matrix().matrix(), translation });
            }
        }
    }
    nearest(truth, t, |s| s.0).filter(|s| (s.0 - t).abs() <= max_dt).map(|s| s.1)
}
