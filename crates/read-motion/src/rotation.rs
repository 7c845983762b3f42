//! The 6D rotation representation of Zhou et al. (2019), pytorch3d convention.
//!
//! A rotation matrix `R` is stored as its first two **rows**, flattened:
//! `[R00, R01, R02, R10, R11, R12]`. Going back orthonormalises them with Gram-Schmidt
//! (`b1 = a1/|a1|`, `b2 = normalize(a2 - (b1.a2) b1)`, `b3 = b1 x b2`). This is what the
//! READ authors' code uses, so weights and data interoperate.

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::MotionError;

/// Smallest norm of a 6D row (or of the second row's orthogonal part) that still defines a
/// rotation. Below it Gram-Schmidt would amplify rounding into an arbitrary frame.
pub const MIN_ROW_NORM: f64 = 1e-6;

/// The 6D representation of `rotation`: its first two rows.
pub fn rot6d_from_matrix(rotation: &Rotation3<f64>) -> [f64; 6] {
    let m = rotation.matrix();
    [m[(0, 0)], m[(0, 1)], m[(0, 2)], m[(1, 0)], m[(1, 1)], m[(1, 2)]]
}

/// The rotation a 6D vector stands for (Gram-Schmidt on its two rows).
///
/// # Errors
/// [`MotionError::DegenerateRotation`] when a value is not finite, the first row is (near)
/// zero, or the second row is (near) parallel to the first. Never returns NaN.
pub fn matrix_from_rot6d(r6: &[f64; 6]) -> Result<Rotation3<f64>, MotionError> {
    let a1 = Vector3::new(r6[0], r6[1], r6[2]);
    let a2 = Vector3::new(r6[3], r6[4], r6[5]);
    let first_norm = a1.norm();
    let degenerate = |second_norm| MotionError::DegenerateRotation {
        first_norm,
        second_norm,
        min: MIN_ROW_NORM,
    };
    // Written so that NaN fails the comparison too.
    if !(first_norm > MIN_ROW_NORM && first_norm.is_finite()) {
        return Err(degenerate(f64::NAN));
    }
    let b1 = a1 / first_norm;
    let orthogonal = a2 - b1 * b1.dot(&a2);
    let second_norm = orthogonal.norm();
    if !(second_norm > MIN_ROW_NORM * a2.norm().max(1.0) && second_norm.is_finite()) {
        return Err(degenerate(second_norm));
    }
    let b2 = orthogonal / second_norm;
    let b3 = b1.cross(&b2);
    Ok(Rotation3::from_matrix_unchecked(Matrix3::from_rows(&[
        b1.transpose(),
        b2.transpose(),
        b3.transpose(),
    ])))
}

/// The geodesic angle between two rotations, in radians, in `[0, pi]`.
pub fn geodesic_angle(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
    let relative = a.inverse() * b;
    // trace = 1 + 2 cos(angle); clamp against rounding just outside [-1, 1].
    let cos = ((relative.matrix().trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    // acos loses precision near 0; use atan2 of the axis part for small angles.
    let m = relative.matrix();
    let axis = Vector3::new(m[(2, 1)] - m[(1, 2)], m[(0, 2)] - m[(2, 0)], m[(1, 0)] - m[(0, 1)]);
    (axis.norm() / 2.0).atan2(cos)
}

#[cfg(test)]
mod tests {
    use std::f64::consts::{FRAC_PI_2, PI};

    use approx::assert_relative_eq;

    use super::*;

    #[test]
    fn identity_is_first_two_unit_rows() {
        assert_eq!(rot6d_from_matrix(&Rotation3::identity()), [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    }

    #[test]
    fn rows_not_columns() {
        // 90 deg about z maps x to y: R = [[0,-1,0],[1,0,0],[0,0,1]].
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2);
        let r6 = rot6d_from_matrix(&r);
        let expected = [0.0, -1.0, 0.0, 1.0, 0.0, 0.0];
        for (got, want) in r6.iter().zip(expected) {
            assert_relative_eq!(*got, want, epsilon = 1e-12);
        }
    }

    #[test]
    fn gram_schmidt_on_unnormalised_rows() {
        // Rows scaled and skewed: b1 = x, b2 = y after orthonormalisation.
        let r = matrix_from_rot6d(&[3.0, 0.0, 0.0, 2.0, 5.0, 0.0]).unwrap();
        assert_relative_eq!(r, Rotation3::identity(), epsilon = 1e-12);
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        for bad in [
            [0.0; 6],
            [1.0, 0.0, 0.0, 2.0, 0.0, 0.0],
            [f64::NAN, 0.0, 0.0, 0.0, 1.0, 0.0],
            [1.0, 0.0, 0.0, f64::INFINITY, 1.0, 0.0],
        ] {
            assert!(
                matches!(matrix_from_rot6d(&bad), Err(MotionError::DegenerateRotation { .. })),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn geodesic_angle_of_known_rotations() {
        let a = Rotation3::from_axis_angle(&Vector3::x_axis(), 0.3);
        let b = Rotation3::from_axis_angle(&Vector3::x_axis(), 1.0);
        assert_relative_eq!(geodesic_angle(&a, &b), 0.7, epsilon = 1e-12);
        let flip = Rotation3::from_axis_angle(&Vector3::y_axis(), PI);
        assert_relative_eq!(geodesic_angle(&Rotation3::identity(), &flip), PI, epsilon = 1e-9);
        let tiny = Rotation3::from_axis_angle(&Vector3::z_axis(), 1e-9);
        assert_relative_eq!(geodesic_angle(&Rotation3::identity(), &tiny), 1e-9, epsilon = 1e-15);
    }
}
