//! Property tests of the geometry: each names the invariant it pins.

use nalgebra::{Point3, Rotation3, Vector3};
use proptest::prelude::*;
use read_motion::{
    Camera, MotionError, WorldPose,
    resample::{resample_timed, resample_uniform},
    rotation::{geodesic_angle, matrix_from_rot6d, rot6d_from_matrix},
};

fn front_camera() -> Camera {
    Camera::look_at(
        Point3::new(1.3, 0.0, 0.8),
        Point3::new(0.45, 0.0, 0.1),
        Vector3::z(),
        45.0,
        128,
        96,
    )
    .unwrap()
}

fn rotation() -> impl Strategy<Value = Rotation3<f64>> {
    (-3.1f64..3.1, -1.5f64..1.5, -3.1f64..3.1)
        .prop_map(|(roll, pitch, yaw)| Rotation3::from_euler_angles(roll, pitch, yaw))
}

fn workspace_point() -> impl Strategy<Value = Point3<f64>> {
    (0.1f64..0.8, -0.4f64..0.4, -0.05f64..0.6).prop_map(|(x, y, z)| Point3::new(x, y, z))
}

proptest! {
    #[test]
    fn rotation_to_6d_and_back_is_the_identity(r in rotation()) {
        let back = matrix_from_rot6d(&rot6d_from_matrix(&r)).unwrap();
        prop_assert!(geodesic_angle(&r, &back) < 1e-9);
        prop_assert!((back.matrix() - r.matrix()).abs().max() < 1e-12);
    }

    #[test]
    fn any_nondegenerate_6d_gives_a_proper_rotation(a in prop::array::uniform6(-2.0f64..2.0)) {
        match matrix_from_rot6d(&a) {
            Ok(r) => {
                let m = r.matrix();
                prop_assert!((m.transpose() * m - nalgebra::Matrix3::identity()).abs().max() < 1e-9);
                prop_assert!((m.determinant() - 1.0).abs() < 1e-9);
            }
            Err(MotionError::DegenerateRotation { .. }) => {}
            Err(other) => prop_assert!(false, "unexpected error {other}"),
        }
    }

    #[test]
    fn degenerate_6d_is_an_error_never_nan(
        row in prop::array::uniform3(-2.0f64..2.0),
        scale in -3.0f64..3.0,
        tiny in prop::array::uniform3(-1e-9f64..1e-9),
    ) {
        // Second row parallel to the first: no rotation is defined.
        let parallel = [row[0], row[1], row[2], scale * row[0], scale * row[1], scale * row[2]];
        prop_assert!(matrix_from_rot6d(&parallel).is_err());
        // A (near) zero first row.
        let zero_first = [tiny[0], tiny[1], tiny[2], row[0], row[1], row[2]];
        prop_assert!(matrix_from_rot6d(&zero_first).is_err());
    }

    #[test]
    fn project_then_unproject_round_trips(p in workspace_point()) {
        let camera = front_camera();
        let (u, v, z) = camera.project(&p).unwrap();
        let back = camera.unproject(u, v, z);
        prop_assert!((back - p).norm() < 1e-9);
    }

    #[test]
    fn world_pose_to_camera_pose_and_back_round_trips(
        p in workspace_point(), r in rotation(), grip in 0.0f64..=1.0,
    ) {
        let camera = front_camera();
        let world = WorldPose::new(p, r, grip);
        let pose = camera.pose_from_world(&world).unwrap();
        pose.validate(0).unwrap();
        let back = camera.world_from_pose(&pose).unwrap();
        prop_assert!((back.position - p).norm() < 1e-9);
        prop_assert!(geodesic_angle(&back.rotation, &r) < 1e-9);
        prop_assert_eq!(back.grip, grip);
    }

    #[test]
    fn resampling_keeps_the_end_points(
        points in prop::collection::vec(workspace_point(), 2..12),
        rotations in prop::collection::vec(rotation(), 12),
        horizon in 2usize..150,
    ) {
        let poses: Vec<WorldPose> = points
            .iter()
            .zip(&rotations)
            .enumerate()
            .map(|(i, (p, r))| WorldPose::new(*p, *r, (i % 2) as f64))
            .collect();
        let out = resample_uniform(&poses, horizon).unwrap();
        prop_assert_eq!(out.len(), horizon);
        let (first, last) = (&out[0], &out[horizon - 1]);
        let (want_first, want_last) = (&poses[0], &poses[poses.len() - 1]);
        prop_assert!((first.position - want_first.position).norm() < 1e-12);
        prop_assert!((last.position - want_last.position).norm() < 1e-12);
        prop_assert!(geodesic_angle(&first.rotation, &want_first.rotation) < 1e-9);
        prop_assert!(geodesic_angle(&last.rotation, &want_last.rotation) < 1e-9);
        prop_assert_eq!(first.grip, want_first.grip);
        prop_assert_eq!(last.grip, want_last.grip);
    }

    #[test]
    fn resampling_is_exact_on_a_linear_motion(
        start in workspace_point(),
        velocity in prop::array::uniform3(-0.5f64..0.5),
        gaps in prop::collection::vec(0.05f64..1.0, 1..10),
        horizon in 2usize..120,
    ) {
        // Keyframes on a straight line at irregular times: a linear function of time.
        let velocity = Vector3::from(velocity);
        let mut times = vec![0.0];
        for g in &gaps {
            times.push(times.last().unwrap() + g);
        }
        let at = |t: f64| start + velocity * t;
        let poses: Vec<WorldPose> = times
            .iter()
            .map(|&t| WorldPose::new(at(t), Rotation3::identity(), 1.0))
            .collect();
        let out = resample_timed(&times, &poses, horizon).unwrap();
        let total = *times.last().unwrap();
        for (k, pose) in out.iter().enumerate() {
            let t = total * k as f64 / (horizon - 1) as f64;
            prop_assert!((pose.position - at(t)).norm() < 1e-9, "pose {} off the line", k);
        }
    }
}
