//! Which scene ground truth belongs to: every `overlap` output records its scene's
//! [`Scene::fingerprint`], and every reader of ground truth checks it against the scene it
//! pairs the overlaps with (frame names coincide across scenes, so nothing else would
//! notice that labels and metrics come from another place).

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Result, ScenesError};
use crate::frame::Scene;

/// The summary every finished `overlap` run writes into its output folder.
pub const SUMMARY_FILE: &str = "overlap.json";

/// The scene recorded with ground truth.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
pub struct Origin {
    /// The scene folder as it was given to `overlap`.
    #[serde(default)]
    pub scene: Option<PathBuf>,
    /// [`Scene::fingerprint`] of that scene (absent in outputs of earlier versions).
    #[serde(default)]
    pub scene_fingerprint: Option<String>,
}

/// What [`Origin::check`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OriginCheck {
    /// The fingerprints agree.
    Same,
    /// The ground truth records no fingerprint (an earlier version wrote it, or it is a bare
    /// matrix): it cannot be checked.
    Unrecorded,
}

impl Origin {
    /// The origin recorded beside `gt`: an output folder, or a file in one (its `nso.npy`,
    /// `pairs.csv`); `None` where there is no summary (a matrix on its own).
    pub fn read(gt: &Path) -> Result<Option<Self>> {
        let dir = if gt.is_dir() { gt } else { gt.parent().unwrap_or(Path::new(".")) };
        let path = dir.join(SUMMARY_FILE);
        if !path.is_file() {
            return Ok(None);
        }
        let text = atomic::read_text(&path).map_err(|e| ScenesError::io(&path, e))?;
        serde_json::from_str(&text).map(Some).map_err(|e| ScenesError::invalid(&path, e.to_string()))
    }

    /// Whether `gt`, read as ground truth of `scene`, is that scene's: an error naming both
    /// where it was computed on another.
    pub fn check(gt: &Path, scene: &Scene) -> Result<OriginCheck> {
        let Some(origin) = Self::read(gt)? else { return Ok(OriginCheck::Unrecorded) };
        let Some(recorded) = &origin.scene_fingerprint else { return Ok(OriginCheck::Unrecorded) };
        let actual = scene.fingerprint();
        if *recorded == actual {
            return Ok(OriginCheck::Same);
        }
        let was = origin.scene.as_ref().map_or("another scene".to_owned(), |p| p.display().to_string());
        Err(ScenesError::invalid(
            gt,
            format!(
                "ground truth of another scene: computed on {was} (fingerprint {recorded}), not on {} \
                 (fingerprint {actual}, {} frames); frame names alone match across scenes, so pass the \
                 scene this ground truth was computed on, or recompute it on this one",
                scene.root.display(),
                scene.frames.len()
            ),
        ))
    }

    /// Refuses `gt` when it records another scene than the one with `fingerprint` (what
    /// names that scene in the message, e.g. `the gallery's scene`).
    pub fn check_fingerprint(gt: &Path, fingerprint: &str, what: &str) -> Result<()> {
        let Some(origin) = Self::read(gt)? else { return Ok(()) };
        match &origin.scene_fingerprint {
            Some(recorded) if recorded != fingerprint => Err(ScenesError::invalid(
                gt,
                format!(
                    "ground truth of another scene: computed on {} (fingerprint {recorded}), not on {what} \
                     (fingerprint {fingerprint}); frame names alone match across scenes",
                    origin.scene.as_ref().map_or("another scene".to_owned(), |p| p.display().to_string())
                ),
            )),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{DepthSource, Frame, Units};
    use geometry::{Camera, Intrinsics, Pose};

    fn scene(root: &str, shift: f64) -> Scene {
        let frame = |i: usize| Frame {
            name: format!("frame-{i:06}"),
            image: PathBuf::from("x.png"),
            depth: DepthSource::ColmapBin(PathBuf::from("x.bin")),
            camera: Camera {
                intrinsics: Intrinsics::new(500.0, 500.0, 32.0, 24.0).unwrap(),
                width: 64,
                height: 48,
                world_from_camera: Pose {
                    rotation: nalgebra::Matrix3::identity(),
                    translation: nalgebra::Vector3::new(i as f64 + shift, 0.0, 0.0),
                },
            },
        };
        Scene {
            name: root.into(),
            root: PathBuf::from(root),
            frames: (0..3).map(frame).collect(),
            units: Units::Metric,
            tracks: None,
        }
    }

    #[test]
    fn the_fingerprint_follows_names_and_poses_not_paths_or_intrinsics() {
        let a = scene("/data/a", 0.0);
        let mut moved = scene("/elsewhere", 0.0);
        moved.frames[1].camera.intrinsics = Intrinsics::new(400.0, 400.0, 30.0, 20.0).unwrap();
        assert_eq!(a.fingerprint(), moved.fingerprint());
        assert_eq!(a.fingerprint().len(), 16);
        assert_ne!(a.fingerprint(), scene("/data/a", 1e-9).fingerprint(), "a pose changed");
        let mut renamed = scene("/data/a", 0.0);
        renamed.frames[2].name = "frame-000009".into();
        assert_ne!(a.fingerprint(), renamed.fingerprint());
        // Fixed by the format: a change of hash would orphan every recorded output.
        let mut hash = Fnv1aCheck(0xcbf2_9ce4_8422_2325);
        hash.write(b"a");
        assert_eq!(hash.0, 0xaf63_dc4c_8601_ec8c, "FNV-1a of \"a\"");
    }

    /// FNV-1a as published, to pin the fingerprint's hash.
    struct Fnv1aCheck(u64);
    impl Fnv1aCheck {
        fn write(&mut self, bytes: &[u8]) {
            for &b in bytes {
                self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    }

    #[test]
    fn ground_truth_of_another_scene_is_refused_naming_both_and_unrecorded_is_said() {
        let dir = tempfile::tempdir().unwrap();
        let a = scene("/data/a", 0.0);
        let b = scene("/data/b", 0.5);
        assert_eq!(Origin::check(dir.path(), &a).unwrap(), OriginCheck::Unrecorded);
        let json =
            format!(r#"{{"scene": "/data/a", "scene_fingerprint": "{}", "frames": 3}}"#, a.fingerprint());
        std::fs::write(dir.path().join(SUMMARY_FILE), json).unwrap();
        assert_eq!(Origin::check(dir.path(), &a).unwrap(), OriginCheck::Same);
        assert_eq!(
            Origin::check(&dir.path().join("nso.npy"), &a).unwrap(),
            OriginCheck::Same,
            "a file in the folder"
        );
        let err = Origin::check(dir.path(), &b).unwrap_err().to_string();
        assert!(
            err.contains("/data/a") && err.contains("/data/b") && err.contains(&b.fingerprint()),
            "{err}"
        );
        assert!(Origin::check_fingerprint(dir.path(), &b.fingerprint(), "the gallery's scene").is_err());
        Origin::check_fingerprint(dir.path(), &a.fingerprint(), "the gallery's scene").unwrap();
    }
}
