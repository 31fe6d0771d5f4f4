//! The frame sequence: a handheld-like trajectory in blocks of [`BLOCK_LEN`] frames, each
//! block ending with views derived from trajectory frames (zooms, near-duplicates,
//! crop-outs, oblique and unrelated views).

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use geometry::{Camera, Pose};

use super::layout::Trajectory;
use super::{FrameKind, SynthCamera, SyntheticScene};
use crate::split::Split;

/// Frames per block of the split rule ([`crate::split`]: block = index / 50).
pub const BLOCK_LEN: usize = crate::split::BLOCK;
/// The first frames of each block follow the trajectory; the rest are derived views.
pub const TRAJECTORY_PER_BLOCK: usize = 32;

/// The derived kinds, cycled through the derived slots of every block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Derived {
    ZoomIn,
    ZoomOut,
    NearDuplicate,
    CropOut,
    Oblique,
    Unrelated,
}

const DERIVED: [Derived; 6] = [
    Derived::ZoomIn,
    Derived::ZoomOut,
    Derived::NearDuplicate,
    Derived::CropOut,
    Derived::Oblique,
    Derived::Unrelated,
];

/// Derived cameras keep at least this distance from every surface.
const CAMERA_CLEARANCE_M: f64 = 0.3;
/// Attempts (each with a fresh parent and parameters) before falling back to a near-duplicate.
const ATTEMPTS: usize = 200;

/// Whether block `b` holds training frames under the project's split rule.
fn is_train_block(b: usize) -> bool {
    Split::of_index(b * BLOCK_LEN) == Split::Train
}

fn is_trajectory_slot(i: usize) -> bool {
    i % BLOCK_LEN < TRAJECTORY_PER_BLOCK
}

/// A `world_from_camera` pose at `position` looking along `forward`, with the image's up
/// towards world +z and then turned by `roll` radians about the viewing axis.
pub(super) fn look_pose(position: Vector3<f64>, forward: &Vector3<f64>, roll: f64) -> Pose {
    let f = forward.normalize();
    let right = f.cross(&Vector3::z()).normalize();
    let down = f.cross(&right);
    let (s, c) = roll.sin_cos();
    let rotation = Matrix3::from_columns(&[right * c + down * s, down * c - right * s, f]);
    Pose { rotation, translation: position }
}

fn forward(pose: &Pose) -> Vector3<f64> {
    pose.rotation.column(2).into_owned()
}

pub(super) fn generate(
    scene: &SyntheticScene,
    trajectory: &Trajectory,
    rng: &mut ChaCha8Rng,
) -> Vec<SynthCamera> {
    let config = scene.config();
    let trajectory_frames: Vec<usize> = (0..config.frames).filter(|&i| is_trajectory_slot(i)).collect();
    let mut poses: Vec<Option<Pose>> = vec![None; config.frames];
    for (k, &i) in trajectory_frames.iter().enumerate() {
        let s = k as f64 / trajectory_frames.len() as f64;
        let (look, roll) = trajectory.look(s);
        poses[i] = Some(look_pose(trajectory.position(s), &look, roll));
    }
    let base = Camera {
        intrinsics: config.intrinsics(),
        width: config.width,
        height: config.height,
        world_from_camera: Pose::identity(),
    };
    let deriver = Deriver { scene };
    (0..config.frames)
        .map(|i| {
            let (pose, kind) = match poses[i] {
                Some(pose) => (pose, FrameKind::Trajectory),
                None => {
                    let block = i / BLOCK_LEN;
                    let slot = i % BLOCK_LEN - TRAJECTORY_PER_BLOCK;
                    // Every other derived view takes its parent from another training block,
                    // so validation and test frames have related training frames; the
                    // alternation shifts each round of kinds so every kind gets both.
                    let round = slot / DERIVED.len();
                    let cross_block = (slot + round) % 2 == 1;
                    let in_blocks = |keep: &dyn Fn(usize) -> bool| -> Vec<usize> {
                        trajectory_frames.iter().copied().filter(|p| keep(p / BLOCK_LEN)).collect()
                    };
                    let mut parents = in_blocks(&|b| cross_block && b != block && is_train_block(b));
                    if parents.is_empty() {
                        parents = in_blocks(&|b| b == block);
                    }
                    deriver.derive(DERIVED[slot % DERIVED.len()], &parents, &poses, rng)
                }
            };
            SynthCamera { index: i, camera: Camera { world_from_camera: pose, ..base }, kind }
        })
        .collect()
}

struct Deriver<'a> {
    scene: &'a SyntheticScene,
}

impl Deriver<'_> {
    fn derive(
        &self,
        kind: Derived,
        parents: &[usize],
        poses: &[Option<Pose>],
        rng: &mut ChaCha8Rng,
    ) -> (Pose, FrameKind) {
        #[allow(clippy::expect_used, reason = "parents are trajectory frames, which are posed first")]
        let parent_pose = |p: usize| poses[p].expect("parents are trajectory frames, posed first");
        for _ in 0..ATTEMPTS {
            let parent = parents[rng.random_range(0..parents.len())];
            let pose = parent_pose(parent);
            let derived = match kind {
                Derived::ZoomIn => self.zoom_in(parent, &pose, rng),
                Derived::ZoomOut => self.zoom_out(parent, &pose, rng),
                Derived::NearDuplicate => Some(near_duplicate(parent, &pose, rng)),
                Derived::CropOut => self.crop_out(parent, &pose, rng),
                Derived::Oblique => self.oblique(parent, &pose, rng),
                Derived::Unrelated => self.unrelated(parent, &pose, rng),
            };
            if let Some((pose, kind)) = derived.filter(|(p, _)| self.is_free(&p.translation)) {
                return (pose, kind);
            }
        }
        // Tiny motions of a trajectory frame are always free of objects.
        let parent = parents[0];
        near_duplicate(parent, &parent_pose(parent), rng)
    }

    fn is_free(&self, p: &Vector3<f64>) -> bool {
        self.scene.clearance(p) >= CAMERA_CLEARANCE_M
    }

    /// Distance to the first surface along the ray (metres for a unit `dir`).
    fn free_distance(&self, origin: &Vector3<f64>, dir: &Vector3<f64>) -> Option<f64> {
        self.scene.cast_ray(origin, dir).map(|h| h.distance)
    }

    /// Moved forward along the optical axis so the surface at the image centre looks
    /// `zoom` times larger.
    fn zoom_in(&self, parent: usize, pose: &Pose, rng: &mut ChaCha8Rng) -> Option<(Pose, FrameKind)> {
        let axis = forward(pose);
        let depth = self.free_distance(&pose.translation, &axis)?;
        let zoom: f64 = rng.random_range(1.5..3.0);
        // Stay at least half a metre away from what is zoomed on.
        let zoom = zoom.min(depth / 0.5);
        if zoom < 1.5 {
            return None;
        }
        let forward_m = depth * (1.0 - 1.0 / zoom);
        let moved = Pose { translation: pose.translation + axis * forward_m, ..*pose };
        Some((moved, FrameKind::ZoomIn { parent, zoom, forward_m }))
    }

    /// Moved backward along the optical axis so the surface at the image centre looks 1.5–3
    /// times smaller (the recorded `zoom` is below 1).
    fn zoom_out(&self, parent: usize, pose: &Pose, rng: &mut ChaCha8Rng) -> Option<(Pose, FrameKind)> {
        let axis = forward(pose);
        let depth = self.free_distance(&pose.translation, &axis)?;
        let behind = self.free_distance(&pose.translation, &-axis)?;
        let shrink: f64 = rng.random_range(1.5..3.0);
        let back = depth * (shrink - 1.0);
        if back > behind - CAMERA_CLEARANCE_M {
            return None;
        }
        let moved = Pose { translation: pose.translation - axis * back, ..*pose };
        Some((moved, FrameKind::ZoomOut { parent, zoom: 1.0 / shrink, forward_m: -back }))
    }

    /// Turned about the camera centre (pan or tilt) so only part of the view stays shared.
    fn crop_out(&self, parent: usize, pose: &Pose, rng: &mut ChaCha8Rng) -> Option<(Pose, FrameKind)> {
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let (axis, angle) = if rng.random_bool(0.6) {
            (Vector3::y_axis(), rng.random_range(25.0f64..40.0))
        } else {
            (Vector3::x_axis(), rng.random_range(18.0f64..28.0))
        };
        let turn = Rotation3::from_axis_angle(&axis, sign * angle.to_radians());
        let turned = Pose { rotation: pose.rotation * turn.matrix(), ..*pose };
        (forward(&turned).z.abs() < 0.85)
            .then_some((turned, FrameKind::CropOut { parent, rotation_deg: angle }))
    }

    /// Looking at the point at the parent's image centre from 45–70° off its surface normal.
    fn oblique(&self, parent: usize, pose: &Pose, rng: &mut ChaCha8Rng) -> Option<(Pose, FrameKind)> {
        let hit = self.scene.cast_ray(&pose.translation, &forward(pose))?;
        let n = hit.normal;
        let random = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let tangent = random - n * random.dot(&n);
        if tangent.norm() < 0.1 {
            return None;
        }
        let angle: f64 = rng.random_range(45.0..70.0);
        let (s, c) = angle.to_radians().sin_cos();
        let centre = hit.point + (n * c + tangent.normalize() * s) * rng.random_range(1.0..2.5);
        let to_point = hit.point - centre;
        let distance = to_point.norm();
        let view = to_point / distance;
        // The point must be what the new camera sees at its centre, not an occluder.
        let seen = self.free_distance(&centre, &view)?;
        let visible = (seen - distance).abs() < 0.005;
        let sensible = (0.4..=2.4).contains(&centre.z) && view.z.abs() < 0.9;
        (visible && sensible)
            .then(|| (look_pose(centre, &view, 0.0), FrameKind::Oblique { parent, angle_deg: angle }))
    }

    /// Somewhere else in the room, looking roughly the opposite way at another part of it.
    fn unrelated(&self, parent: usize, pose: &Pose, rng: &mut ChaCha8Rng) -> Option<(Pose, FrameKind)> {
        let (lo, hi) = (self.scene.room().min(), self.scene.room().max());
        let centre = Vector3::new(
            rng.random_range(lo.x + 0.5..hi.x - 0.5),
            rng.random_range(lo.y + 0.5..hi.y - 0.5),
            rng.random_range(1.1..1.7),
        );
        let old = forward(pose);
        let yaw = old.y.atan2(old.x) + std::f64::consts::PI + rng.random_range(-0.9..0.9);
        let pitch: f64 = rng.random_range(-0.35..0.1);
        let view = Vector3::new(pitch.cos() * yaw.cos(), pitch.cos() * yaw.sin(), pitch.sin());
        let here = self.scene.cast_ray(&centre, &view)?.point;
        let there = self.scene.cast_ray(&pose.translation, &old)?.point;
        let apart = (here - there).norm() > 2.5 && view.dot(&old) < -0.3;
        (apart && self.scene.clearance(&centre) > 0.5)
            .then(|| (look_pose(centre, &view, 0.0), FrameKind::Unrelated { parent }))
    }
}

/// A tiny motion: 1–4 cm and 0.5–2° about a random axis.
fn near_duplicate(parent: usize, pose: &Pose, rng: &mut ChaCha8Rng) -> (Pose, FrameKind) {
    let random_unit = |rng: &mut ChaCha8Rng| loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        if (0.1..=1.0).contains(&v.norm()) {
            break Unit::new_normalize(v);
        }
    };
    let translation_m = rng.random_range(0.01..0.04);
    let rotation_deg: f64 = rng.random_range(0.5..2.0);
    let shift = random_unit(rng).into_inner() * translation_m;
    let turn = Rotation3::from_axis_angle(&random_unit(rng), rotation_deg.to_radians());
    let moved = Pose { rotation: pose.rotation * turn.matrix(), translation: pose.translation + shift };
    (moved, FrameKind::NearDuplicate { parent, translation_m, rotation_deg })
}
