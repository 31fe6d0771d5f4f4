//! The synthetic scene: a procedurally generated, textured kitchen-sized room, a labelled
//! sequence of camera poses in it, and posed RGB-D frames rendered by exact ray casting and
//! written in the 7-Scenes layout.
//!
//! Everything is a deterministic function of [`SynthConfig`]: the same seed gives the same
//! room, cameras and byte-identical files. The world has z up, metres; the room spans
//! `[0, size]`. Cameras follow the crate conventions (x right, y down, z forward; pixel
//! centres at (u + 0.5, v + 0.5)).
//!
//! The sequence comes in blocks of [`BLOCK_LEN`] frames, matching the split rule used on
//! 7-Scenes (block = index / 50; test if block % 5 == 4, validation if block % 5 == 2, train
//! otherwise): each block is [`TRAJECTORY_PER_BLOCK`] frames of a smooth handheld-like loop
//! followed by views derived from trajectory frames, half of them from frames of another
//! training block, so every split holds every kind and validation/test frames have related
//! training frames.

mod cameras;
mod layout;
mod render;
mod shapes;
mod texture;
mod write;

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use geometry::{Camera, Intrinsics};

pub use cameras::{BLOCK_LEN, TRAJECTORY_PER_BLOCK};
pub use shapes::{Object, Room, Shape};
pub use texture::{Rgb, Texture};
mod noise;
pub use noise::DepthNoise;
pub use write::{write_rooms, write_scene, FrameMeta, RoomMeta, SynthMetadata, METADATA_FILE};

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SynthConfig {
    /// Everything random (room, furniture, textures, cameras) derives from it.
    pub seed: u64,
    /// Number of frames in the sequence.
    pub frames: usize,
    /// Image size in pixels.
    pub width: u32,
    pub height: u32,
    /// Focal lengths in pixels; the principal point is the image centre.
    pub fx: f64,
    pub fy: f64,
    /// Colour rays per pixel along each axis (anti-aliasing); depth always comes from the
    /// single ray through the pixel centre.
    pub supersampling: u32,
    /// The sensor noise added to the written depth (the renderer's depth is exact).
    #[serde(default)]
    pub depth_noise: DepthNoise,
}

impl Default for SynthConfig {
    /// 300 frames of 640×480 with the 7-Scenes focal length (585 px).
    fn default() -> Self {
        Self {
            seed: 0,
            frames: 300,
            width: 640,
            height: 480,
            fx: 585.0,
            fy: 585.0,
            supersampling: 2,
            depth_noise: DepthNoise::None,
        }
    }
}

impl SynthConfig {
    /// The same configuration at another image size, focal lengths scaled to keep the field
    /// of view.
    pub fn with_size(self, width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            fx: self.fx * width as f64 / self.width as f64,
            fy: self.fy * height as f64 / self.height as f64,
            ..self
        }
    }

    /// The rendering intrinsics (pixel-corner convention, principal point at the centre).
    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics { fx: self.fx, fy: self.fy, cx: self.width as f64 / 2.0, cy: self.height as f64 / 2.0 }
    }
}

/// How a frame was made. Derived views name the trajectory frame (`parent`) they were made
/// from. In JSON: `{"kind": "zoom_in", "parent": 12, "zoom": 2.1, "forward_m": 1.3}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum FrameKind {
    /// A frame of the handheld-like loop; consecutive ones overlap strongly.
    Trajectory,
    /// The parent moved `forward_m` metres along its optical axis, so that the surface at the
    /// image centre appears `zoom` (1.5–3) times larger.
    ZoomIn { parent: usize, zoom: f64, forward_m: f64 },
    /// The parent moved back along its optical axis (`forward_m` < 0), so that the surface at
    /// the image centre appears `zoom` (1/3–2/3) times as large.
    ZoomOut { parent: usize, zoom: f64, forward_m: f64 },
    /// The parent moved by `translation_m` (1–4 cm) and turned by `rotation_deg` (0.5–2°).
    NearDuplicate { parent: usize, translation_m: f64, rotation_deg: f64 },
    /// The parent turned about its centre by `rotation_deg` (a pan of 25–40° or a tilt of
    /// 18–28°), so only part of the view is shared.
    CropOut { parent: usize, rotation_deg: f64 },
    /// The surface point at the parent's image centre, seen at `angle_deg` (45–70°) from its
    /// normal, at the new image centre.
    Oblique { parent: usize, angle_deg: f64 },
    /// Elsewhere in the room, looking the other way at another part of it than `parent`.
    Unrelated { parent: usize },
}

impl FrameKind {
    /// Every kind's label, in JSON spelling.
    pub const LABELS: [&'static str; 7] =
        ["trajectory", "zoom_in", "zoom_out", "near_duplicate", "crop_out", "oblique", "unrelated"];

    /// The same kind with its parent renumbered by `offset` (rooms written one after another).
    #[must_use]
    pub fn shifted(self, offset: usize) -> Self {
        match self {
            Self::Trajectory => Self::Trajectory,
            Self::ZoomIn { parent, zoom, forward_m } => {
                Self::ZoomIn { parent: parent + offset, zoom, forward_m }
            }
            Self::ZoomOut { parent, zoom, forward_m } => {
                Self::ZoomOut { parent: parent + offset, zoom, forward_m }
            }
            Self::NearDuplicate { parent, translation_m, rotation_deg } => {
                Self::NearDuplicate { parent: parent + offset, translation_m, rotation_deg }
            }
            Self::CropOut { parent, rotation_deg } => Self::CropOut { parent: parent + offset, rotation_deg },
            Self::Oblique { parent, angle_deg } => Self::Oblique { parent: parent + offset, angle_deg },
            Self::Unrelated { parent } => Self::Unrelated { parent: parent + offset },
        }
    }

    /// The frame this one was derived from.
    pub fn parent(&self) -> Option<usize> {
        match *self {
            Self::Trajectory => None,
            Self::ZoomIn { parent, .. }
            | Self::ZoomOut { parent, .. }
            | Self::NearDuplicate { parent, .. }
            | Self::CropOut { parent, .. }
            | Self::Oblique { parent, .. }
            | Self::Unrelated { parent } => Some(parent),
        }
    }

    /// The parent and zoom factor of a zoom-in or zoom-out view.
    pub fn zoom(&self) -> Option<(usize, f64)> {
        match *self {
            Self::ZoomIn { parent, zoom, .. } | Self::ZoomOut { parent, zoom, .. } => Some((parent, zoom)),
            _ => None,
        }
    }

    /// The kind's label, as in JSON (one of [`Self::LABELS`]).
    pub fn label(&self) -> &'static str {
        let i = match self {
            Self::Trajectory => 0,
            Self::ZoomIn { .. } => 1,
            Self::ZoomOut { .. } => 2,
            Self::NearDuplicate { .. } => 3,
            Self::CropOut { .. } => 4,
            Self::Oblique { .. } => 5,
            Self::Unrelated { .. } => 6,
        };
        Self::LABELS[i]
    }
}

/// One frame of the sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SynthCamera {
    /// Position in the sequence (the `NNNNNN` of `frame-NNNNNN`).
    pub index: usize,
    /// Intrinsics, image size and `world_from_camera`.
    pub camera: Camera,
    /// How the frame was made, and from which frame.
    pub kind: FrameKind,
}

impl SynthCamera {
    /// The 7-Scenes frame name, `frame-NNNNNN`.
    pub fn name(&self) -> String {
        format!("frame-{:06}", self.index)
    }
}

/// Where a ray meets the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Ray parameter: `point = origin + distance · dir` (metres for a unit direction).
    pub distance: f64,
    /// The hit point in world coordinates.
    pub point: Vector3<f64>,
    /// Unit surface normal, on the side the ray came from.
    pub normal: Vector3<f64>,
    /// Shaded colour, RGB in [0, 1].
    pub colour: Rgb,
}

/// A room with objects, and the cameras that look at it.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticScene {
    config: SynthConfig,
    room: Room,
    objects: Vec<Object>,
    cameras: Vec<SynthCamera>,
}

impl SyntheticScene {
    /// `rooms` rooms of `config`'s `frames` frames in all (the first rooms one more where
    /// they do not divide evenly), room r from seed `config.seed + r`, for [`write_rooms`].
    pub fn rooms(config: &SynthConfig, rooms: usize) -> Vec<Self> {
        (0..rooms)
            .map(|r| {
                let frames = config.frames / rooms + usize::from(r < config.frames % rooms);
                Self::generate(&SynthConfig { seed: config.seed + r as u64, frames, ..*config })
            })
            .collect()
    }

    /// The random room, furniture and camera sequence of `config.seed`. The room does not
    /// depend on the number of frames or image size.
    pub fn generate(config: &SynthConfig) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let (room, objects, trajectory) = layout::generate(&mut rng);
        let mut scene = Self::from_parts(*config, room, objects, Vec::new());
        // A stream of its own, so cameras do not shift the room's random numbers.
        rng.set_stream(1);
        scene.cameras = cameras::generate(&scene, &trajectory, &mut rng);
        scene
    }

    /// A hand-built scene (tests, demos). Cameras must be inside the room; only
    /// `config.supersampling` matters for rendering.
    pub fn from_parts(
        config: SynthConfig,
        room: Room,
        objects: Vec<Object>,
        cameras: Vec<SynthCamera>,
    ) -> Self {
        Self { config, room, objects, cameras }
    }

    /// The configuration the scene was generated (or built) with.
    pub fn config(&self) -> &SynthConfig {
        &self.config
    }

    /// The room's shell (walls, floor, ceiling).
    pub fn room(&self) -> &Room {
        &self.room
    }

    /// The furniture.
    pub fn objects(&self) -> &[Object] {
        &self.objects
    }

    /// The frame sequence, in order (`cameras()[i].index == i`).
    pub fn cameras(&self) -> &[SynthCamera] {
        &self.cameras
    }

    /// Distance from `p` to the nearest surface: positive in free space, negative inside an
    /// object or outside the room.
    pub fn clearance(&self, p: &Vector3<f64>) -> f64 {
        self.objects.iter().map(|o| o.signed_distance(p)).fold(self.room.clearance(p), f64::min)
    }
}
