use geometry::DepthMap;
use nalgebra::Vector3;
use scenes::Frame;

use crate::features::{Features, DESCRIPTOR_LEN};

/// A gallery frame's keypoints that have valid depth, with their world points.
#[derive(Debug, Clone)]
pub struct GalleryPoints {
    /// The kept keypoints (a subset of the detected ones, in detection order).
    pub features: Features,
    /// World point of each kept keypoint.
    pub world: Vec<[f64; 3]>,
    /// How many keypoints were detected before dropping those without depth.
    pub detected: usize,
}

/// Lifts `features` of `frame`'s colour image to world points: each keypoint's ray (colour
/// intrinsics) is projected into the depth camera (`frame.camera`, assumed to share the
/// colour camera's centre and axes), the depth of the pixel it lands in is read (nearest
/// pixel, no interpolation), and the camera point ray·z is moved to the world with
/// `world_from_camera`. Keypoints outside the depth image or on invalid depth are dropped.
pub fn lift_gallery(frame: &Frame, features: Features, depth: &DepthMap) -> GalleryPoints {
    let depth_k = frame.camera.intrinsics;
    let pose = frame.camera.world_from_camera;
    let (w, h) = (depth.width(), depth.height());
    let detected = features.len();
    let mut points = Vec::new();
    let mut descriptors = Vec::new();
    let mut world = Vec::new();
    for (i, p) in features.points.iter().enumerate() {
        let ray = features.intrinsics.ray(p[0], p[1]);
        let Some((x, y)) = depth_k.project(&ray) else { continue };
        if !(x >= 0.0 && y >= 0.0 && x < w as f64 && y < h as f64) {
            continue;
        }
        let Some(z) = depth.get(x as u32, y as u32) else { continue };
        let cam: Vector3<f64> = ray * z as f64;
        let wp = pose.transform(&cam);
        points.push(*p);
        descriptors.extend_from_slice(features.descriptor(i));
        world.push([wp.x, wp.y, wp.z]);
    }
    debug_assert_eq!(descriptors.len(), points.len() * DESCRIPTOR_LEN);
    GalleryPoints { features: Features { points, descriptors, ..features }, world, detected }
}
