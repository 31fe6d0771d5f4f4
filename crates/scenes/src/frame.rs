use std::path::{Path, PathBuf};

use geometry::{Camera, DepthMap};

use crate::error::{Result, ScenesError};

/// Where a frame's depth lives and how to turn it into metres.
#[derive(Debug, Clone, PartialEq)]
pub enum DepthSource {
    /// A 16-bit grey PNG; metres = value × `metres_per_unit`. 0 is invalid, and so is 65535
    /// when `max_is_invalid` (7-Scenes marks missing depth with it).
    Png16 { path: PathBuf, metres_per_unit: f32, max_is_invalid: bool },
    /// A COLMAP dense depth map (`…/stereo/depth_maps/*.bin`).
    ColmapBin(PathBuf),
    /// A MegaDepth depth file (HDF5, dataset `/depth`, float32, 0 invalid).
    MegaDepthH5(PathBuf),
    /// None: a frame of a sparse model alone (`colmap-sparse`), whose tracks give the SfM
    /// measures only. The path is the model's images file, for messages.
    Absent(PathBuf),
}

impl DepthSource {
    pub fn path(&self) -> &Path {
        match self {
            Self::Png16 { path, .. }
            | Self::ColmapBin(path)
            | Self::MegaDepthH5(path)
            | Self::Absent(path) => path,
        }
    }
}

/// One posed RGB-D frame, as every reader yields it. `camera` describes the *depth* image
/// (its size and intrinsics); the colour image may have another size.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Unique within its scene; used in pair lists (e.g. `frame-000123`, `seq-01/frame-000007`).
    pub name: String,
    pub image: PathBuf,
    pub depth: DepthSource,
    pub camera: Camera,
}

impl Frame {
    /// Loads the depth map in metres and checks that it is the camera's size.
    pub fn load_depth(&self) -> Result<DepthMap> {
        let path = self.depth.path();
        let depth = match &self.depth {
            DepthSource::Png16 { metres_per_unit, max_is_invalid, .. } => {
                crate::depth_io::read_png16(path, *metres_per_unit, *max_is_invalid)?
            }
            DepthSource::ColmapBin(_) => crate::depth_io::read_colmap_bin(path)?,
            DepthSource::MegaDepthH5(_) => crate::depth_io::read_megadepth_h5(path)?,
            DepthSource::Absent(_) => {
                return Err(ScenesError::Unsupported {
                    path: path.to_owned(),
                    message: format!(
                        "frame {} has no depth map: the scene is a sparse model alone, whose tracks give \
                         only the SfM measures (--measure sfm, sfm-scale, sfm-count)",
                        self.name
                    ),
                })
            }
        };
        depth
            .check_size(self.camera.width, self.camera.height)
            .map_err(|e| ScenesError::geometry(path, e))?;
        Ok(depth)
    }
}

/// A named, ordered collection of frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub name: String,
    pub root: PathBuf,
    pub frames: Vec<Frame>,
    /// Whether depths and poses are in metres.
    pub units: Units,
    /// The sparse model's observations per frame (COLMAP, MegaDepth), for `--measure sfm`.
    pub tracks: Option<crate::SceneTracks>,
}

/// The units of a scene's depths and pose translations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Units {
    /// Metres: RGB-D sensors (7-Scenes, TUM, SUN3D-style folders, the synthetic scenes).
    Metric,
    /// Whatever scale a structure-from-motion reconstruction chose (COLMAP, MegaDepth).
    Arbitrary,
}

impl Scene {
    /// Whether the scene is a sparse model without depth maps (`colmap-sparse`): its tracks
    /// give the SfM measures, and nothing else can be computed from it.
    pub fn is_tracks_only(&self) -> bool {
        self.frames.iter().any(|f| matches!(f.depth, DepthSource::Absent(_)))
    }

    /// Whether the scene has what `measure` is computed from: tracks for the SfM measures,
    /// depth maps for the others.
    pub fn can_compute(&self, measure: crate::Measure) -> bool {
        if measure.needs_tracks() {
            self.tracks.is_some()
        } else {
            !self.is_tracks_only()
        }
    }

    pub fn frame(&self, name: &str) -> Option<&Frame> {
        self.frames.iter().find(|f| f.name == name)
    }

    /// A content hash of the frame list and the poses (64-bit FNV-1a over each frame's name
    /// and the bits of its rotation and translation, as 16 hex digits): the identity that
    /// every output of a scene records, so that ground truth of another scene, whose frame
    /// names may coincide (`frame-000100` is in every 7-Scenes sequence), is refused.
    /// The same on every machine; independent of the folder's path and of intrinsics.
    pub fn fingerprint(&self) -> String {
        let mut hash = Fnv1a::default();
        for frame in &self.frames {
            hash.write(frame.name.as_bytes());
            hash.write(&[0]);
            let pose = &frame.camera.world_from_camera;
            for v in pose.rotation.iter().chain(pose.translation.iter()) {
                hash.write(&v.to_bits().to_le_bytes());
            }
        }
        format!("{:016x}", hash.0)
    }
}

/// 64-bit FNV-1a: tiny, stable across platforms and versions (unlike std's hashers).
struct Fnv1a(u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv1a {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
}
