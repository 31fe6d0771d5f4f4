//! The analytic scene geometry: a box-shaped room seen from inside, upright boxes turned
//! about the vertical, and upright cylinders. Every primitive has an exact ray intersection,
//! a signed distance and surface coordinates in metres for its texture.

use nalgebra::{Vector2, Vector3};

use super::texture::Texture;

/// Hits closer than this along the ray are ignored (self-intersection guard).
const T_MIN: f64 = 1e-9;

/// Shift of surface coordinates between the faces of one object, so faces sharing a texture
/// do not show the same pattern.
const FACE_SHIFT_M: f64 = 17.3;

/// Where a ray meets a surface, before shading: the ray parameter, the unit normal facing
/// the ray's origin side, and the texture coordinates.
#[derive(Debug, Clone, Copy)]
pub(super) struct SurfaceHit {
    pub t: f64,
    pub normal: Vector3<f64>,
    pub uv: [f64; 2],
}

/// The room: the inside of an axis-aligned box (world z up), one texture per face in the
/// order x-min, x-max, y-min, y-max, floor (z-min), ceiling (z-max).
#[derive(Debug, Clone, PartialEq)]
pub struct Room {
    min: Vector3<f64>,
    max: Vector3<f64>,
    textures: [Texture; 6],
}

impl Room {
    /// The room spanning `min`..`max`, faces textured in the order above.
    pub fn new(min: Vector3<f64>, max: Vector3<f64>, textures: [Texture; 6]) -> Self {
        Self { min, max, textures }
    }

    /// The corner at the floor's minimum x and y.
    pub fn min(&self) -> Vector3<f64> {
        self.min
    }

    /// The corner at the ceiling's maximum x and y.
    pub fn max(&self) -> Vector3<f64> {
        self.max
    }

    /// Extent along x, y and z (height), in metres.
    pub fn size(&self) -> Vector3<f64> {
        self.max - self.min
    }

    /// Distance to the nearest wall, floor or ceiling; negative outside.
    pub fn clearance(&self, p: &Vector3<f64>) -> f64 {
        (p - self.min).min().min((self.max - p).min())
    }

    pub(super) fn texture(&self, face: usize) -> &Texture {
        &self.textures[face]
    }

    /// Where a ray from inside leaves the room, and through which face; `None` from outside.
    pub(super) fn exit(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(SurfaceHit, usize)> {
        if self.clearance(o) < 0.0 {
            return None;
        }
        let mut best: Option<(f64, usize)> = None;
        for k in 0..3 {
            let (t, face) = match d[k] {
                x if x > 0.0 => ((self.max[k] - o[k]) / x, 2 * k + 1),
                x if x < 0.0 => ((self.min[k] - o[k]) / x, 2 * k),
                _ => continue,
            };
            if t > T_MIN && best.is_none_or(|(bt, _)| t < bt) {
                best = Some((t, face));
            }
        }
        let (t, face) = best?;
        let axis = face / 2;
        let mut normal = Vector3::zeros();
        normal[axis] = if face % 2 == 0 { 1.0 } else { -1.0 };
        let p = o + d * t;
        let (a, b) = other_axes(axis);
        Some((SurfaceHit { t, normal, uv: [p[a], p[b]] }, face))
    }
}

/// The two axes other than `axis`, in increasing order.
fn other_axes(axis: usize) -> (usize, usize) {
    match axis {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    }
}

/// A solid primitive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// An upright box: centre, half extents along its own axes, turned by `yaw` radians
    /// (anticlockwise seen from above) about the world z axis.
    Cuboid { centre: Vector3<f64>, half: Vector3<f64>, yaw: f64 },
    /// An upright cylinder whose axis passes through (x, y) = `axis`, from `z_min` to `z_max`.
    Cylinder { axis: Vector2<f64>, radius: f64, z_min: f64, z_max: f64 },
}

/// A textured solid with its bounding box (the per-object acceleration of ray casting).
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    shape: Shape,
    texture: Texture,
    lo: Vector3<f64>,
    hi: Vector3<f64>,
    /// cos, sin of a cuboid's yaw.
    turn: (f64, f64),
}

impl Object {
    /// A solid of `shape` covered with `texture`.
    pub fn new(shape: Shape, texture: Texture) -> Self {
        let (turn, lo, hi) = match shape {
            Shape::Cuboid { centre, half, yaw } => {
                let (s, c) = yaw.sin_cos();
                let ext = Vector3::new(
                    c.abs() * half.x + s.abs() * half.y,
                    s.abs() * half.x + c.abs() * half.y,
                    half.z,
                );
                ((c, s), centre - ext, centre + ext)
            }
            Shape::Cylinder { axis, radius, z_min, z_max } => (
                (1.0, 0.0),
                Vector3::new(axis.x - radius, axis.y - radius, z_min),
                Vector3::new(axis.x + radius, axis.y + radius, z_max),
            ),
        };
        Self { shape, texture, lo, hi, turn }
    }

    /// The solid's geometry.
    pub fn shape(&self) -> &Shape {
        &self.shape
    }

    /// The texture covering every face.
    pub fn texture(&self) -> &Texture {
        &self.texture
    }

    /// Axis-aligned bounds (min, max) in world coordinates.
    pub fn bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.lo, self.hi)
    }

    /// Signed distance from `p` to the surface: positive outside, negative inside.
    pub fn signed_distance(&self, p: &Vector3<f64>) -> f64 {
        let outside_inside = |q: &[f64]| {
            let outside = q.iter().map(|v| v.max(0.0).powi(2)).sum::<f64>().sqrt();
            let inside = q.iter().copied().fold(f64::NEG_INFINITY, f64::max).min(0.0);
            outside + inside
        };
        match self.shape {
            Shape::Cuboid { centre, half, .. } => {
                let local = self.to_local(&(p - centre));
                outside_inside(&[local.x.abs() - half.x, local.y.abs() - half.y, local.z.abs() - half.z])
            }
            Shape::Cylinder { axis, radius, z_min, z_max } => {
                let radial = (p.xy() - axis).norm() - radius;
                outside_inside(&[radial, (z_min - p.z).max(p.z - z_max)])
            }
        }
    }

    /// Whether the ray `o + t·d` (with `inv` = 1/d per axis) meets the bounding box for
    /// some t in [0, `t_max`]. Plain comparisons rather than `f64::min` (which handles NaN)
    /// make this several times faster; NaN arises only for a ray parallel to a face and
    /// starting exactly in its plane, which then counts as a miss.
    #[inline]
    pub(super) fn bounds_hit_before(&self, o: &Vector3<f64>, inv: &Vector3<f64>, t_max: f64) -> bool {
        let (mut t0, mut t1) = (0.0f64, t_max);
        for (lo, hi, o, inv) in [
            (self.lo.x, self.hi.x, o.x, inv.x),
            (self.lo.y, self.hi.y, o.y, inv.y),
            (self.lo.z, self.hi.z, o.z, inv.z),
        ] {
            let (a, b) = ((lo - o) * inv, (hi - o) * inv);
            let (near, far) = if a < b { (a, b) } else { (b, a) };
            t0 = if near > t0 { near } else { t0 };
            t1 = if far < t1 { far } else { t1 };
        }
        t0 <= t1
    }

    /// The first hit of the ray `o + t·d` with the surface from outside (a ray starting
    /// inside the solid sees nothing of it).
    pub(super) fn intersect(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<SurfaceHit> {
        match self.shape {
            Shape::Cuboid { centre, half, .. } => self.intersect_cuboid(&centre, &half, o, d),
            Shape::Cylinder { axis, radius, z_min, z_max } => {
                intersect_cylinder(&axis, radius, z_min, z_max, o, d)
            }
        }
    }

    fn to_local(&self, v: &Vector3<f64>) -> Vector3<f64> {
        let (c, s) = self.turn;
        Vector3::new(c * v.x + s * v.y, -s * v.x + c * v.y, v.z)
    }

    fn to_world(&self, v: &Vector3<f64>) -> Vector3<f64> {
        let (c, s) = self.turn;
        Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
    }

    fn intersect_cuboid(
        &self,
        centre: &Vector3<f64>,
        half: &Vector3<f64>,
        o: &Vector3<f64>,
        d: &Vector3<f64>,
    ) -> Option<SurfaceHit> {
        let (lo, ld) = (self.to_local(&(o - centre)), self.to_local(d));
        let (mut t_near, mut t_far, mut axis) = (f64::NEG_INFINITY, f64::INFINITY, 0);
        for k in 0..3 {
            if ld[k] == 0.0 {
                if lo[k].abs() > half[k] {
                    return None;
                }
                continue;
            }
            let (a, b) = ((-half[k] - lo[k]) / ld[k], (half[k] - lo[k]) / ld[k]);
            let (a, b) = if a < b { (a, b) } else { (b, a) };
            if a > t_near {
                t_near = a;
                axis = k;
            }
            t_far = t_far.min(b);
        }
        if t_near > t_far || t_near <= T_MIN {
            return None;
        }
        let mut normal = Vector3::zeros();
        normal[axis] = -ld[axis].signum();
        let p = lo + ld * t_near + half;
        let (a, b) = other_axes(axis);
        let face = 2 * axis + usize::from(normal[axis] > 0.0);
        Some(SurfaceHit {
            t: t_near,
            normal: self.to_world(&normal),
            uv: [p[a] + FACE_SHIFT_M * face as f64, p[b]],
        })
    }
}

fn intersect_cylinder(
    axis: &Vector2<f64>,
    radius: f64,
    z_min: f64,
    z_max: f64,
    o: &Vector3<f64>,
    d: &Vector3<f64>,
) -> Option<SurfaceHit> {
    let (ox, oy) = (o.x - axis.x, o.y - axis.y);
    let mut best: Option<SurfaceHit> = None;
    let mut consider = |hit: SurfaceHit| {
        if hit.t > T_MIN && best.is_none_or(|b| hit.t < b.t) {
            best = Some(hit);
        }
    };
    let a = d.x * d.x + d.y * d.y;
    if a > 0.0 {
        // |(o + t·d)_xy − axis|² = r², half-b form.
        let b = ox * d.x + oy * d.y;
        let disc = b * b - a * (ox * ox + oy * oy - radius * radius);
        if disc >= 0.0 {
            let t = (-b - disc.sqrt()) / a;
            let z = o.z + t * d.z;
            if (z_min..=z_max).contains(&z) {
                let (nx, ny) = ((ox + t * d.x) / radius, (oy + t * d.y) / radius);
                consider(SurfaceHit {
                    t,
                    normal: Vector3::new(nx, ny, 0.0),
                    uv: [ny.atan2(nx) * radius, z - z_min],
                });
            }
        }
    }
    for (z, normal, shift) in [(z_max, 1.0, 1.0), (z_min, -1.0, 2.0)] {
        // A cap faces the ray only from its outer side.
        if (o.z - z) * normal <= 0.0 || d.z * normal >= 0.0 {
            continue;
        }
        let t = (z - o.z) / d.z;
        let (px, py) = (ox + t * d.x, oy + t * d.y);
        if px * px + py * py <= radius * radius {
            consider(SurfaceHit {
                t,
                normal: Vector3::new(0.0, 0.0, normal),
                uv: [px + FACE_SHIFT_M * shift, py],
            });
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cuboid_and_cylinder_hits_lie_on_their_surfaces() {
        let flat = Texture::flat([0.5; 3]);
        let cube = Object::new(
            Shape::Cuboid {
                centre: Vector3::new(2.0, 0.0, 1.0),
                half: Vector3::new(0.5, 0.3, 1.0),
                yaw: 0.4,
            },
            flat.clone(),
        );
        let cyl = Object::new(
            Shape::Cylinder { axis: Vector2::new(-2.0, 1.0), radius: 0.4, z_min: 0.0, z_max: 1.0 },
            flat,
        );
        let o = Vector3::new(0.0, 0.0, 0.5);
        for (obj, target) in [(&cube, Vector3::new(2.0, 0.1, 1.2)), (&cyl, Vector3::new(-2.0, 1.1, 0.7))] {
            let d = target - o;
            let hit = obj.intersect(&o, &d).expect("ray aimed at the object hits it");
            let p = o + d * hit.t;
            assert!(obj.signed_distance(&p).abs() < 1e-9, "{:?}", obj.shape());
            assert!(hit.normal.dot(&d) < 0.0 && (hit.normal.norm() - 1.0).abs() < 1e-12);
            assert!(obj.signed_distance(&target) < 0.0);
            assert!(obj.intersect(&target, &d).is_none(), "no hit from inside");
            assert!(obj.intersect(&o, &-d).is_none());
        }
        // From above, the cylinder's top cap.
        let top = cyl.intersect(&Vector3::new(-2.1, 1.0, 3.0), &Vector3::new(0.0, 0.0, -1.0)).unwrap();
        assert!((top.t - 2.0).abs() < 1e-12 && top.normal.z == 1.0);
    }
}
