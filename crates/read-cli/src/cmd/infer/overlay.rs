//! The overlay PNG: the retrieved and refined motions drawn on the image.

use std::path::Path;

use anyhow::Context;
use image::{Rgb, RgbImage};
use read_motion::{Camera, Motion};

use crate::cmd::viz::time_colour;

fn annulus(img: &mut RgbImage, (cx, cy): (f64, f64), inner: f64, outer: f64, colour: Rgb<u8>) {
    if !(cx.is_finite() && cy.is_finite()) {
        return;
    }
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    let r = outer.ceil() as i64;
    let (x0, y0) = (cx.floor() as i64, cy.floor() as i64);
    for y in (y0 - r).max(0)..=(y0 + r + 1).min(h - 1) {
        for x in (x0 - r).max(0)..=(x0 + r + 1).min(w - 1) {
            let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
            let d2 = dx * dx + dy * dy;
            if d2 <= outer * outer && d2 >= inner * inner {
                img.put_pixel(x as u32, y as u32, colour);
            }
        }
    }
}

/// The image upscaled by `scale` with the retrieved motion as rings and each refined
/// motion as white-edged dots, all coloured by time.
pub fn overlay(
    rgb: &RgbImage,
    camera: &Camera,
    retrieved: &Motion,
    refined: &[&Motion],
    scale: u32,
) -> RgbImage {
    let s = f64::from(scale);
    let mut img = image::imageops::resize(
        rgb,
        rgb.width() * scale,
        rgb.height() * scale,
        image::imageops::FilterType::Nearest,
    );
    let k = camera.intrinsics;
    // Pixel index i covers [i, i + 1) of the original image, its centre at i + 0.5.
    let at = |u: f64, v: f64| ((k.u_to_pixel(u) + 0.5) * s, (k.v_to_pixel(v) + 0.5) * s);
    let radius = 1.2 * s.max(1.0);
    let n = retrieved.len().max(2) - 1;
    for (i, p) in retrieved.poses().iter().enumerate() {
        let c = at(p.u, p.v);
        annulus(&mut img, c, radius * 0.9, radius * 1.5, Rgb([0, 0, 0]));
        annulus(&mut img, c, radius, radius * 1.4, time_colour(i as f64 / n as f64));
    }
    for refined in refined {
        let n = refined.len().max(2) - 1;
        for (i, p) in refined.poses().iter().enumerate() {
            let c = at(p.u, p.v);
            annulus(&mut img, c, 0.0, radius * 1.3, Rgb([255, 255, 255]));
            annulus(&mut img, c, 0.0, radius, time_colour(i as f64 / n as f64));
        }
    }
    img
}

/// Writes a PNG atomically ([`read_fs::write_atomic`]: only onto a regular file or a new
/// path, never onto a device or a directory).
pub fn save_png(img: &RgbImage, path: &Path) -> anyhow::Result<()> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .context("cannot encode the PNG")?;
    read_fs::write_atomic(path, &bytes).with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    #[test]
    fn overlay_marks_the_poses_pixels() {
        let camera =
            Camera::look_at(Point3::new(1.0, 0.0, 0.5), Point3::origin(), Vector3::z(), 50.0, 8, 6)
                .unwrap();
        // u = v = 0 is the image centre: pixel (3.5, 2.5) of 8 x 6, at scale 4 (16, 12).
        let pose = read_motion::Pose {
            u: 0.0,
            v: 0.0,
            z: 1.0,
            rot6d: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            grip: 1.0,
        };
        let motion = Motion::new(vec![pose]).unwrap();
        let img = overlay(&RgbImage::new(8, 6), &camera, &motion, &[&motion], 4);
        assert_eq!(img.dimensions(), (32, 24));
        assert_eq!(*img.get_pixel(16, 12), time_colour(0.0));
        assert_eq!(*img.get_pixel(0, 0), Rgb([0, 0, 0]));
    }
}
