//! Renders one scene of every task to PNG (RGB and depth side by side):
//! `cargo run -p read-sim --example render_tasks -- OUT_DIR [SEED] [RESOLUTION]`.
use read_sim::{RenderConfig, Scene, Task, render_scene};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = std::path::PathBuf::from(
        args.get(1).map(String::as_str).unwrap_or("/tmp/read-sim-renders"),
    );
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
    let res: u32 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(128);
    std::fs::create_dir_all(&out)?;
    for task in Task::ALL {
        let scene = Scene::sample(task, seed, res)?;
        let obs = render_scene(&scene, &RenderConfig::standard());
        let mut img = image::RgbImage::new(res * 2, res);
        let (near, far) = obs
            .depth
            .iter()
            .fold((f32::MAX, 0f32), |(a, b), &d| (a.min(d), if d < 3.9 { b.max(d) } else { b }));
        for y in 0..res {
            for x in 0..res {
                let i = (y * res + x) as usize;
                img.put_pixel(
                    x,
                    y,
                    image::Rgb([obs.rgb[3 * i], obs.rgb[3 * i + 1], obs.rgb[3 * i + 2]]),
                );
                let d = ((obs.depth[i] - near) / (far - near)).clamp(0.0, 1.0);
                let g = (255.0 * (1.0 - d)) as u8;
                img.put_pixel(res + x, y, image::Rgb([g, g, g]));
            }
        }
        img.save(out.join(format!("{}_{seed}.png", task.code())))?;
    }
    Ok(())
}
