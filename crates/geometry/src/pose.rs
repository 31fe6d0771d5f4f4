use nalgebra::{Matrix3, Matrix4, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{GeometryError, Result};

/// How far a rotation matrix read from disk may be from orthonormal before it is refused:
/// every singular value must lie in `[1 − tol, 1 + tol]` and the determinant must be
/// positive. Real data is not exactly rigid (7-Scenes redkitchen rotations have determinants
/// 0.9995–0.9999, singular values within 4e-4 of 1), so such matrices are projected onto
/// SO(3) with an SVD; 0.05 refuses only clear garbage (scaled, sheared or reflected frames).
pub const RIGIDITY_TOLERANCE: f64 = 0.05;

/// A rigid transform `p_to = R · p_from + t`. Used as `world_from_camera` throughout.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Rotation, exactly orthonormal with determinant +1.
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
}

impl Pose {
    pub fn identity() -> Self {
        Self { rotation: Matrix3::identity(), translation: Vector3::zeros() }
    }

    /// Builds a pose from a rotation that must already be orthonormal up to
    /// [`RIGIDITY_TOLERANCE`]; it is projected onto SO(3).
    pub fn new(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Result<Self> {
        if rotation.iter().chain(translation.iter()).any(|v| !v.is_finite()) {
            return Err(GeometryError::NonFinitePose);
        }
        Ok(Self { rotation: project_to_so3(&rotation)?, translation })
    }

    /// Reads a homogeneous 4×4 matrix (rows). The last row must be `0 0 0 1` (to 1e-6).
    pub fn from_matrix4(m: &Matrix4<f64>) -> Result<Self> {
        if m.iter().any(|v| !v.is_finite()) {
            return Err(GeometryError::NonFinitePose);
        }
        let last = m.row(3);
        if (last[0].abs() + last[1].abs() + last[2].abs() + (last[3] - 1.0).abs()) > 1e-6 {
            return Err(GeometryError::NotRigid(format!(
                "last row is [{} {} {} {}], expected [0 0 0 1]",
                last[0], last[1], last[2], last[3]
            )));
        }
        Self::new(m.fixed_view::<3, 3>(0, 0).into_owned(), m.fixed_view::<3, 1>(0, 3).into_owned())
    }

    /// From a unit quaternion (w, x, y, z) and translation; the quaternion is normalised and
    /// refused if its norm is far from 1 (more than [`RIGIDITY_TOLERANCE`]) or zero.
    pub fn from_quaternion(wxyz: [f64; 4], translation: [f64; 3]) -> Result<Self> {
        if wxyz.iter().chain(translation.iter()).any(|v| !v.is_finite()) {
            return Err(GeometryError::NonFinitePose);
        }
        let norm = wxyz.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > RIGIDITY_TOLERANCE {
            return Err(GeometryError::NotRigid(format!("quaternion norm is {norm}, expected 1")));
        }
        let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            wxyz[0], wxyz[1], wxyz[2], wxyz[3],
        ));
        Ok(Self { rotation: *q.to_rotation_matrix().matrix(), translation: Vector3::from(translation) })
    }

    pub fn inverse(&self) -> Self {
        let rt = self.rotation.transpose();
        Self { rotation: rt, translation: -(rt * self.translation) }
    }

    /// `self ∘ other`: applies `other` first.
    pub fn compose(&self, other: &Pose) -> Self {
        Self {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    pub fn transform(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    pub fn to_matrix4(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// The camera centre in the target frame (for `world_from_camera`: in the world).
    pub fn centre(&self) -> Vector3<f64> {
        self.translation
    }

    /// Angle of the relative rotation in degrees, robust near 0° and 180°.
    pub fn rotation_angle_deg(&self, other: &Pose) -> f64 {
        let r = self.rotation.transpose() * other.rotation;
        let cos = ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
        let skew = Vector3::new(r[(2, 1)] - r[(1, 2)], r[(0, 2)] - r[(2, 0)], r[(1, 0)] - r[(0, 1)]);
        let sin = skew.norm() / 2.0;
        sin.atan2(cos).to_degrees()
    }
}

/// Nearest rotation in the Frobenius sense (U·Vᵀ of the SVD), after checking that the
/// input is within [`RIGIDITY_TOLERANCE`] of a rotation.
fn project_to_so3(r: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    let svd = r.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(GeometryError::NotRigid("SVD of the rotation failed".into()));
    };
    if let Some(s) = svd.singular_values.iter().find(|s| (**s - 1.0).abs() > RIGIDITY_TOLERANCE) {
        return Err(GeometryError::NotRigid(format!(
            "rotation has singular value {s:.4}, expected 1 ± {RIGIDITY_TOLERANCE}"
        )));
    }
    let det = r.determinant();
    if det <= 0.0 {
        return Err(GeometryError::NotRigid(format!("rotation has determinant {det:.4} (a reflection)")));
    }
    Ok(u * v_t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slightly_non_orthonormal_rotation_is_projected() {
        // A redkitchen-like rotation, scaled by 0.9998 along one axis.
        let r = nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 1.1).into_inner();
        let damaged = r * Matrix3::from_diagonal(&Vector3::new(1.0, 0.9998, 1.0));
        let pose = Pose::new(damaged, Vector3::new(1.0, 2.0, 3.0)).unwrap();
        assert!((pose.rotation.determinant() - 1.0).abs() < 1e-12);
        assert!((pose.rotation.transpose() * pose.rotation - Matrix3::identity()).norm() < 1e-12);
        assert!(pose.rotation_angle_deg(&Pose { rotation: r, translation: pose.translation }) < 0.01);
        assert_eq!(pose.rotation_angle_deg(&pose), 0.0);
    }

    #[test]
    fn garbage_rotations_are_refused() {
        let scaled = Matrix3::identity() * 1.2;
        assert!(matches!(Pose::new(scaled, Vector3::zeros()), Err(GeometryError::NotRigid(_))));
        let reflection = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        assert!(matches!(Pose::new(reflection, Vector3::zeros()), Err(GeometryError::NotRigid(_))));
        let nan = Matrix3::from_element(f64::NAN);
        assert!(matches!(Pose::new(nan, Vector3::zeros()), Err(GeometryError::NonFinitePose)));
        let mut m = Matrix4::identity();
        m[(3, 0)] = 0.5;
        assert!(Pose::from_matrix4(&m).is_err());
    }

    #[test]
    fn inverse_composes_to_identity_and_angles_match() {
        let r = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), 30f64.to_radians()).into_inner();
        let pose = Pose::new(r, Vector3::new(0.5, -1.0, 2.0)).unwrap();
        let id = pose.compose(&pose.inverse());
        assert!((id.rotation - Matrix3::identity()).norm() < 1e-12);
        assert!(id.translation.norm() < 1e-12);
        assert!((Pose::identity().rotation_angle_deg(&pose) - 30.0).abs() < 1e-9);
        let q = nalgebra::UnitQuaternion::from_matrix(&r);
        let from_q = Pose::from_quaternion([q.w, q.i, q.j, q.k], [0.5, -1.0, 2.0]).unwrap();
        assert!((from_q.rotation - r).norm() < 1e-12);
    }
}
