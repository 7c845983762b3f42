//! Forward kinematics (modified DH) and the geometric Jacobian.

use super::*;

fn dh_transform(a: f64, alpha: f64, d: f64, theta: f64) -> Isometry3<f64> {
    let rot_x = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), alpha),
    );
    let trans_x = Isometry3::translation(a, 0.0, 0.0);
    let rot_z = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
    );
    let trans_z = Isometry3::translation(0.0, 0.0, d);
    rot_x * trans_x * rot_z * trans_z
}

impl Panda {
    /// World-from-frame transforms of every joint, the flange, the hand and the TCP.
    pub fn forward(&self, q: &Joints) -> LinkFrames {
        let mut joints = [Isometry3::identity(); DOF];
        let mut t = Isometry3::identity();
        for i in 0..DOF {
            t *= dh_transform(DH_A[i], DH_ALPHA[i], DH_D[i], q[i]);
            joints[i] = t;
        }
        let flange = t * Isometry3::translation(0.0, 0.0, FLANGE_D);
        let hand = flange
            * Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), HAND_YAW),
            );
        let tcp = hand * Isometry3::translation(0.0, 0.0, TCP_OFFSET);
        LinkFrames { joints, flange, hand, tcp }
    }

    /// World-from-TCP of a configuration.
    pub fn tcp(&self, q: &Joints) -> Isometry3<f64> {
        self.forward(q).tcp
    }

    /// The world frame a capsule end point is expressed in (0 = base, 1..=7 joints, 8 flange).
    pub fn frame(frames: &LinkFrames, index: usize) -> Isometry3<f64> {
        match index {
            0 => Isometry3::identity(),
            1..=7 => frames.joints[index - 1],
            _ => frames.flange,
        }
    }

    /// World end points of every link capsule for a configuration.
    pub fn capsule_segments(&self, frames: &LinkFrames) -> Vec<(Point3<f64>, Point3<f64>)> {
        LINK_CAPSULES
            .iter()
            .map(|c| {
                let a = Self::frame(frames, c.frame_a) * Point3::from(c.point_a);
                let b = Self::frame(frames, c.frame_b) * Point3::from(c.point_b);
                (a, b)
            })
            .collect()
    }

    /// The 6x7 geometric Jacobian of the TCP (rows: linear velocity, angular velocity).
    pub fn jacobian(&self, frames: &LinkFrames) -> nalgebra::Matrix6xX<f64> {
        let j = Self::weighted_jacobian(frames, 1.0);
        nalgebra::Matrix6xX::from_column_slice(j.as_slice())
    }

    /// The 6x7 geometric Jacobian of the TCP with its angular rows scaled by
    /// `rotation_weight`, so that it maps joint steps onto the IK's stacked error.
    pub(super) fn weighted_jacobian(frames: &LinkFrames, rotation_weight: f64) -> Matrix6x7 {
        let p = frames.tcp.translation.vector;
        let mut j = Matrix6x7::zeros();
        for i in 0..DOF {
            let z = frames.joints[i].rotation * Vector3::z();
            let o = frames.joints[i].translation.vector;
            let v = z.cross(&(p - o));
            for r in 0..3 {
                j[(r, i)] = v[r];
                j[(r + 3, i)] = rotation_weight * z[r];
            }
        }
        j
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// With q1 = q3 = q5 = 0 the arm lies in the x-z plane, so its TCP follows from
    /// planar trigonometry, independently of the DH chain.
    fn planar_tcp(q2: f64, q4: f64, q6: f64) -> (f64, f64) {
        // Shoulder at height 0.333; upper arm 0.316 tilted by q2 from vertical.
        let (mut x, mut z) = (0.0, 0.333);
        let mut heading = q2; // angle from +z towards +x
        x += 0.316 * heading.sin();
        z += 0.316 * heading.cos();
        // Elbow offset 0.0825 perpendicular (towards +x at q2 = 0).
        x += 0.0825 * heading.cos();
        z -= 0.0825 * heading.sin();
        // Joint 4 bends in the plane (negative q4 folds the forearm forward).
        heading -= q4;
        x -= 0.0825 * heading.cos();
        z += 0.0825 * heading.sin();
        x += 0.384 * heading.sin();
        z += 0.384 * heading.cos();
        // Joint 6 (its zero is perpendicular to the forearm), then the 0.088 offset and the
        // flange + TCP along the last axis.
        heading -= q6;
        x += 0.088 * heading.cos();
        z -= 0.088 * heading.sin();
        let reach = FLANGE_D + TCP_OFFSET;
        x -= reach * heading.sin();
        z -= reach * heading.cos();
        (x, z)
    }

    #[test]
    fn ready_pose_matches_published_tcp() {
        let t = Panda.tcp(&READY);
        // Franka's ready pose puts the TCP at about (0.307, 0, 0.487), pointing down. By hand:
        // x = -0.316 s + 0.0825 s + 0.384 + 0.088 and z = 0.333 + 0.316 s + 0.0825 s + 0.0825
        // - 0.2104 with s = sin(pi/4).
        let s = FRAC_PI_4.sin();
        assert_relative_eq!(
            t.translation.x,
            -0.316 * s + 0.0825 * s + 0.384 + 0.088,
            epsilon = 1e-12
        );
        assert_relative_eq!(t.translation.x, 0.30689, epsilon = 1e-4);
        assert_relative_eq!(t.translation.y, 0.0, epsilon = 1e-9);
        assert_relative_eq!(
            t.translation.z,
            0.333 + 0.316 * s + 0.0825 * s + 0.0825 - 0.2104,
            epsilon = 1e-12
        );
        assert_relative_eq!(t.translation.z, 0.48689, epsilon = 1e-4);
        let r = t.rotation.to_rotation_matrix();
        let down = r * Vector3::z();
        assert!((down + Vector3::z()).norm() < 1e-9);
        // The fingers open along world y (the hand's y axis is world -y or +y).
        assert_relative_eq!((r * Vector3::y()).y.abs(), 1.0, epsilon = 1e-9);
    }

    #[test]
    fn zero_pose_is_straight_up() {
        let t = Panda.tcp(&[0.0; DOF]);
        // Straight up: z = 0.333 + 0.316 + 0.384 - 0.107 - 0.1034 (the last link points
        // down from the 0.088 offset at the top).
        assert_relative_eq!(t.translation.x, 0.088, epsilon = 1e-12);
        assert_relative_eq!(
            t.translation.z,
            0.333 + 0.316 + 0.384 - 0.107 - 0.1034,
            epsilon = 1e-12
        );
    }

    #[test]
    fn planar_configurations_match_independent_geometry() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..50 {
            let q2 = rng.random_range(Q_MIN[1]..Q_MAX[1]);
            let q4 = rng.random_range(Q_MIN[3]..Q_MAX[3]);
            let q6 = rng.random_range(Q_MIN[5]..Q_MAX[5]);
            let t = Panda.tcp(&[0.0, q2, 0.0, q4, 0.0, q6, 0.3]);
            let (x, z) = planar_tcp(q2, q4, q6);
            assert_relative_eq!(t.translation.x, x, epsilon = 1e-9);
            assert_relative_eq!(t.translation.y, 0.0, epsilon = 1e-9);
            assert_relative_eq!(t.translation.z, z, epsilon = 1e-9);
        }
    }

    #[test]
    fn joint_one_rotates_about_the_base_axis() {
        let a = Panda.tcp(&READY);
        let mut q = READY;
        q[0] = 0.7;
        let b = Panda.tcp(&q);
        let expected =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.7) * a.translation.vector;
        assert!((b.translation.vector - expected).norm() < 1e-12);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let q = [0.3, -0.5, 0.2, -2.0, 0.4, 1.8, 0.1];
        let frames = Panda.forward(&q);
        let j = Panda.jacobian(&frames);
        let h = 1e-6;
        for i in 0..DOF {
            let mut qp = q;
            qp[i] += h;
            let tp = Panda.tcp(&qp);
            let dp = (tp.translation.vector - frames.tcp.translation.vector) / h;
            let dr = (tp.rotation * frames.tcp.rotation.inverse()).scaled_axis() / h;
            for r in 0..3 {
                assert_relative_eq!(j[(r, i)], dp[r], epsilon = 1e-5);
                assert_relative_eq!(j[(r + 3, i)], dr[r], epsilon = 1e-5);
            }
        }
    }
}
