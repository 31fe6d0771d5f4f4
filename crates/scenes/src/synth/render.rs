//! Ray casting: nearest hit, Lambertian shading, and images with exact z-depth.

use geometry::{Camera, DepthMap};
use image::RgbImage;
use nalgebra::Vector3;
use rayon::prelude::*;

use super::shapes::{Object, SurfaceHit};
use super::texture::{Rgb, Texture};
use super::{Hit, SyntheticScene};

/// Fraction of light every surface gets regardless of its orientation.
const AMBIENT: f64 = 0.55;

/// The fixed light, from above and a little to the side, so faces of different
/// orientation differ in brightness as in a real room.
fn light_direction() -> Vector3<f64> {
    Vector3::new(0.3, 0.2, 0.93).normalize()
}

impl SyntheticScene {
    /// The first surface met by the ray `origin + t·dir` (t > 0) from inside the room;
    /// `Hit::distance` is t, so it is metres for a unit `dir`. `None` if the origin is
    /// outside the room.
    pub fn cast_ray(&self, origin: &Vector3<f64>, dir: &Vector3<f64>) -> Option<Hit> {
        let (hit, texture) = self.nearest(origin, dir, self.objects.iter().map(|o| (0.0, o)))?;
        Some(Hit {
            distance: hit.t,
            point: origin + dir * hit.t,
            normal: hit.normal,
            colour: shade(texture, &hit),
        })
    }

    /// The nearest hit among the room and `objects`, given as (lower bound on the ray
    /// parameter of any hit, object) in increasing order of the bound.
    fn nearest<'a>(
        &'a self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        objects: impl Iterator<Item = (f64, &'a Object)>,
    ) -> Option<(SurfaceHit, &'a Texture)> {
        let (mut best, face) = self.room.exit(origin, dir)?;
        let mut texture = self.room.texture(face);
        let inv = dir.map(|d| 1.0 / d);
        for (bound, object) in objects {
            if bound >= best.t {
                break;
            }
            if !object.bounds_hit_before(origin, &inv, best.t) {
                continue;
            }
            if let Some(hit) = object.intersect(origin, dir).filter(|h| h.t < best.t) {
                best = hit;
                texture = object.texture();
            }
        }
        Some((best, texture))
    }

    /// Renders a view: colour averaged over `supersampling²` rays per pixel, and z-depth
    /// (metres along the camera's z axis; 0 where nothing is hit) of the ray through the
    /// pixel centre (u + 0.5, v + 0.5). Rows are rendered in parallel.
    pub fn render(&self, camera: &Camera) -> (RgbImage, DepthMap) {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let pose = &camera.world_from_camera;
        let k = &camera.intrinsics;
        let n = self.config.supersampling.max(1) as usize;
        let offsets: Vec<f64> = (0..n).map(|i| (i as f64 + 0.5) / n as f64).collect();
        // Each pixel tests only the objects whose image footprint covers it, nearest first,
        // and stops at the first whose nearest possible depth is beyond the hit so far.
        let mut footprints: Vec<(ScreenBox, &Object)> = self
            .objects
            .iter()
            .map(|o| (ScreenBox::of(o, camera), o))
            .filter(|(b, _)| b.z_near.is_finite())
            .collect();
        footprints.sort_by(|a, b| a.0.z_near.total_cmp(&b.0.z_near));
        let mut rgb = vec![0u8; w * h * 3];
        let mut depth = vec![0f32; w * h];
        rgb.par_chunks_mut(w * 3).zip(depth.par_chunks_mut(w)).enumerate().for_each(
            |(v, (rgb_row, depth_row))| {
                let y = v as f64;
                let row: Vec<&(ScreenBox, &Object)> =
                    footprints.iter().filter(|(b, _)| b.covers_row(y)).collect();
                for u in 0..w {
                    let x = u as f64;
                    // The camera-space ray has unit z, so its world-space ray parameter is z-depth.
                    let cast = |dx: f64, dy: f64| {
                        let candidates =
                            row.iter().filter(|(b, _)| b.covers_column(x)).map(|(b, o)| (b.z_near, *o));
                        self.nearest(&pose.translation, &(pose.rotation * k.ray(x + dx, y + dy)), candidates)
                    };
                    let centre = cast(0.5, 0.5);
                    depth_row[u] = centre.map_or(0.0, |(hit, _)| hit.t as f32);
                    let colour = if n == 1 {
                        centre.map_or([0.0; 3], |(hit, texture)| shade(texture, &hit))
                    } else {
                        let mut sum = [0.0f32; 3];
                        for dy in &offsets {
                            for dx in &offsets {
                                if let Some((hit, texture)) = cast(*dx, *dy) {
                                    let c = shade(texture, &hit);
                                    (0..3).for_each(|i| sum[i] += c[i]);
                                }
                            }
                        }
                        sum.map(|s| s / (n * n) as f32)
                    };
                    for (out, c) in rgb_row[3 * u..3 * u + 3].iter_mut().zip(colour) {
                        *out = (c * 255.0).round().clamp(0.0, 255.0) as u8;
                    }
                }
            },
        );
        #[allow(clippy::expect_used, reason = "the buffers were made width × height")]
        let image = RgbImage::from_raw(w as u32, h as u32, rgb).expect("buffer is width × height × 3");
        #[allow(clippy::expect_used, reason = "the buffers were made width × height")]
        let depth = DepthMap::new(w as u32, h as u32, depth).expect("buffer is width × height");
        (image, depth)
    }
}

/// A conservative image-space bounding rectangle of an object (pixel-corner coordinates)
/// and a lower bound on the z-depth of its points.
#[derive(Debug, Clone, Copy)]
struct ScreenBox {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    z_near: f64,
}

impl ScreenBox {
    /// Depth of the near plane the bounding box is clipped at.
    const NEAR: f64 = 1e-3;

    /// The solid lies in the convex hull of its bounding box's corners. The part of that box
    /// in front of the near plane is the hull of its corners there and of its edges'
    /// crossings of the plane, so the rectangle of their projections bounds the object's
    /// image and their least z its depth. Nothing nearer than the plane is visible unless
    /// the camera is within `NEAR` × (longest corner ray) of the box; then the object may
    /// appear anywhere, at any depth.
    fn of(object: &Object, camera: &Camera) -> Self {
        let camera_from_world = camera.world_from_camera.inverse();
        let (lo, hi) = object.bounds();
        let corners: Vec<Vector3<f64>> = (0..8)
            .map(|c| {
                let pick = |axis: usize| if c >> axis & 1 == 0 { lo[axis] } else { hi[axis] };
                camera_from_world.transform(&Vector3::new(pick(0), pick(1), pick(2)))
            })
            .collect();
        let mut points: Vec<Vector3<f64>> = corners.iter().copied().filter(|p| p.z >= Self::NEAR).collect();
        if points.len() < 8 {
            let k = &camera.intrinsics;
            let (w, h) = (camera.width as f64, camera.height as f64);
            let longest_ray = [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)]
                .into_iter()
                .map(|(x, y)| k.ray(x, y).norm())
                .fold(0.0, f64::max);
            let centre = camera.world_from_camera.translation;
            let gap = Vector3::from_fn(|i, _| (lo[i] - centre[i]).max(centre[i] - hi[i]).max(0.0)).norm();
            if gap <= Self::NEAR * longest_ray {
                return Self::EVERYWHERE;
            }
            for (i, j) in
                (0..8).flat_map(|i| (0..3).map(move |axis| (i, i | 1 << axis))).filter(|(i, j)| i != j)
            {
                let (a, b) = (corners[i], corners[j]);
                if (a.z - Self::NEAR) * (b.z - Self::NEAR) < 0.0 {
                    points.push(a + (b - a) * ((Self::NEAR - a.z) / (b.z - a.z)));
                }
            }
        }
        let mut b = Self::NOWHERE;
        for p in points {
            let (x, y) = (
                camera.intrinsics.fx * p.x / p.z + camera.intrinsics.cx,
                camera.intrinsics.fy * p.y / p.z + camera.intrinsics.cy,
            );
            b = Self {
                x0: b.x0.min(x),
                x1: b.x1.max(x),
                y0: b.y0.min(y),
                y1: b.y1.max(y),
                z_near: b.z_near.min(p.z),
            };
        }
        b
    }

    const EVERYWHERE: Self = Self {
        x0: f64::NEG_INFINITY,
        x1: f64::INFINITY,
        y0: f64::NEG_INFINITY,
        y1: f64::INFINITY,
        z_near: 0.0,
    };

    /// Covers no pixel (the empty rectangle, inverted).
    const NOWHERE: Self = Self {
        x0: f64::INFINITY,
        x1: f64::NEG_INFINITY,
        y0: f64::INFINITY,
        y1: f64::NEG_INFINITY,
        z_near: f64::INFINITY,
    };

    /// Whether the rectangle meets pixel row `y` (the band [y, y + 1]).
    fn covers_row(&self, y: f64) -> bool {
        self.y0 <= y + 1.0 && self.y1 >= y
    }

    fn covers_column(&self, x: f64) -> bool {
        self.x0 <= x + 1.0 && self.x1 >= x
    }
}

/// Texture colour under the ambient + Lambertian light.
fn shade(texture: &Texture, hit: &SurfaceHit) -> Rgb {
    let albedo = texture.colour(hit.uv[0], hit.uv[1]);
    let gain = (AMBIENT + (1.0 - AMBIENT) * hit.normal.dot(&light_direction()).max(0.0)) as f32;
    albedo.map(|c| c * gain)
}
