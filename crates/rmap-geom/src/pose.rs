use crate::{Matrix3, Matrix4, Vector3};

/// A rigid transform from a sensor frame to the world frame: `world = R·p + t`.
pub type Pose = nalgebra::Isometry3<f64>;

/// The rigid pose of a homogeneous 4×4 matrix.
///
/// The rotation block is re-orthonormalised (matrices written as text with
/// few digits are not exactly orthonormal). Returns `None` when the matrix is
/// not a rigid transform: a bottom row other than `0 0 0 1`, a non-finite
/// entry, or a rotation block whose determinant is far from +1.
pub fn pose_from_matrix(m: &Matrix4) -> Option<Pose> {
    if m.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let bottom = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
    if bottom.iter().zip([0.0, 0.0, 0.0, 1.0]).any(|(a, b)| (a - b).abs() > 1e-6) {
        return None;
    }
    let r: Matrix3 = m.fixed_view::<3, 3>(0, 0).into_owned();
    if (r.determinant() - 1.0).abs() > 1e-2 {
        return None;
    }
    let rot = nalgebra::Rotation3::from_matrix(&r);
    let t = Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    Some(Pose::from_parts(t.into(), nalgebra::UnitQuaternion::from_rotation_matrix(&rot)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Point3;

    #[test]
    fn matrix_round_trip() {
        let p = Pose::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.1, -0.2, 0.3));
        let q = pose_from_matrix(&p.to_homogeneous()).unwrap();
        let x = Point3::new(0.5, -4.0, 2.0);
        assert!((p * x - q * x).norm() < 1e-12);
    }

    #[test]
    fn rejects_non_rigid() {
        let mut m = Matrix4::identity();
        m[(0, 0)] = -1.0; // a reflection
        assert!(pose_from_matrix(&m).is_none());
        let mut m = Matrix4::identity();
        m[(3, 0)] = 1.0;
        assert!(pose_from_matrix(&m).is_none());
    }
}
