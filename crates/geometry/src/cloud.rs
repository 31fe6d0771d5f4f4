use rand::SeedableRng;
use rayon::prelude::*;

use crate::camera::Camera;
use crate::depth::DepthMap;
use crate::error::{GeometryError, Result};
use crate::normals::{camera_normals, NormalSupport};
use crate::Point3;

/// Which valid pixels become points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PointSampling {
    /// Every valid pixel.
    All,
    /// `count` valid pixels drawn uniformly without replacement (all of them if fewer),
    /// reproducibly from `seed`. The paper used 5,000 per image.
    Random { count: usize, seed: u64 },
}

/// How to build a [`SurfaceCloud`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudOptions {
    pub sampling: PointSampling,
    /// Estimate a normal per point with this support (needed for normal-weighted NSO).
    pub normals: Option<NormalSupport>,
}

/// World-space points of one depth map, with optional unit normals (NaN where undefined).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SurfaceCloud {
    pub points: Vec<Point3>,
    /// Empty when normals were not requested, otherwise one per point.
    pub normals: Vec<Point3>,
    /// Number of valid depth pixels in the source map (before sampling).
    pub valid_pixels: usize,
    /// The row-major pixel index (v·width + u) each point was back-projected from; empty
    /// for clouds that do not come from a depth map.
    pub pixels: Vec<u32>,
    /// Each point's depth in the camera it was seen by (what a relative radius scales with);
    /// empty for clouds that do not come from a depth map.
    pub depths: Vec<f32>,
}

impl SurfaceCloud {
    /// Back-projects the (sampled) valid pixels of `depth` through `camera` into the world.
    pub fn from_depth(depth: &DepthMap, camera: &Camera, options: &CloudOptions) -> Result<Self> {
        depth.check_size(camera.width, camera.height)?;
        let width = depth.width() as usize;
        let mut pixels: Vec<u32> = depth
            .values()
            .iter()
            .enumerate()
            .filter(|(_, d)| d.is_finite() && **d > 0.0)
            .map(|(i, _)| i as u32)
            .collect();
        let valid_pixels = pixels.len();
        if let PointSampling::Random { count, seed } = options.sampling {
            if count == 0 {
                return Err(GeometryError::InvalidParameter("sampling count must be positive".into()));
            }
            if count < pixels.len() {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                let mut chosen: Vec<u32> = rand::seq::index::sample(&mut rng, pixels.len(), count)
                    .into_iter()
                    .map(|i| pixels[i])
                    .collect();
                // Row-major order keeps neighbouring points close in memory.
                chosen.sort_unstable();
                pixels = chosen;
            }
        }
        let pose = &camera.world_from_camera;
        let points: Vec<Point3> = pixels
            .par_iter()
            .with_min_len(1024)
            .map(|&i| {
                let (u, v) = ((i as usize % width) as u32, (i as usize / width) as u32);
                let w = pose.transform(&camera.back_project_pixel(u, v, depth.values()[i as usize] as f64));
                [w.x as f32, w.y as f32, w.z as f32]
            })
            .collect();
        let normals = match options.normals {
            Some(support) => camera_normals(depth, camera, support, &pixels)
                .into_par_iter()
                .map(|n| {
                    let w = pose.rotation * n;
                    [w.x as f32, w.y as f32, w.z as f32]
                })
                .collect(),
            None => Vec::new(),
        };
        let depths = pixels.iter().map(|&i| depth.values()[i as usize]).collect();
        Ok(Self { points, normals, valid_pixels, pixels, depths })
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    pub fn has_normals(&self) -> bool {
        !self.normals.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::{Intrinsics, Pose};

    fn camera(w: u32, h: u32) -> Camera {
        Camera {
            intrinsics: Intrinsics::new(100.0, 100.0, w as f64 / 2.0, h as f64 / 2.0).unwrap(),
            width: w,
            height: h,
            world_from_camera: Pose::identity(),
        }
    }

    #[test]
    fn normals_of_a_tilted_plane_match_the_analytic_normal() {
        // Plane n·p = d with n tilted 30° about the y axis; depth z = d / (n·ray).
        let cam = camera(40, 30);
        let n = Vector3::new(-(30f64.to_radians().sin()), 0.0, -(30f64.to_radians().cos()));
        let d = -2.0;
        let mut values = Vec::new();
        for v in 0..30 {
            for u in 0..40 {
                let ray = cam.intrinsics.ray(u as f64 + 0.5, v as f64 + 0.5);
                values.push((d / n.dot(&ray)) as f32);
            }
        }
        let depth = DepthMap::new(40, 30, values).unwrap();
        let cloud = SurfaceCloud::from_depth(
            &depth,
            &cam,
            &CloudOptions { sampling: PointSampling::All, normals: Some(NormalSupport::Pixels3x3) },
        )
        .unwrap();
        assert_eq!(cloud.len(), 1200);
        for normal in &cloud.normals {
            let got = Vector3::new(normal[0] as f64, normal[1] as f64, normal[2] as f64);
            assert!((got - n).norm() < 1e-3, "normal {got:?} vs {n:?}");
        }
    }

    #[test]
    fn isolated_or_collinear_pixels_have_nan_normals_and_sampling_is_seeded() {
        let cam = camera(5, 5);
        let mut values = vec![0.0f32; 25];
        values[12] = 1.0; // isolated pixel
        values[0] = 1.0;
        values[1] = 1.0;
        values[2] = 1.0; // a row of three on one depth: collinear
        let depth = DepthMap::new(5, 5, values).unwrap();
        let cloud = SurfaceCloud::from_depth(
            &depth,
            &cam,
            &CloudOptions { sampling: PointSampling::All, normals: Some(NormalSupport::Pixels3x3) },
        )
        .unwrap();
        assert_eq!(cloud.valid_pixels, 4);
        assert!(cloud.normals.iter().all(|n| n[0].is_nan()));

        let flat = DepthMap::new(40, 30, vec![2.0; 1200]).unwrap();
        let big = camera(40, 30);
        let sample = |seed| {
            let opts = CloudOptions { sampling: PointSampling::Random { count: 100, seed }, normals: None };
            SurfaceCloud::from_depth(&flat, &big, &opts).unwrap()
        };
        assert_eq!(sample(7).len(), 100);
        assert_eq!(sample(7), sample(7));
        assert_ne!(sample(7), sample(8));
    }
}
