//! Scenes and images: determinism and what the camera sees.

use nalgebra::Point3;
use read_sim::robot::Panda;
use read_sim::{RenderConfig, Scene, Task, render_scene, render_scene_at};

#[test]
fn same_seed_same_image_bit_for_bit() {
    for task in Task::ALL {
        let a = render_scene(&Scene::sample(task, 77, 64).unwrap(), &RenderConfig::standard());
        let b = render_scene(&Scene::sample(task, 77, 64).unwrap(), &RenderConfig::standard());
        assert_eq!(a.rgb, b.rgb);
        assert_eq!(
            a.depth.iter().map(|d| d.to_bits()).collect::<Vec<_>>(),
            b.depth.iter().map(|d| d.to_bits()).collect::<Vec<_>>()
        );
        let c = render_scene(&Scene::sample(task, 78, 64).unwrap(), &RenderConfig::standard());
        assert_ne!(a.rgb, c.rgb, "{task}: seeds 77 and 78 render the same image");
    }
}

#[test]
fn every_object_and_the_arm_are_in_view() {
    for task in Task::ALL {
        for seed in 0..30 {
            let scene = Scene::sample(task, seed, 128).unwrap();
            let frames = Panda.forward(&scene.start_joints);
            let mut points: Vec<(String, Point3<f64>)> = scene
                .objects
                .iter()
                .map(|o| (o.name.clone(), Point3::from(o.pose.translation.vector)))
                .collect();
            for (i, f) in frames.joints.iter().enumerate() {
                points.push((format!("joint {}", i + 1), Point3::from(f.translation.vector)));
            }
            points.push(("tcp".into(), Point3::from(frames.tcp.translation.vector)));
            for (name, p) in points {
                let (u, v, z) = scene.camera.project(&p).unwrap();
                assert!(
                    u.abs() < 0.95 && v.abs() < 0.95 && z > 0.3,
                    "{task} seed {seed}: {name} at ({u:.2}, {v:.2}, {z:.2})"
                );
            }
        }
    }
}

#[test]
fn depth_at_an_object_is_its_surface_seen_from_the_camera() {
    let scene = Scene::sample(Task::RT, 3, 128).unwrap();
    let obs = render_scene(&scene, &RenderConfig::standard());
    let cam = &scene.camera;
    for object in &scene.objects {
        let centre = Point3::from(object.pose.translation.vector);
        let (u, v, z_centre) = cam.project(&centre).unwrap();
        let col = cam.intrinsics.u_to_pixel(u).round() as usize;
        let row = cam.intrinsics.v_to_pixel(v).round() as usize;
        let d = obs.depth[row * 128 + col] as f64;
        // The sphere's front surface: in front of its centre by up to its radius.
        assert!(
            d < z_centre && d > z_centre - 0.031,
            "{}: depth {d:.3}, centre z {z_centre:.3}",
            object.name
        );
    }
}

#[test]
fn resolutions_are_parameters() {
    let scene = Scene::sample(Task::PC, 1, 128).unwrap();
    for res in [64, 128, 256] {
        let obs = render_scene_at(&scene, res, &RenderConfig::standard()).unwrap();
        assert_eq!((obs.width, obs.height), (res, res));
        assert_eq!(obs.rgb.len(), (res * res * 3) as usize);
        assert_eq!(obs.camera.intrinsics.width, res);
    }
    assert!(render_scene_at(&scene, 0, &RenderConfig::standard()).is_err());
}
