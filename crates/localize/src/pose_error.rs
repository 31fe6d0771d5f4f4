use geometry::Pose;

/// Errors of an estimated pose against the truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseErrors {
    /// Distance between the camera centres (metres, or the data set's units).
    pub translation: f64,
    /// Angle of the relative rotation (degrees).
    pub rotation_deg: f64,
}

impl PoseErrors {
    /// Whether both errors are under the thresholds (e.g. 0.05 m and 5°).
    pub fn within(&self, metres: f64, degrees: f64) -> bool {
        self.translation < metres && self.rotation_deg < degrees
    }
}

/// Translation and rotation error of `estimate` against `truth` (both `world_from_camera`).
/// Rotations are exactly orthonormal ([`Pose`] projects them onto SO(3) on construction), so
/// a pose compared with itself gives 0 and 0.
pub fn pose_errors(estimate: &Pose, truth: &Pose) -> PoseErrors {
    PoseErrors {
        translation: (estimate.centre() - truth.centre()).norm(),
        rotation_deg: estimate.rotation_angle_deg(truth),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Rotation3, Vector3};

    #[test]
    fn pose_against_itself_is_zero() {
        // Slightly non-orthonormal, as 7-Scenes rotations are; projected on construction.
        let r = Rotation3::from_euler_angles(0.4, -1.2, 2.0).into_inner()
            * Matrix3::from_diagonal(&Vector3::new(1.0, 0.9996, 1.0));
        let p = Pose::new(r, Vector3::new(0.3, -0.1, 1.7)).unwrap();
        let e = pose_errors(&p, &p);
        assert_eq!(e.translation, 0.0);
        assert!(e.rotation_deg.abs() < 1e-9, "{}", e.rotation_deg);
    }

    #[test]
    fn known_offsets_are_measured() {
        let a = Pose::identity();
        let r = Rotation3::from_axis_angle(&Vector3::y_axis(), 3f64.to_radians()).into_inner();
        let b = Pose::new(r, Vector3::new(0.03, 0.04, 0.0)).unwrap();
        let e = pose_errors(&b, &a);
        assert!((e.translation - 0.05).abs() < 1e-12);
        assert!((e.rotation_deg - 3.0).abs() < 1e-9);
        assert!(!e.within(0.05, 5.0) && e.within(0.051, 5.0));
    }
}
