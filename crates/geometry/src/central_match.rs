//! The central match of a pair, as D2-Net's and LoFTR's scene-info files give each pair: the
//! valid pixel of the first image nearest its centre whose point lands inside the second image
//! on the second image's surface, and where it lands.

use crate::camera::Camera;
use crate::depth::DepthMap;

/// The second image's depth where the point lands must be within this share of the point's
/// depth in the second camera.
pub const CENTRAL_MATCH_TOLERANCE: f64 = 0.025;

/// Every pixel of a `width` × `height` image (row-major index), nearest to the image centre
/// first (ties in row-major order): the order [`central_match`] tries pixels in, the same for
/// every image of one size.
pub fn pixels_by_centre(width: u32, height: u32) -> Vec<u32> {
    let (w, h) = (f64::from(width), f64::from(height));
    let distance = |i: u32| {
        let (u, v) = (f64::from(i % width) + 0.5 - w / 2.0, f64::from(i / width) + 0.5 - h / 2.0);
        u * u + v * v
    };
    let mut order: Vec<u32> = (0..width * height).collect();
    order.sort_by(|&a, &b| distance(a).total_cmp(&distance(b)));
    order
}

/// `[x_a, y_a, x_b, y_b]`: the valid pixel of `a` (depth `depth_a`, in `order`, from
/// [`pixels_by_centre`] of its size) nearest its centre whose point, moved into camera `b`,
/// lies in front of it, inside its image, and within [`CENTRAL_MATCH_TOLERANCE`] of `b`'s depth
/// where it lands (`depth_b` at the pixel whose centre is nearest); and the point's position
/// in `b`. Pixel coordinates with pixel centres at +0.5. None when no pixel of `a` has one.
pub fn central_match(
    (depth_a, camera_a): (&DepthMap, &Camera),
    (depth_b, camera_b): (&DepthMap, &Camera),
    order: &[u32],
) -> Option<[f64; 4]> {
    let b_from_a = camera_b.world_from_camera.inverse().compose(&camera_a.world_from_camera);
    let (wa, wb, hb) = (depth_a.width(), f64::from(depth_b.width()), f64::from(depth_b.height()));
    order.iter().find_map(|&i| {
        let (u, v) = (i % wa, i / wa);
        let z = f64::from(depth_a.get(u, v).filter(|d| d.is_finite() && *d > 0.0)?);
        let in_b = b_from_a.transform(&camera_a.back_project_pixel(u, v, z));
        let (x, y) = camera_b.intrinsics.project(&in_b)?;
        if !(x >= 0.0 && x < wb && y >= 0.0 && y < hb) {
            return None;
        }
        let seen = f64::from(depth_b.get(x.floor() as u32, y.floor() as u32)?);
        let agrees = seen.is_finite() && (seen - in_b.z).abs() <= CENTRAL_MATCH_TOLERANCE * in_b.z;
        agrees.then(|| [f64::from(u) + 0.5, f64::from(v) + 0.5, x, y])
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Intrinsics, Pose};

    fn camera(width: u32, height: u32, x: f64) -> Camera {
        let mut pose = Pose::identity();
        pose.translation.x = x;
        Camera {
            intrinsics: Intrinsics {
                fx: 10.0,
                fy: 10.0,
                cx: f64::from(width) / 2.0,
                cy: f64::from(height) / 2.0,
            },
            width,
            height,
            world_from_camera: pose,
        }
    }

    #[test]
    fn the_centre_order_starts_at_the_middle_pixels_and_covers_every_pixel_once() {
        let order = pixels_by_centre(4, 2);
        // Centre (2, 1): pixels (1, 0), (2, 0), (1, 1), (2, 1) are all 0.5√2 away.
        assert_eq!(&order[..4], &[1, 2, 5, 6]);
        let mut sorted = order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..8).collect::<Vec<_>>());
    }

    #[test]
    fn a_plane_seen_from_a_shifted_camera_matches_its_centre_shifted_by_the_disparity() {
        // A wall 2 m in front of both cameras; b is 0.2 m to the right of a: a's central
        // pixel lands fx · 0.2 / 2 = 1 pixel to the left in b.
        let (a, b) = (camera(8, 6, 0.0), camera(8, 6, 0.2));
        let wall = DepthMap::new(8, 6, vec![2.0; 48]).unwrap();
        let order = pixels_by_centre(8, 6);
        let m = central_match((&wall, &a), (&wall, &b), &order).unwrap();
        assert_eq!(m[..2], [3.5, 2.5]);
        assert!((m[2] - 2.5).abs() < 1e-9 && (m[3] - 2.5).abs() < 1e-9, "{m:?}");
        // b sees something nearer there: no pixel of a agrees, no match.
        let near = DepthMap::new(8, 6, vec![1.0; 48]).unwrap();
        assert!(central_match((&wall, &a), (&near, &b), &order).is_none());
        // Invalid pixels of a are skipped: the first valid one in centre order is taken.
        let mut holes = vec![2.0f32; 48];
        holes[3 + 2 * 8] = 0.0;
        let holes = DepthMap::new(8, 6, holes).unwrap();
        let m = central_match((&holes, &a), (&wall, &b), &order).unwrap();
        assert_eq!(m[..2], [4.5, 2.5]);
    }
}
