//! Surface normals of a depth map that agree across frames.
//!
//! A plane fitted to a pixel's 3×3 neighbours spans a few millimetres of surface, so on a
//! real sensor (depth noise of a centimetre at 2 m) its normal is mostly noise: consecutive
//! Kinect frames of one wall get normals tens of degrees apart. [`NormalSupport::Radius`]
//! fits the plane to every valid pixel within a support radius R around the point instead —
//! the square window of ⌈f·R/z⌉ pixels around it, which covers a disc of radius R on a
//! surface facing the camera (Holzer et al., "Adaptive neighborhood selection for real-time
//! surface normal estimation from organized point cloud data using integral images", IROS
//! 2012). Sums over windows come from summed-area tables, so a normal costs the same for any
//! support.
//!
//! The window never crosses a depth discontinuity: it shrinks to stay within the distance to
//! the nearest pixel at a jump, but keeps at least `MIN_WINDOW_POINTS` (25) valid pixels (a
//! plane through fewer is mostly noise). What counts as a jump is made for stereo depth,
//! whose surfaces are riddled with invalid pixels and speckle (`realsense-tabletop`: a third
//! of each frame valid, most holes one pixel wide):
//! - invalid pixels are no edge: a jump is tested between consecutive valid pixels of a row
//!   or column, across holes of any width, and the fit skips them;
//! - speckle (a valid pixel agreeing with fewer than 2 of its 8 neighbours) is left out of
//!   the fits and of the jump test;
//! - consecutive pixels jump when their depths differ by more than [`DEPTH_JUMP`] of the
//!   nearer, or, across a hole, by more than a plane 75° from facing the camera changes
//!   over it.
//!
//! `docs/experiments/normals-on-stereo-depth.md` has the measurements behind each choice.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::depth::DepthMap;
use crate::radius::Radius;

/// Which neighbours a normal's plane is fitted to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NormalSupport {
    /// The pixel's 3×3 neighbourhood (what earlier versions did; noisy on real sensors).
    Pixels3x3,
    /// Every valid pixel within this radius of the point (metric, or relative to its
    /// depth), cut at depth discontinuities.
    Radius(Radius),
}

impl NormalSupport {
    /// Three NSO radii, of the same kind: a patch over which Kinect-class noise averages out
    /// (0.15 m for the metric default, 7.5% of the depth for the relative one), so that a
    /// relative radius keeps the whole computation free of units.
    pub fn for_radius(radius: Radius) -> Self {
        Self::Radius(match radius {
            Radius::Metric(r) => Radius::Metric(3.0 * r),
            Radius::Relative(share) => Radius::Relative(3.0 * share),
        })
    }
}

impl Default for NormalSupport {
    /// [`NormalSupport::for_radius`] of the default metric radius: 0.15 m.
    fn default() -> Self {
        Self::for_radius(Radius::Metric(Radius::METRIC_DEFAULT))
    }
}

impl std::fmt::Display for NormalSupport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Pixels3x3 => write!(f, "3x3"),
            Self::Radius(r) => write!(f, "{r}"),
        }
    }
}

impl std::str::FromStr for NormalSupport {
    type Err = String;

    /// `3x3`, a metric radius (`0.15`) or a relative one (`7.5%`).
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "3x3" | "3×3" => Ok(Self::Pixels3x3),
            r => r.parse().map(Self::Radius),
        }
    }
}

/// Neighbouring pixels whose depths differ by more than this share of the depth are on
/// different surfaces (a plane would need to be within 3° of grazing to jump so far).
pub const DEPTH_JUMP: f32 = 0.03;
/// Fewest valid pixels a window shrunk at a jump keeps (it grows back across the jump until
/// it holds them, or reaches its full size).
const MIN_WINDOW_POINTS: f64 = 25.0;
/// tan 75°: across a hole, the depth change of a plane this far from facing the camera is
/// no jump.
const STEEPEST_PLANE: f32 = 3.73;
/// Fewest points a plane is fitted to.
const MIN_POINTS: f64 = 5.0;

/// Camera-space unit normals, oriented towards the camera, of the valid pixels `pixels`
/// (row-major indices) of `depth`; NaN where no plane is defined.
pub(crate) fn camera_normals(
    depth: &DepthMap,
    camera: &Camera,
    support: NormalSupport,
    pixels: &[u32],
) -> Vec<Vector3<f64>> {
    use rayon::prelude::*;
    let nan = Vector3::repeat(f64::NAN);
    let width = depth.width() as usize;
    match support {
        NormalSupport::Pixels3x3 => pixels
            .par_iter()
            .with_min_len(1024)
            .map(|&i| {
                plane_normal_3x3(depth, camera, (i as usize % width) as u32, (i as usize / width) as u32)
                    .unwrap_or(nan)
            })
            .collect(),
        NormalSupport::Radius(radius) => {
            let surface = surface_pixels(depth);
            let tables = Tables::new(depth, camera, &surface);
            let reach = edge_distance(depth, &surface, camera);
            let focal = camera.intrinsics.fx.max(camera.intrinsics.fy);
            pixels
                .par_iter()
                .with_min_len(1024)
                .map(|&i| {
                    let (u, v) = ((i as usize % width) as i32, (i as usize / width) as i32);
                    let z = depth.values()[i as usize];
                    let wanted = ((focal * radius.at_depth(z) as f64 / z as f64).ceil() as i32).max(1);
                    let mut half = wanted.min(reach[i as usize] as i32).max(1);
                    while half < wanted && tables.count(u, v, half) < MIN_WINDOW_POINTS {
                        half += 1;
                    }
                    tables
                        .normal(u, v, half, camera.back_project_pixel(u as u32, v as u32, z as f64))
                        .unwrap_or(nan)
                })
                .collect()
        }
    }
}

/// Valid pixels that agree (within [`DEPTH_JUMP`]) with at least 2 of their 8 neighbours;
/// the rest is speckle.
fn surface_pixels(depth: &DepthMap) -> Vec<bool> {
    let (w, h) = (depth.width() as i64, depth.height() as i64);
    (0..w * h)
        .map(|i| {
            let (u, v) = (i % w, i / w);
            let Some(here) = depth.get(u as u32, v as u32) else { return false };
            let agreeing = (-1..=1)
                .flat_map(|dv| (-1..=1).map(move |du| (u + du, v + dv)))
                .filter(|&(x, y)| (x, y) != (u, v) && x >= 0 && y >= 0 && x < w && y < h)
                .filter_map(|(x, y)| depth.get(x as u32, y as u32))
                .filter(|&there| (there - here).abs() <= DEPTH_JUMP * here.min(there))
                .count();
            agreeing >= 2
        })
        .collect()
}

/// Summed-area tables of the surface pixels' camera-space points, centred on their mean (so
/// the covariance's subtraction loses no precision): count, Σp, and the six Σ pᵢpⱼ.
struct Tables {
    width: usize,
    height: usize,
    /// (width + 1) × (height + 1) entries of 10 sums each.
    sums: Vec<[f64; 10]>,
}

impl Tables {
    fn new(depth: &DepthMap, camera: &Camera, surface: &[bool]) -> Self {
        let (w, h) = (depth.width() as usize, depth.height() as usize);
        let point = |u: usize, v: usize| {
            let z = depth.values()[v * w + u];
            surface[v * w + u].then(|| camera.back_project_pixel(u as u32, v as u32, z as f64))
        };
        let (mut mean, mut n) = (Vector3::zeros(), 0.0);
        for v in 0..h {
            for u in 0..w {
                if let Some(p) = point(u, v) {
                    mean += p;
                    n += 1.0;
                }
            }
        }
        let mean = if n > 0.0 { mean / n } else { mean };
        let stride = w + 1;
        let mut sums = vec![[0.0f64; 10]; stride * (h + 1)];
        for v in 0..h {
            let mut row = [0.0f64; 10];
            for u in 0..w {
                if let Some(p) = point(u, v) {
                    let q = p - mean;
                    let add = [
                        1.0,
                        q.x,
                        q.y,
                        q.z,
                        q.x * q.x,
                        q.x * q.y,
                        q.x * q.z,
                        q.y * q.y,
                        q.y * q.z,
                        q.z * q.z,
                    ];
                    row.iter_mut().zip(add).for_each(|(r, a)| *r += a);
                }
                let above = sums[v * stride + u + 1];
                sums[(v + 1) * stride + u + 1] = std::array::from_fn(|k| row[k] + above[k]);
            }
        }
        Self { width: w, height: h, sums }
    }

    /// The square of half-width `half` around (u, v), clipped to the image: [u0, u1) × [v0, v1).
    fn square(&self, u: i32, v: i32, half: i32) -> (usize, usize, usize, usize) {
        let clamp = |x: i32, hi: usize| x.clamp(0, hi as i32) as usize;
        (
            clamp(u - half, self.width),
            clamp(v - half, self.height),
            clamp(u + half + 1, self.width),
            clamp(v + half + 1, self.height),
        )
    }

    /// How many points the square of half-width `half` around (u, v) holds.
    fn count(&self, u: i32, v: i32, half: i32) -> f64 {
        let (u0, v0, u1, v1) = self.square(u, v, half);
        self.window(u0, v0, u1, v1)[0]
    }

    /// The sums over pixels [u0, u1) × [v0, v1).
    #[inline]
    fn window(&self, u0: usize, v0: usize, u1: usize, v1: usize) -> [f64; 10] {
        let s = self.width + 1;
        let (a, b, c, d) = (
            &self.sums[v1 * s + u1],
            &self.sums[v0 * s + u1],
            &self.sums[v1 * s + u0],
            &self.sums[v0 * s + u0],
        );
        std::array::from_fn(|k| a[k] - b[k] - c[k] + d[k])
    }

    /// The normal of the plane fitted to the valid pixels of the square of half-width `half`
    /// around (u, v), oriented towards the camera (`centre` is the pixel's point).
    fn normal(&self, u: i32, v: i32, half: i32, centre: Vector3<f64>) -> Option<Vector3<f64>> {
        let (u0, v0, u1, v1) = self.square(u, v, half);
        let s = self.window(u0, v0, u1, v1);
        let n = s[0];
        if n < MIN_POINTS {
            return None;
        }
        let m = Vector3::new(s[1], s[2], s[3]) / n;
        let cov = Matrix3::new(
            s[4] / n - m.x * m.x,
            s[5] / n - m.x * m.y,
            s[6] / n - m.x * m.z,
            s[5] / n - m.x * m.y,
            s[7] / n - m.y * m.y,
            s[8] / n - m.y * m.z,
            s[6] / n - m.x * m.z,
            s[8] / n - m.y * m.z,
            s[9] / n - m.z * m.z,
        );
        smallest_eigenvector(&cov).map(|normal| if normal.dot(&centre) > 0.0 { -normal } else { normal })
    }
}

/// Per pixel, how far (in pixels, Chebyshev) the nearest surface pixel at a depth jump is: a
/// window of that half-width stays on the pixel's own side.
fn edge_distance(depth: &DepthMap, surface: &[bool], camera: &Camera) -> Vec<u16> {
    let (w, h) = (depth.width() as usize, depth.height() as usize);
    let z = depth.values();
    let steepest = STEEPEST_PLANE / camera.intrinsics.fx.min(camera.intrinsics.fy) as f32;
    let far = u16::MAX / 2;
    let mut d = vec![far; w * h];
    // 0 on both sides of a jump between consecutive surface pixels of a row or column (`gap`
    // apart); the rest from two chamfer passes.
    let mut mark_jumps = |line: &mut dyn Iterator<Item = usize>| {
        let mut last: Option<(usize, usize)> = None;
        for (k, i) in line.enumerate() {
            if !surface[i] {
                continue;
            }
            if let Some((j, at)) = last {
                let (near, gap) = (z[i].min(z[j]), (k - at) as f32);
                if (z[i] - z[j]).abs() > near * DEPTH_JUMP.max(gap * steepest) {
                    d[i] = 0;
                    d[j] = 0;
                }
            }
            last = Some((i, k));
        }
    };
    for v in 0..h {
        mark_jumps(&mut (0..w).map(|u| v * w + u));
    }
    for u in 0..w {
        mark_jumps(&mut (0..h).map(|v| v * w + u));
    }
    for v in 0..h {
        for u in 0..w {
            let mut best = d[v * w + u];
            for (du, dv) in [(-1i64, -1i64), (0, -1), (1, -1), (-1, 0)] {
                let (x, y) = (u as i64 + du, v as i64 + dv);
                if x >= 0 && y >= 0 && (x as usize) < w {
                    best = best.min(d[y as usize * w + x as usize].saturating_add(1));
                }
            }
            d[v * w + u] = best;
        }
    }
    for v in (0..h).rev() {
        for u in (0..w).rev() {
            let mut best = d[v * w + u];
            for (du, dv) in [(1i64, 1i64), (0, 1), (-1, 1), (1, 0)] {
                let (x, y) = (u as i64 + du, v as i64 + dv);
                if x >= 0 && (x as usize) < w && (y as usize) < h {
                    best = best.min(d[y as usize * w + x as usize].saturating_add(1));
                }
            }
            d[v * w + u] = best;
        }
    }
    // A window of half-width k reaches k pixels away: it stops short of the nearest edge.
    d
}

/// The unit eigenvector of the smallest eigenvalue of a symmetric positive semi-definite
/// matrix; `None` when the plane is undefined (the two smallest spreads both ~0).
///
/// In closed form, as every target pixel needs one (an iterative solver took a quarter of
/// a ground-truth run): the eigenvalues from the trigonometric solution of the
/// characteristic cubic, then the eigenvector as the largest cross product of two rows of
/// A − λ₁I, which has rank 2 wherever the plane is defined (λ₂ well above λ₁).
fn smallest_eigenvector(cov: &Matrix3<f64>) -> Option<Vector3<f64>> {
    if !cov.iter().all(|c| c.is_finite()) {
        return None;
    }
    // λ₂ ≤ 1e-12·λ₃, from the sum of the principal 2×2 minors (λ₁λ₂ + λ₁λ₃ + λ₂λ₃, between
    // λ₂λ₃ and 3λ₂λ₃) and the trace (between λ₃ and 3λ₃): the roots themselves are only
    // accurate to √ε where two of them meet, which is this case.
    let c = |i: usize, j: usize| cov[(i, i)] * cov[(j, j)] - cov[(i, j)] * cov[(i, j)];
    if c(0, 1) + c(0, 2) + c(1, 2) <= 1e-12 * cov.trace().powi(2).max(1e-300) {
        return None;
    }
    // λ₁ is accurate where the plane is defined: its root moves quadratically with the
    // angle of the cubic's solution there.
    let [smallest, _, _] = symmetric_eigenvalues(cov);
    let m = cov - Matrix3::from_diagonal_element(smallest);
    let (r0, r1, r2) = (m.row(0).transpose(), m.row(1).transpose(), m.row(2).transpose());
    let normal = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)]
        .into_iter()
        .max_by(|a, b| a.norm_squared().total_cmp(&b.norm_squared()))?
        .normalize();
    normal.iter().all(|c| c.is_finite()).then_some(normal)
}

/// The eigenvalues of a symmetric 3×3 matrix, ascending (Smith 1961: with A = qI + pB,
/// the roots of det(B − βI) = 0 are 2cos(φ + 2πk/3), 3φ = acos(det(B)/2)).
fn symmetric_eigenvalues(a: &Matrix3<f64>) -> [f64; 3] {
    let q = a.trace() / 3.0;
    let off = a[(0, 1)].powi(2) + a[(0, 2)].powi(2) + a[(1, 2)].powi(2);
    let diagonal = (a[(0, 0)] - q).powi(2) + (a[(1, 1)] - q).powi(2) + (a[(2, 2)] - q).powi(2);
    let p = ((diagonal + 2.0 * off) / 6.0).sqrt();
    if p == 0.0 {
        return [q; 3];
    }
    let b = (a - Matrix3::from_diagonal_element(q)) / p;
    let phi = (b.determinant() / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    let largest = q + 2.0 * p * phi.cos();
    let smallest = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    [smallest, 3.0 * q - largest - smallest, largest]
}

/// Camera-space unit normal of the plane fitted to the valid back-projected points of the
/// 3×3 neighbourhood of (u, v), oriented towards the camera. `None` with fewer than 3 valid
/// points or when they are (nearly) collinear, so that no plane is defined.
fn plane_normal_3x3(depth: &DepthMap, camera: &Camera, u: u32, v: u32) -> Option<Vector3<f64>> {
    let mut pts = [Vector3::zeros(); 9];
    let mut n = 0;
    for dv in -1i64..=1 {
        for du in -1i64..=1 {
            let (uu, vv) = (u as i64 + du, v as i64 + dv);
            if uu < 0 || vv < 0 || uu >= camera.width as i64 || vv >= camera.height as i64 {
                continue;
            }
            if let Some(d) = depth.get(uu as u32, vv as u32) {
                pts[n] = camera.back_project_pixel(uu as u32, vv as u32, d as f64);
                n += 1;
            }
        }
    }
    if n < 3 {
        return None;
    }
    let pts = &pts[..n];
    let mean = pts.iter().sum::<Vector3<f64>>() / n as f64;
    let cov = pts.iter().fold(Matrix3::zeros(), |acc, p| {
        let q = p - mean;
        acc + q * q.transpose()
    });
    let normal = smallest_eigenvector(&cov)?;
    let centre = camera.back_project_pixel(u, v, depth.get(u, v)? as f64);
    Some(if normal.dot(&centre) > 0.0 { -normal } else { normal })
}

#[cfg(test)]
mod tests {
    use nalgebra::{Matrix3, SymmetricEigen, Vector3};
    use rand::{Rng, SeedableRng};

    use super::smallest_eigenvector;

    /// The covariance of `n` points spread `spread` along two random directions of a plane
    /// and `noise` along its normal, with the normal.
    fn patch(rng: &mut impl Rng, spread: [f64; 2], noise: f64) -> (Matrix3<f64>, Vector3<f64>) {
        let random = |rng: &mut dyn rand::RngCore| {
            Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
        };
        let normal = random(rng).normalize();
        let e0 = normal.cross(&random(rng)).normalize();
        let e1 = normal.cross(&e0);
        let mut cov = Matrix3::zeros();
        for _ in 0..50 {
            let p = e0 * rng.random_range(-spread[0]..spread[0])
                + e1 * rng.random_range(-spread[1]..spread[1])
                + normal * rng.random_range(-noise..noise);
            cov += p * p.transpose();
        }
        (cov / 50.0, normal)
    }

    #[test]
    fn closed_form_matches_the_iterative_solver() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut compared = 0;
        for case in 0..20_000 {
            let spread: [f64; 2] = [rng.random_range(1e-3..1.0), rng.random_range(1e-3..1.0)];
            let noise = spread[0].min(spread[1]) * [1e-9, 1e-4, 1e-2, 0.3][case % 4];
            let (cov, _) = patch(&mut rng, spread, noise);
            let eig = SymmetricEigen::new(cov);
            let mut order = [0, 1, 2];
            order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
            let gap = (eig.eigenvalues[order[1]] - eig.eigenvalues[order[0]]) / eig.eigenvalues[order[2]];
            if gap < 1e-6 {
                // Neither solver's smallest eigenvector is defined to 1e-9 there.
                continue;
            }
            let reference = eig.eigenvectors.column(order[0]).normalize();
            let ours = smallest_eigenvector(&cov).expect("a plane");
            let cos = ours.dot(&reference).abs();
            assert!(cos > 1.0 - 1e-9, "case {case}: {ours:?} against {reference:?} (cos {cos})");
            compared += 1;
        }
        assert!(compared > 19_000, "only {compared} cases had a defined normal");
    }

    #[test]
    fn the_normal_of_a_noisy_patch_is_its_plane_normal() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(8);
        for _ in 0..1_000 {
            let (cov, normal) = patch(&mut rng, [0.05, 0.03], 1e-4);
            let ours = smallest_eigenvector(&cov).expect("a plane");
            assert!(ours.dot(&normal).abs() > 0.9999, "{ours:?} against {normal:?}");
            assert!((ours.norm() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn lines_points_and_non_finite_matrices_have_no_plane() {
        let direction = Vector3::new(0.3, -0.5, 0.8);
        assert_eq!(smallest_eigenvector(&(direction * direction.transpose())), None);
        assert_eq!(smallest_eigenvector(&Matrix3::zeros()), None);
        let mut nan = Matrix3::identity();
        nan[(1, 2)] = f64::NAN;
        assert_eq!(smallest_eigenvector(&nan), None);
    }
}
