//! A fixed pinhole camera: world points to normalised image coordinates and depth, and back.
//!
//! The camera frame is OpenCV's: x right, y down, z forward (the optical axis). Pixel
//! coordinates are pixel *indices*: the centre of pixel column `i` is at `u_px = i`. READ's
//! normalised coordinates use align-corners, `u = u_px / (W - 1) * 2 - 1`, so `-1` and `1`
//! are the centres of the first and last pixel.

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};
use serde::{Deserialize, Serialize};

use crate::{MotionError, Pose, WorldPose, rotation::rot6d_from_matrix};

/// Pinhole intrinsics in pixel-index coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (`(W - 1) / 2` for a centred camera).
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl Intrinsics {
    /// Centred square-pixel intrinsics covering `vertical_fov_deg` over the image height.
    pub fn from_vertical_fov(
        vertical_fov_deg: f64,
        width: u32,
        height: u32,
    ) -> Result<Self, MotionError> {
        if !(vertical_fov_deg > 0.0 && vertical_fov_deg < 180.0) {
            return Err(MotionError::InvalidCamera(format!(
                "vertical field of view {vertical_fov_deg} deg is not in (0, 180)"
            )));
        }
        let f = f64::from(height) / 2.0 / (vertical_fov_deg.to_radians() / 2.0).tan();
        let intrinsics = Intrinsics {
            fx: f,
            fy: f,
            cx: (f64::from(width) - 1.0) / 2.0,
            cy: (f64::from(height) - 1.0) / 2.0,
            width,
            height,
        };
        intrinsics.validate()?;
        Ok(intrinsics)
    }

    /// Checks that the numbers describe a camera: finite positive focal lengths, a finite
    /// principal point, and at least 2 x 2 pixels (normalisation divides by `W - 1`).
    pub fn validate(&self) -> Result<(), MotionError> {
        let bad = |what: String| Err(MotionError::InvalidCamera(what));
        if !(self.fx > 0.0 && self.fx.is_finite() && self.fy > 0.0 && self.fy.is_finite()) {
            return bad(format!("focal lengths ({}, {}) must be positive", self.fx, self.fy));
        }
        if !(self.cx.is_finite() && self.cy.is_finite()) {
            return bad(format!("principal point ({}, {}) is not finite", self.cx, self.cy));
        }
        if self.width < 2 || self.height < 2 {
            return bad(format!("image {}x{} is smaller than 2x2", self.width, self.height));
        }
        Ok(())
    }

    /// Pixel-index x of a normalised `u`.
    pub fn u_to_pixel(&self, u: f64) -> f64 {
        (u + 1.0) / 2.0 * (f64::from(self.width) - 1.0)
    }

    /// Pixel-index y of a normalised `v`.
    pub fn v_to_pixel(&self, v: f64) -> f64 {
        (v + 1.0) / 2.0 * (f64::from(self.height) - 1.0)
    }

    /// Normalised `u` of a pixel-index x.
    pub fn pixel_to_u(&self, x_px: f64) -> f64 {
        x_px / (f64::from(self.width) - 1.0) * 2.0 - 1.0
    }

    /// Normalised `v` of a pixel-index y.
    pub fn pixel_to_v(&self, y_px: f64) -> f64 {
        y_px / (f64::from(self.height) - 1.0) * 2.0 - 1.0
    }
}

/// A calibrated camera: intrinsics and the camera's pose in the world.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "CameraRepr", into = "CameraRepr")]
pub struct Camera {
    /// Pinhole intrinsics.
    pub intrinsics: Intrinsics,
    /// Maps camera-frame points to world points.
    pub world_from_camera: Isometry3<f64>,
}

impl Camera {
    /// A camera from validated parts.
    pub fn new(
        intrinsics: Intrinsics,
        world_from_camera: Isometry3<f64>,
    ) -> Result<Self, MotionError> {
        intrinsics.validate()?;
        let t = world_from_camera.translation.vector;
        if !t.iter().all(|x| x.is_finite())
            || !world_from_camera.rotation.coords.iter().all(|x| x.is_finite())
        {
            return Err(MotionError::InvalidCamera("extrinsics are not finite".into()));
        }
        Ok(Camera { intrinsics, world_from_camera })
    }

    /// A camera at `eye` looking at `target`, with `up` pointing up in the image, square
    /// pixels and the principal point at the image centre.
    pub fn look_at(
        eye: Point3<f64>,
        target: Point3<f64>,
        up: Vector3<f64>,
        vertical_fov_deg: f64,
        width: u32,
        height: u32,
    ) -> Result<Self, MotionError> {
        let intrinsics = Intrinsics::from_vertical_fov(vertical_fov_deg, width, height)?;
        let forward = target - eye;
        if forward.norm() <= 1e-9 {
            return Err(MotionError::InvalidCamera("eye and target coincide".into()));
        }
        let forward = forward.normalize();
        let right = forward.cross(&up);
        if right.norm() <= 1e-9 {
            return Err(MotionError::InvalidCamera(
                "up is parallel to the viewing direction".into(),
            ));
        }
        let right = right.normalize();
        let down = forward.cross(&right);
        // Columns: the camera axes x (right), y (down), z (forward) in world coordinates.
        let rotation =
            Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, forward]));
        let world_from_camera = Isometry3::from_parts(
            Translation3::from(eye.coords),
            UnitQuaternion::from_rotation_matrix(&rotation),
        );
        Camera::new(intrinsics, world_from_camera)
    }

    /// Camera-frame coordinates of a world point.
    pub fn to_camera_frame(&self, world: &Point3<f64>) -> Point3<f64> {
        self.world_from_camera.inverse_transform_point(world)
    }

    /// Normalised `(u, v)` and camera-frame depth `z` of a world point.
    ///
    /// # Errors
    /// [`MotionError::BehindCamera`] when the point is not in front of the camera.
    pub fn project(&self, world: &Point3<f64>) -> Result<(f64, f64, f64), MotionError> {
        self.project_camera_point(&self.to_camera_frame(world))
    }

    /// Normalised `(u, v, z)` of a point given in the camera frame.
    pub fn project_camera_point(&self, p: &Point3<f64>) -> Result<(f64, f64, f64), MotionError> {
        if !(p.z > 0.0 && p.z.is_finite()) {
            return Err(MotionError::BehindCamera { x: p.x, y: p.y, z: p.z });
        }
        let k = &self.intrinsics;
        let u_px = k.fx * p.x / p.z + k.cx;
        let v_px = k.fy * p.y / p.z + k.cy;
        Ok((k.pixel_to_u(u_px), k.pixel_to_v(v_px), p.z))
    }

    /// The camera-frame point at normalised `(u, v)` and depth `z`.
    pub fn unproject_to_camera_frame(&self, u: f64, v: f64, z: f64) -> Point3<f64> {
        let k = &self.intrinsics;
        let x = (k.u_to_pixel(u) - k.cx) / k.fx * z;
        let y = (k.v_to_pixel(v) - k.cy) / k.fy * z;
        Point3::new(x, y, z)
    }

    /// The world point at normalised `(u, v)` and camera-frame depth `z`.
    pub fn unproject(&self, u: f64, v: f64, z: f64) -> Point3<f64> {
        self.world_from_camera * self.unproject_to_camera_frame(u, v, z)
    }

    /// The world-frame ray through the centre of pixel (`col`, `row`): origin (the camera
    /// centre) and unit direction.
    pub fn pixel_ray(&self, col: f64, row: f64) -> (Point3<f64>, Vector3<f64>) {
        let k = &self.intrinsics;
        let direction = Vector3::new((col - k.cx) / k.fx, (row - k.cy) / k.fy, 1.0).normalize();
        let origin = Point3::from(self.world_from_camera.translation.vector);
        (origin, self.world_from_camera.rotation * direction)
    }

    /// The rotation taking world-frame vectors to camera-frame vectors.
    pub fn camera_from_world_rotation(&self) -> Rotation3<f64> {
        self.world_from_camera.rotation.inverse().to_rotation_matrix()
    }

    /// The camera-frame [`Pose`] of a world pose.
    pub fn pose_from_world(&self, world: &WorldPose) -> Result<Pose, MotionError> {
        let (u, v, z) = self.project(&world.position)?;
        let rotation = self.camera_from_world_rotation() * world.rotation;
        Ok(Pose { u, v, z, rot6d: rot6d_from_matrix(&rotation), grip: world.grip })
    }

    /// The world pose of a camera-frame [`Pose`].
    ///
    /// # Errors
    /// A degenerate 6D rotation.
    pub fn world_from_pose(&self, pose: &Pose) -> Result<WorldPose, MotionError> {
        let camera_rotation = pose.rotation()?;
        let rotation = self.world_from_camera.rotation.to_rotation_matrix() * camera_rotation;
        Ok(WorldPose {
            position: self.unproject(pose.u, pose.v, pose.z),
            rotation,
            grip: pose.grip,
        })
    }
}

/// The serialised form: intrinsics and `world_from_camera` as a row-major 4 x 4 matrix.
#[derive(Serialize, Deserialize)]
struct CameraRepr {
    intrinsics: Intrinsics,
    world_from_camera: [[f64; 4]; 4],
}

impl From<Camera> for CameraRepr {
    fn from(camera: Camera) -> Self {
        let m = camera.world_from_camera.to_homogeneous();
        let mut rows = [[0.0; 4]; 4];
        for (r, row) in rows.iter_mut().enumerate() {
            for (c, x) in row.iter_mut().enumerate() {
                *x = m[(r, c)];
            }
        }
        CameraRepr { intrinsics: camera.intrinsics, world_from_camera: rows }
    }
}

impl TryFrom<CameraRepr> for Camera {
    type Error = MotionError;

    fn try_from(repr: CameraRepr) -> Result<Self, Self::Error> {
        let m = Matrix4::from_fn(|r, c| repr.world_from_camera[r][c]);
        if !m.iter().all(|x| x.is_finite()) {
            return Err(MotionError::InvalidCamera("world_from_camera is not finite".into()));
        }
        let bottom = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
        if bottom != [0.0, 0.0, 0.0, 1.0] {
            return Err(MotionError::InvalidCamera(format!(
                "world_from_camera's last row is {bottom:?}, not [0, 0, 0, 1]"
            )));
        }
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let orthonormality = (r.transpose() * r - Matrix3::identity()).abs().max();
        if orthonormality > 1e-6 {
            return Err(MotionError::InvalidCamera(format!(
                "world_from_camera's rotation is not a proper rotation: not orthonormal \
                 (|R^T R - I| = {orthonormality:e})"
            )));
        }
        let det = r.determinant();
        if det < 0.0 {
            return Err(MotionError::InvalidCamera(format!(
                "world_from_camera's rotation is not a proper rotation: determinant {det:.3}, a \
                 reflection (mirrored axes)"
            )));
        }
        let rotation = UnitQuaternion::from_matrix(&r);
        let translation = Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
        Camera::new(repr.intrinsics, Isometry3::from_parts(translation, rotation))
    }
}

#[cfg(test)]
mod tests {
    use approx::assert_relative_eq;

    use super::*;

    fn front_camera() -> Camera {
        Camera::look_at(
            Point3::new(1.3, 0.0, 0.8),
            Point3::new(0.45, 0.0, 0.1),
            Vector3::z(),
            45.0,
            128,
            128,
        )
        .unwrap()
    }

    #[test]
    fn target_projects_to_the_image_centre() {
        let camera = front_camera();
        let (u, v, z) = camera.project(&Point3::new(0.45, 0.0, 0.1)).unwrap();
        assert_relative_eq!(u, 0.0, epsilon = 1e-12);
        assert_relative_eq!(v, 0.0, epsilon = 1e-12);
        let distance = (Point3::new(1.3, 0.0, 0.8) - Point3::new(0.45, 0.0, 0.1)).norm();
        assert_relative_eq!(z, distance, epsilon = 1e-12);
    }

    #[test]
    fn image_axes_point_right_and_down() {
        // Looking from +x towards -x with z up: world +y is on the image's right (u > 0),
        // world +z is up in the image (v < 0).
        let camera = front_camera();
        let (u, _, _) = camera.project(&Point3::new(0.45, 0.1, 0.1)).unwrap();
        let (_, v, _) = camera.project(&Point3::new(0.45, 0.0, 0.2)).unwrap();
        assert!(u > 0.0, "u = {u}");
        assert!(v < 0.0, "v = {v}");
    }

    #[test]
    fn corner_pixels_map_to_plus_minus_one() {
        let k = front_camera().intrinsics;
        assert_eq!(k.pixel_to_u(0.0), -1.0);
        assert_eq!(k.pixel_to_u(127.0), 1.0);
        assert_eq!(k.v_to_pixel(1.0), 127.0);
    }

    #[test]
    fn behind_the_camera_is_an_error() {
        let camera = front_camera();
        assert!(matches!(
            camera.project(&Point3::new(2.0, 0.0, 1.2)),
            Err(MotionError::BehindCamera { .. })
        ));
    }

    #[test]
    fn pixel_ray_passes_through_unprojected_point() {
        let camera = front_camera();
        let (origin, dir) = camera.pixel_ray(30.0, 90.0);
        let k = camera.intrinsics;
        let p = camera.unproject(k.pixel_to_u(30.0), k.pixel_to_v(90.0), 1.1);
        let along = p - origin;
        assert_relative_eq!(along.normalize(), dir, epsilon = 1e-12);
    }

    #[test]
    fn serde_round_trip_and_rejects_bad_extrinsics() {
        let camera = front_camera();
        let json = serde_json::to_string(&camera).unwrap();
        let back: Camera = serde_json::from_str(&json).unwrap();
        assert_relative_eq!(
            back.world_from_camera.to_homogeneous(),
            camera.world_from_camera.to_homogeneous(),
            epsilon = 1e-12
        );
        assert_eq!(back.intrinsics, camera.intrinsics);
        let mut skewed: serde_json::Value = serde_json::from_str(&json).unwrap();
        skewed["world_from_camera"][0][0] = serde_json::json!(2.0);
        let err = serde_json::from_value::<Camera>(skewed).unwrap_err().to_string();
        assert!(err.contains("not a proper rotation"), "{err}");
        let zero_focal = json.replacen("\"fx\":", "\"fx\":0.0,\"_old_fx\":", 1);
        assert!(serde_json::from_str::<Camera>(&zero_focal).is_err());
    }
}
