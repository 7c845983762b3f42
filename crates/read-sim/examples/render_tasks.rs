//! Renders one scene of every task (or of the listed ones) to PNG: the RGB image, the depth
//! image and the RGB image with the expert's motion drawn on it (dots from dark to light
//! along time, white while the grip is open, black while closed), upscaled to 256 pixels:
//! `cargo run -p read-sim --example render_tasks -- OUT_DIR [SEED] [RESOLUTION] [TASKS]`.
use read_sim::{ExpertConfig, RenderConfig, Scene, Task, demonstrate, render_scene};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = std::path::PathBuf::from(
        args.get(1).map(String::as_str).unwrap_or("/tmp/read-sim-renders"),
    );
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
    let res: u32 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(128);
    let tasks: Vec<Task> = match args.get(4) {
        Some(list) => list.split(',').map(str::parse).collect::<Result<_, _>>()?,
        None => Task::ALL.to_vec(),
    };
    let scale = (256 / res).max(1);
    std::fs::create_dir_all(&out)?;
    for task in tasks {
        let scene = Scene::sample(task, seed, res)?;
        let obs = render_scene(&scene, &RenderConfig::standard());
        let side = res * scale;
        let mut img = image::RgbImage::new(side * 3, side);
        let (near, far) = obs
            .depth
            .iter()
            .fold((f32::MAX, 0f32), |(a, b), &d| (a.min(d), if d < 2.9 { b.max(d) } else { b }));
        for y in 0..side {
            for x in 0..side {
                let i = ((y / scale) * res + x / scale) as usize;
                let rgb = image::Rgb([obs.rgb[3 * i], obs.rgb[3 * i + 1], obs.rgb[3 * i + 2]]);
                img.put_pixel(x, y, rgb);
                img.put_pixel(2 * side + x, y, rgb);
                let d = ((obs.depth[i] - near) / (far - near)).clamp(0.0, 1.0);
                let g = (255.0 * (1.0 - d)) as u8;
                img.put_pixel(side + x, y, image::Rgb([g, g, g]));
            }
        }
        match demonstrate(&scene, &ExpertConfig::standard()) {
            Ok(demo) => {
                let n = demo.motion.poses().len();
                for (k, pose) in demo.motion.poses().iter().enumerate() {
                    let Ok((u, v, _)) = scene.camera.project(&pose.position) else { continue };
                    let k_in = &scene.camera.intrinsics;
                    let cx = (k_in.u_to_pixel(u) + 0.5) * scale as f64;
                    let cy = (k_in.v_to_pixel(v) + 0.5) * scale as f64;
                    let t = k as f64 / (n - 1) as f64;
                    let level = (60.0 + 195.0 * t) as u8;
                    let ring = if pose.grip < 0.5 { 0 } else { 255 };
                    for dy in -2i64..=2 {
                        for dx in -2i64..=2 {
                            let (px, py) = (cx as i64 + dx, cy as i64 + dy);
                            if px < 0 || py < 0 || px >= side as i64 || py >= side as i64 {
                                continue;
                            }
                            let edge = dx.abs() == 2 || dy.abs() == 2;
                            let c = if edge { [ring; 3] } else { [level, level / 2, 255 - level] };
                            img.put_pixel(2 * side + px as u32, py as u32, image::Rgb(c));
                        }
                    }
                }
            }
            Err(e) => eprintln!("{task} seed {seed}: no demonstration ({e})"),
        }
        img.save(out.join(format!("{}_{seed}_{res}.png", task.code())))?;
    }
    Ok(())
}
