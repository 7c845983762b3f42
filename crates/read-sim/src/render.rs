//! The ray-cast RGB-D camera: one ray per pixel against the scene's shapes (a parry BVH),
//! depth = camera-frame z of the first hit, colour = albedo with Lambert shading.

use nalgebra::{Isometry3, Vector3};
use parry3d::bounding_volume::Aabb;
use parry3d::math::Vec3;
use parry3d::partitioning::{Bvh, BvhBuildStrategy};
use parry3d::query::Ray;
use parry3d::shape::SharedShape;
use rayon::prelude::*;
use read_motion::Camera;
use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::robot::{GRIPPER_MAX_OPENING, Panda, arm_shapes};
use crate::scene::{
    Scene, Shape, TABLE_CENTRE, TABLE_COLOUR, TABLE_HALF_EXTENTS, to_parry_pose, world_parts,
};

/// Colour of the arm's links and hand.
pub const ARM_COLOUR: [f32; 3] = [0.9, 0.9, 0.92];
/// Colour of the fingers.
pub const FINGER_COLOUR: [f32; 3] = [0.25, 0.25, 0.28];

/// The near end (metres) of the depth range the benchmark's datasets give the networks;
/// the far end is [`RenderConfig::far_depth`], the background's depth.
pub const NETWORK_NEAR_DEPTH: f32 = 0.3;

/// Lighting and background of the renderer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RenderConfig {
    /// Direction towards the light (world frame, need not be unit).
    pub light_direction: [f64; 3],
    /// Ambient light fraction in [0, 1].
    pub ambient: f32,
    /// Colour of pixels that hit nothing.
    pub background: [f32; 3],
    /// Depth (metres) of pixels that hit nothing.
    pub far_depth: f32,
}

impl RenderConfig {
    /// The benchmark's fixed lighting.
    pub fn standard() -> Self {
        Self {
            light_direction: [0.4, 0.3, 1.0],
            ambient: 0.3,
            background: [0.08, 0.09, 0.12],
            far_depth: 3.0,
        }
    }
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self::standard()
    }
}

/// An RGB-D image with the camera that took it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RgbdImage {
    /// Image width (pixels).
    pub width: u32,
    /// Image height (pixels).
    pub height: u32,
    /// Row-major RGB, 3 bytes per pixel.
    pub rgb: Vec<u8>,
    /// Row-major camera-frame z (metres) of the first surface hit, `far_depth` for none.
    pub depth: Vec<f32>,
    /// The camera.
    pub camera: Camera,
}

/// A static set of coloured shapes in a BVH, ready for ray casting.
pub struct RayScene {
    shapes: Vec<(SharedShape, parry3d::math::Pose, [f32; 3])>,
    bvh: Bvh,
}

impl RayScene {
    /// Builds the BVH over (shape, world pose, colour) triples.
    pub fn new(items: Vec<(SharedShape, Isometry3<f64>, [f32; 3])>) -> Self {
        let shapes: Vec<_> =
            items.into_iter().map(|(s, iso, c)| (s, to_parry_pose(&iso), c)).collect();
        let aabbs: Vec<Aabb> = shapes.iter().map(|(s, p, _)| s.compute_aabb(p)).collect();
        let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs);
        RayScene { shapes, bvh }
    }

    /// The shapes of a scene at its start: table, objects and the arm in its start posture
    /// with the gripper open.
    pub fn from_scene(scene: &Scene) -> Self {
        let mut items = Vec::new();
        let table = Shape::Cuboid { half_extents: TABLE_HALF_EXTENTS };
        let (table_shape, _) = table.to_parry();
        items.push((
            table_shape,
            Isometry3::translation(TABLE_CENTRE[0], TABLE_CENTRE[1], TABLE_CENTRE[2]),
            TABLE_COLOUR,
        ));
        for object in &scene.objects {
            items.extend(world_parts(&object.pose, &object.parts));
        }
        let frames = Panda.forward(&scene.start_joints);
        for s in arm_shapes(&frames, GRIPPER_MAX_OPENING) {
            let colour = match s.part {
                crate::robot::ArmPart::Finger(_) => FINGER_COLOUR,
                _ => ARM_COLOUR,
            };
            items.push((s.shape, s.pose, colour));
        }
        Self::new(items)
    }

    /// The first hit of a world ray: (distance along the unit direction, shape index, unit
    /// world normal).
    pub fn cast(
        &self,
        origin: Vec3,
        direction: Vec3,
        max_distance: f32,
    ) -> Option<(f32, usize, Vec3)> {
        let ray = Ray::new(origin, direction);
        let (leaf, _) = self.bvh.cast_ray(&ray, max_distance, |leaf, best| {
            let (shape, pose, _) = &self.shapes[leaf as usize];
            shape.cast_ray(pose, &ray, best, true)
        })?;
        let (shape, pose, _) = &self.shapes[leaf as usize];
        let hit = shape.cast_ray_and_get_normal(pose, &ray, max_distance, true)?;
        Some((hit.time_of_impact, leaf as usize, hit.normal))
    }

    /// Renders an RGB-D image through `camera`.
    pub fn render(&self, camera: &Camera, cfg: &RenderConfig) -> RgbdImage {
        let width = camera.intrinsics.width;
        let height = camera.intrinsics.height;
        let light = Vector3::from(cfg.light_direction).normalize();
        let light = Vec3::new(light.x as f32, light.y as f32, light.z as f32);
        let forward = camera.world_from_camera.rotation * Vector3::z();
        let forward = Vec3::new(forward.x as f32, forward.y as f32, forward.z as f32);
        let max_distance = cfg.far_depth * 4.0;
        let rows: Vec<(Vec<u8>, Vec<f32>)> = (0..height)
            .into_par_iter()
            .map(|row| {
                let mut rgb = Vec::with_capacity(width as usize * 3);
                let mut depth = Vec::with_capacity(width as usize);
                for col in 0..width {
                    let (o, d) = camera.pixel_ray(col as f64, row as f64);
                    let origin = Vec3::new(o.x as f32, o.y as f32, o.z as f32);
                    let dir = Vec3::new(d.x as f32, d.y as f32, d.z as f32);
                    let (colour, z) = match self.cast(origin, dir, max_distance) {
                        Some((t, index, normal)) => {
                            // Shade the side facing the camera (rays can hit back faces of
                            // thin boxes at grazing angles).
                            let n = if normal.dot(dir) > 0.0 { -normal } else { normal };
                            let lambert = n.dot(light).max(0.0);
                            let shade = cfg.ambient + (1.0 - cfg.ambient) * lambert;
                            let albedo = self.shapes[index].2;
                            let z = (t * dir.dot(forward)).min(cfg.far_depth);
                            ([albedo[0] * shade, albedo[1] * shade, albedo[2] * shade], z)
                        }
                        None => (cfg.background, cfg.far_depth),
                    };
                    for c in colour {
                        rgb.push((c.clamp(0.0, 1.0) * 255.0).round() as u8);
                    }
                    depth.push(z);
                }
                (rgb, depth)
            })
            .collect();
        let mut rgb = Vec::with_capacity((width * height * 3) as usize);
        let mut depth = Vec::with_capacity((width * height) as usize);
        for (r, d) in rows {
            rgb.extend(r);
            depth.extend(d);
        }
        RgbdImage { width, height, rgb, depth, camera: *camera }
    }
}

/// Renders a scene's start observation through its camera.
pub fn render_scene(scene: &Scene, cfg: &RenderConfig) -> RgbdImage {
    RayScene::from_scene(scene).render(&scene.camera, cfg)
}

/// Renders a scene's start observation at another square resolution.
///
/// # Errors
/// A zero resolution.
pub fn render_scene_at(
    scene: &Scene,
    resolution: u32,
    cfg: &RenderConfig,
) -> Result<RgbdImage, SimError> {
    let camera = crate::scene::front_camera(resolution)?;
    Ok(RayScene::from_scene(scene).render(&camera, cfg))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::Point3;

    fn sphere_scene() -> RayScene {
        RayScene::new(vec![(
            SharedShape::ball(0.1),
            Isometry3::translation(0.0, 0.0, 0.0),
            [1.0, 0.0, 0.0],
        )])
    }

    #[test]
    fn depth_is_camera_z_of_the_hit() {
        // A camera 1 m from a sphere of radius 0.1 along world +x.
        let cam = Camera::look_at(
            Point3::new(1.0, 0.0, 0.0),
            Point3::origin(),
            Vector3::z(),
            40.0,
            33,
            33,
        )
        .unwrap();
        let obs = sphere_scene().render(&cam, &RenderConfig::standard());
        let centre = (16 * 33 + 16) as usize;
        assert_relative_eq!(obs.depth[centre], 0.9, epsilon = 1e-5);
        // The centre pixel is red and lit; a corner is background at far depth.
        assert!(obs.rgb[centre * 3] > 50 && obs.rgb[centre * 3 + 1] == 0);
        assert_eq!(obs.depth[0], RenderConfig::standard().far_depth);
        // Off-centre hits: camera-frame z equals the unprojected point's z.
        for idx in [16 * 33 + 19, 13 * 33 + 16, 18 * 33 + 14] {
            let z = obs.depth[idx] as f64;
            assert!(z < 1.0);
            let (col, row) = ((idx % 33) as f64, (idx / 33) as f64);
            let p =
                cam.unproject(cam.intrinsics.pixel_to_u(col), cam.intrinsics.pixel_to_v(row), z);
            assert_relative_eq!(p.coords.norm(), 0.1, epsilon = 1e-4);
        }
    }

    #[test]
    fn lambert_shading_follows_the_light() {
        let cfg = RenderConfig { light_direction: [1.0, 0.0, 0.0], ..RenderConfig::standard() };
        let cam = Camera::look_at(
            Point3::new(1.0, 0.0, 0.0),
            Point3::origin(),
            Vector3::z(),
            40.0,
            33,
            33,
        )
        .unwrap();
        let obs = sphere_scene().render(&cam, &cfg);
        let centre = (16 * 33 + 16) as usize;
        // Facing the light: full albedo; towards the rim: darker.
        assert_eq!(obs.rgb[centre * 3], 255);
        let rim = (16 * 33 + 20) as usize;
        assert!(obs.rgb[rim * 3] < obs.rgb[centre * 3]);
        assert!(obs.rgb[rim * 3] as f32 >= cfg.ambient * 255.0 - 1.0);
    }
}
