//! The frustum-overlap baseline (RelocNet, Balntas et al. 2018): how much of one camera's
//! viewing frustum, truncated at `near` and `far`, lies inside the other's.
//!
//! [`frustum_overlap`] is exact: the truncated frustums are convex polyhedra; x's is clipped
//! by the six half-spaces of y's and the volumes are summed over tetrahedra.
//! [`frustum_overlap_monte_carlo`] samples points uniformly in x's frustum instead; it is
//! the independent check of the exact version.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};

use crate::camera::Camera;
use crate::error::{GeometryError, Result};

/// A camera's viewing volume between depths `near` and `far` (z in camera coordinates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frustum {
    pub camera: Camera,
    pub near: f64,
    pub far: f64,
}

impl Frustum {
    pub fn new(camera: Camera, near: f64, far: f64) -> Result<Self> {
        if !(near >= 0.0 && far > near && far.is_finite()) {
            return Err(GeometryError::InvalidParameter(format!(
                "frustum needs 0 ≤ near < far, got near={near} far={far}"
            )));
        }
        Ok(Self { camera, near, far })
    }

    /// World-space corners of the image rectangle at depth z: TL, TR, BR, BL.
    fn corners_at(&self, z: f64) -> [Vector3<f64>; 4] {
        let (w, h) = (self.camera.width as f64, self.camera.height as f64);
        let pose = &self.camera.world_from_camera;
        [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]
            .map(|(x, y)| pose.transform(&(self.camera.intrinsics.ray(x, y) * z)))
    }

    /// The frustum as a convex polyhedron (a pyramid when `near` is 0).
    pub fn polyhedron(&self) -> ConvexPolyhedron {
        let far = self.corners_at(self.far);
        let mut faces = vec![far.to_vec()];
        if self.near > 0.0 {
            let near = self.corners_at(self.near);
            faces.push(near.iter().rev().copied().collect());
            for i in 0..4 {
                let j = (i + 1) % 4;
                faces.push(vec![near[i], near[j], far[j], far[i]]);
            }
        } else {
            let apex = self.camera.world_from_camera.translation;
            for i in 0..4 {
                faces.push(vec![apex, far[(i + 1) % 4], far[i]]);
            }
        }
        ConvexPolyhedron { faces }
    }

    /// Half-spaces {p : n·p ≤ d} whose intersection is the frustum.
    fn half_spaces(&self) -> Vec<(Vector3<f64>, f64)> {
        let pose = &self.camera.world_from_camera;
        let c = pose.translation;
        let forward = pose.rotation * Vector3::z();
        let far = self.corners_at(self.far);
        let mut planes: Vec<(Vector3<f64>, f64)> = (0..4)
            .map(|i| {
                // Outward normal of the side through the centre and two far corners.
                let mut n = (far[i] - c).cross(&(far[(i + 1) % 4] - c)).normalize();
                let inside = c + forward * self.far;
                if n.dot(&(inside - c)) > 0.0 {
                    n = -n;
                }
                (n, n.dot(&c))
            })
            .collect();
        planes.push((forward, forward.dot(&c) + self.far));
        planes.push((-forward, -(forward.dot(&c) + self.near)));
        planes
    }

    /// Whether a world point lies inside the frustum.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        let cam = self.camera.world_from_camera.inverse().transform(p);
        if cam.z < self.near || cam.z > self.far || cam.z <= 0.0 {
            return false;
        }
        let k = &self.camera.intrinsics;
        let (x, y) = (k.fx * cam.x / cam.z + k.cx, k.fy * cam.y / cam.z + k.cy);
        x >= 0.0 && y >= 0.0 && x <= self.camera.width as f64 && y <= self.camera.height as f64
    }

    pub fn volume(&self) -> f64 {
        self.polyhedron().volume()
    }
}

/// A convex polyhedron as a list of planar polygonal faces.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvexPolyhedron {
    pub faces: Vec<Vec<Vector3<f64>>>,
}

impl ConvexPolyhedron {
    fn vertex_mean(&self) -> Option<Vector3<f64>> {
        let n: usize = self.faces.iter().map(Vec::len).sum();
        (n > 0).then(|| self.faces.iter().flatten().sum::<Vector3<f64>>() / n as f64)
    }

    /// Volume as the sum of tetrahedra from an interior point to each face's triangle fan;
    /// valid for any face orientation because the polyhedron is convex.
    pub fn volume(&self) -> f64 {
        let Some(o) = self.vertex_mean() else { return 0.0 };
        self.faces
            .iter()
            .filter(|f| f.len() >= 3)
            .flat_map(|f| (1..f.len() - 1).map(move |i| (f[0], f[i], f[i + 1])))
            .map(|(a, b, c)| (a - o).dot(&(b - o).cross(&(c - o))).abs() / 6.0)
            .sum()
    }

    /// The part on the side n·p ≤ d: each face is clipped (Sutherland–Hodgman) and the
    /// cut is closed by a cap polygon on the plane.
    pub fn clip(&self, n: &Vector3<f64>, d: f64) -> ConvexPolyhedron {
        const EPS: f64 = 1e-10;
        let mut faces = Vec::with_capacity(self.faces.len() + 1);
        let mut cut: Vec<Vector3<f64>> = Vec::new();
        // A face lying in the plane already closes the cut; a cap would count it twice.
        let mut face_in_plane = false;
        for face in &self.faces {
            if face.iter().all(|p| (n.dot(p) - d).abs() <= EPS) {
                face_in_plane = true;
                faces.push(face.clone());
                continue;
            }
            let mut out = Vec::with_capacity(face.len() + 2);
            for (i, a) in face.iter().enumerate() {
                let b = &face[(i + 1) % face.len()];
                let (sa, sb) = (n.dot(a) - d, n.dot(b) - d);
                if sa <= EPS {
                    out.push(*a);
                }
                if (sa < -EPS && sb > EPS) || (sa > EPS && sb < -EPS) {
                    let p = a + (b - a) * (sa / (sa - sb));
                    out.push(p);
                    cut.push(p);
                } else if sa.abs() <= EPS {
                    cut.push(*a);
                }
            }
            if out.len() >= 3 {
                faces.push(out);
            }
        }
        if cut.len() >= 3 && !face_in_plane {
            let centre = cut.iter().sum::<Vector3<f64>>() / cut.len() as f64;
            let axis_u = (cut.iter().map(|p| p - centre).max_by(|a, b| a.norm().total_cmp(&b.norm())))
                .unwrap_or_else(Vector3::x)
                .normalize();
            let axis_v = n.cross(&axis_u);
            cut.sort_by(|a, b| {
                let angle = |p: &Vector3<f64>| (p - centre).dot(&axis_v).atan2((p - centre).dot(&axis_u));
                angle(a).total_cmp(&angle(b))
            });
            cut.dedup_by(|a, b| (*a - *b).norm() < 1e-12);
            if cut.len() >= 3 {
                faces.push(cut);
            }
        }
        ConvexPolyhedron { faces }
    }
}

/// Exact directed frustum overlap: vol(F_x ∩ F_y) / vol(F_x).
pub fn frustum_overlap(x: &Frustum, y: &Frustum) -> f64 {
    let whole = x.volume();
    if whole <= 0.0 {
        return 0.0;
    }
    let shared = y.half_spaces().iter().fold(x.polyhedron(), |poly, (n, d)| poly.clip(n, *d));
    (shared.volume() / whole).clamp(0.0, 1.0)
}

/// The same ratio estimated from `samples` points drawn uniformly in F_x (seeded).
pub fn frustum_overlap_monte_carlo(x: &Frustum, y: &Frustum, samples: usize, seed: u64) -> f64 {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (near3, far3) = (x.near.powi(3), x.far.powi(3));
    let cam = &x.camera;
    let inside = (0..samples)
        .filter(|_| {
            // Uniform in volume: the cross-section grows with z², so z³ is uniform.
            let z = (near3 + rng.random::<f64>() * (far3 - near3)).cbrt();
            let px = rng.random::<f64>() * cam.width as f64;
            let py = rng.random::<f64>() * cam.height as f64;
            let world = cam.world_from_camera.transform(&(cam.intrinsics.ray(px, py) * z));
            y.contains(&world)
        })
        .count();
    inside as f64 / samples.max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Intrinsics, Pose};

    fn frustum(yaw_deg: f64, t: [f64; 3], near: f64) -> Frustum {
        let rotation =
            nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), yaw_deg.to_radians()).into_inner();
        let camera = Camera {
            intrinsics: Intrinsics::new(300.0, 300.0, 320.0, 240.0).unwrap(),
            width: 640,
            height: 480,
            world_from_camera: Pose::new(rotation, Vector3::from(t)).unwrap(),
        };
        Frustum::new(camera, near, 4.0).unwrap()
    }

    #[test]
    fn pyramid_volume_is_analytic() {
        // Far face (640/300·4) × (480/300·4) at depth 4: V = area·h/3.
        let f = frustum(0.0, [0.0; 3], 0.0);
        let want = (640.0 / 300.0 * 4.0) * (480.0 / 300.0 * 4.0) * 4.0 / 3.0;
        assert!((f.volume() - want).abs() < 1e-9);
        let truncated = frustum(0.0, [0.0; 3], 1.0);
        let small = want / 64.0;
        assert!((truncated.volume() - (want - small)).abs() < 1e-9);
    }

    #[test]
    fn exact_overlap_matches_monte_carlo_and_limits() {
        let a = frustum(0.0, [0.0; 3], 0.1);
        assert!((frustum_overlap(&a, &a) - 1.0).abs() < 1e-9);
        let away = frustum(180.0, [0.0, 0.0, -0.5], 0.1);
        assert_eq!(frustum_overlap(&a, &away), 0.0);
        for (yaw, t) in [(20.0, [0.3, 0.0, 0.2]), (-45.0, [-0.5, 0.1, 1.0]), (5.0, [0.0, 0.0, 2.0])] {
            let b = frustum(yaw, t, 0.1);
            for (x, y) in [(&a, &b), (&b, &a)] {
                let exact = frustum_overlap(x, y);
                let mc = frustum_overlap_monte_carlo(x, y, 200_000, 1);
                assert!((exact - mc).abs() < 0.005, "yaw {yaw}: exact {exact} vs MC {mc}");
            }
        }
        // Doubling the focal length keeps a quarter of the cross-section: the narrow frustum
        // lies inside the wide one, not the other way round.
        let mut narrow = a;
        narrow.camera.intrinsics = Intrinsics::new(600.0, 600.0, 320.0, 240.0).unwrap();
        assert!((frustum_overlap(&narrow, &a) - 1.0).abs() < 1e-9);
        assert!((frustum_overlap(&a, &narrow) - 0.25).abs() < 1e-9);
    }
}
