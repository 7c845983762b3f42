//! A line plot of success rate against N, drawn into a PNG with a built-in 5x7 pixel font
//! (no font files or plotting libraries needed on a fresh machine). Each point is the mean
//! over training seeds, with a vertical bar over the seeds' range.

use std::path::Path;

use anyhow::Context;
use image::{Rgb, RgbImage};

use super::report::Point;

const WIDTH: u32 = 760;
const HEIGHT: u32 = 460;
const LEFT: i32 = 80;
const RIGHT: i32 = 600;
const TOP: i32 = 50;
const BOTTOM: i32 = 390;
const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const BLACK: Rgb<u8> = Rgb([0, 0, 0]);
const GRID: Rgb<u8> = Rgb([225, 225, 225]);
/// Horizontal distance between neighbouring series at the same N, in pixels.
const DODGE: i32 = 4;
/// Half-width of the caps of a seed-range bar.
const CAP: i32 = 4;
/// Colours of the task series (Okabe-Ito, readable by colour-blind readers); the average is black.
const PALETTE: [Rgb<u8>; 7] = [
    Rgb([230, 159, 0]),
    Rgb([86, 180, 233]),
    Rgb([0, 158, 115]),
    Rgb([204, 121, 167]),
    Rgb([0, 114, 178]),
    Rgb([213, 94, 0]),
    Rgb([150, 150, 150]),
];

/// The 5x7 glyph of `c` (rows top to bottom, bit 4 = left column); `None` if not covered.
fn glyph(c: char) -> Option<[u8; 7]> {
    Some(match c.to_ascii_uppercase() {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        ' ' => [0; 7],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '/' => [0, 0x01, 0x02, 0x04, 0x08, 0x10, 0],
        _ => return None,
    })
}

fn put(img: &mut RgbImage, x: i32, y: i32, colour: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, colour);
    }
}

/// Draws `text` with its top-left corner at (x, y), each font pixel `scale` pixels wide.
/// Characters the font lacks are drawn as a filled box, so nothing disappears silently.
fn text(img: &mut RgbImage, x: i32, y: i32, text: &str, scale: i32, colour: Rgb<u8>) {
    for (i, c) in text.chars().enumerate() {
        let rows = glyph(c).unwrap_or([0x1F; 7]);
        let x0 = x + i as i32 * 6 * scale;
        for (row, bits) in rows.iter().enumerate() {
            for col in 0..5 {
                if bits & (0x10 >> col) != 0 {
                    for dy in 0..scale {
                        for dx in 0..scale {
                            put(img, x0 + col * scale + dx, y + row as i32 * scale + dy, colour);
                        }
                    }
                }
            }
        }
    }
}

fn text_width(text: &str, scale: i32) -> i32 {
    text.chars().count() as i32 * 6 * scale - scale
}

/// A line of the given thickness (Bresenham, with a square brush).
fn line(img: &mut RgbImage, from: (i32, i32), to: (i32, i32), thickness: i32, colour: Rgb<u8>) {
    let (mut x, mut y) = from;
    let (dx, dy) = ((to.0 - x).abs(), -(to.1 - y).abs());
    let (sx, sy) = (if x < to.0 { 1 } else { -1 }, if y < to.1 { 1 } else { -1 });
    let mut err = dx + dy;
    loop {
        for bx in 0..thickness {
            for by in 0..thickness {
                put(img, x + bx - thickness / 2, y + by - thickness / 2, colour);
            }
        }
        if (x, y) == to {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

fn square(img: &mut RgbImage, centre: (i32, i32), half: i32, colour: Rgb<u8>) {
    for dy in -half..=half {
        for dx in -half..=half {
            put(img, centre.0 + dx, centre.1 + dy, colour);
        }
    }
}

/// Draws success rate (0..1) against N for each `(name, points)` series: a line through the
/// means over seeds and, where the seeds differ, a capped bar from the lowest to the highest
/// seed's rate. The x axis places the distinct N values at equal spacing (they span
/// decades); series are dodged a few pixels apart so their bars do not hide each other. The
/// last series is drawn in black and thicker (the average).
pub fn success_against_n(title: &str, series: &[(String, Vec<Point>)]) -> RgbImage {
    let mut img = RgbImage::from_pixel(WIDTH, HEIGHT, WHITE);
    let mut ns: Vec<usize> = series.iter().flat_map(|(_, p)| p.iter().map(|p| p.n)).collect();
    ns.sort_unstable();
    ns.dedup();
    let x_of = |n: usize| {
        let i = ns.iter().position(|&m| m == n).unwrap_or(0) as i32;
        let slots = (ns.len() as i32 - 1).max(1);
        LEFT + 30 + i * (RIGHT - LEFT - 60) / slots
    };
    let y_of = |rate: f64| BOTTOM - ((rate.clamp(0.0, 1.0) * f64::from(BOTTOM - TOP)) as i32);
    text(&mut img, LEFT, 15, title, 2, BLACK);
    for tick in 0..=5 {
        let rate = f64::from(tick) / 5.0;
        let y = y_of(rate);
        line(&mut img, (LEFT, y), (RIGHT, y), 1, GRID);
        let label = format!("{}", tick * 20);
        text(&mut img, LEFT - 10 - text_width(&label, 2), y - 7, &label, 2, BLACK);
    }
    line(&mut img, (LEFT, TOP), (LEFT, BOTTOM), 2, BLACK);
    line(&mut img, (LEFT, BOTTOM), (RIGHT, BOTTOM), 2, BLACK);
    text(&mut img, 8, TOP - 22, "SUCCESS %", 1, BLACK);
    for &n in &ns {
        let label = n.to_string();
        line(&mut img, (x_of(n), BOTTOM), (x_of(n), BOTTOM + 6), 2, BLACK);
        text(&mut img, x_of(n) - text_width(&label, 2) / 2, BOTTOM + 12, &label, 2, BLACK);
    }
    let axis = "N = REVERSE-NETWORK CALLS PER PLAN  (0 = RETRIEVAL ALONE)";
    text(&mut img, (LEFT + RIGHT - text_width(axis, 1)) / 2, BOTTOM + 40, axis, 1, BLACK);
    for (k, (name, points)) in series.iter().enumerate() {
        let last = k + 1 == series.len();
        let (colour, thickness) = if last { (BLACK, 4) } else { (PALETTE[k % PALETTE.len()], 2) };
        let dodge = DODGE * (2 * k as i32 - (series.len() as i32 - 1)) / 2;
        let pixels: Vec<(i32, i32)> =
            points.iter().map(|p| (x_of(p.n) + dodge, y_of(p.mean))).collect();
        for pair in pixels.windows(2) {
            line(&mut img, pair[0], pair[1], thickness, colour);
        }
        for (p, &(x, _)) in points.iter().zip(&pixels) {
            let (low, high) = (y_of(p.min), y_of(p.max));
            if low != high {
                line(&mut img, (x, low), (x, high), 1, colour);
                line(&mut img, (x - CAP, low), (x + CAP, low), 1, colour);
                line(&mut img, (x - CAP, high), (x + CAP, high), 1, colour);
            }
        }
        for &p in &pixels {
            square(&mut img, p, thickness + 1, colour);
        }
        let y = TOP + 10 + k as i32 * 24;
        line(&mut img, (RIGHT + 25, y + 7), (RIGHT + 55, y + 7), thickness, colour);
        text(&mut img, RIGHT + 65, y, name, 2, colour);
    }
    img
}

/// Draws a validation metric (e.g. the mean plan distance, lower is better) against the
/// training step for each `(name, points)` series, on linear axes from 0 to the largest
/// step and from 0 to the largest value (rounded up).
pub fn metric_against_step(
    title: &str,
    metric: &str,
    series: &[(String, Vec<(u64, f64)>)],
) -> RgbImage {
    let mut img = RgbImage::from_pixel(WIDTH, HEIGHT, WHITE);
    let points = || series.iter().flat_map(|(_, p)| p.iter().copied());
    let max_step = points().map(|(s, _)| s).max().unwrap_or(1).max(1);
    let top = points().map(|(_, v)| v).fold(0.0, f64::max);
    // Round the axis up to a multiple of a power of ten's half.
    let unit = 10f64.powf(top.max(1e-9).log10().floor()) / 2.0;
    let y_max = ((top / unit).ceil() * unit).max(unit);
    let x_of =
        |step: u64| LEFT + ((step as f64 / max_step as f64) * f64::from(RIGHT - LEFT)) as i32;
    let y_of = |v: f64| BOTTOM - ((v.clamp(0.0, y_max) / y_max) * f64::from(BOTTOM - TOP)) as i32;
    text(&mut img, LEFT, 15, title, 2, BLACK);
    for tick in 0..=5 {
        let v = y_max * f64::from(tick) / 5.0;
        let y = y_of(v);
        line(&mut img, (LEFT, y), (RIGHT, y), 1, GRID);
        let label = format!("{v:.2}");
        text(&mut img, LEFT - 10 - text_width(&label, 1), y - 3, &label, 1, BLACK);
    }
    line(&mut img, (LEFT, TOP), (LEFT, BOTTOM), 2, BLACK);
    line(&mut img, (LEFT, BOTTOM), (RIGHT, BOTTOM), 2, BLACK);
    text(&mut img, 8, TOP - 12, metric, 1, BLACK);
    for tick in 0..=4u64 {
        let step = max_step * tick / 4;
        let label = step.to_string();
        line(&mut img, (x_of(step), BOTTOM), (x_of(step), BOTTOM + 6), 2, BLACK);
        text(&mut img, x_of(step) - text_width(&label, 2) / 2, BOTTOM + 12, &label, 2, BLACK);
    }
    let axis = "REVERSE-NETWORK TRAINING STEP";
    text(&mut img, (LEFT + RIGHT - text_width(axis, 1)) / 2, BOTTOM + 40, axis, 1, BLACK);
    for (k, (name, points)) in series.iter().enumerate() {
        let colour = PALETTE[k % PALETTE.len()];
        let pixels: Vec<(i32, i32)> = points.iter().map(|&(s, v)| (x_of(s), y_of(v))).collect();
        for pair in pixels.windows(2) {
            line(&mut img, pair[0], pair[1], 2, colour);
        }
        for &p in &pixels {
            square(&mut img, p, 3, colour);
        }
        let y = TOP + 10 + k as i32 * 24;
        line(&mut img, (RIGHT + 25, y + 7), (RIGHT + 55, y + 7), 2, colour);
        text(&mut img, RIGHT + 65, y, name, 2, colour);
    }
    img
}

/// Writes the plot to `path` atomically.
pub fn save(img: &RgbImage, path: &Path) -> anyhow::Result<()> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .context("encoding the plot")?;
    super::runner::write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_font_covers_every_label_the_plot_writes() {
        for c in "0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ .%-=():/".chars() {
            assert!(glyph(c).is_some(), "no glyph for {c:?}");
        }
        // Every glyph is 5 columns wide and distinct from the others.
        let all: Vec<[u8; 7]> =
            "0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ".chars().filter_map(glyph).collect();
        for (i, g) in all.iter().enumerate() {
            assert!(g.iter().all(|&row| row < 0x20));
            assert!(!all[..i].contains(g), "glyph {i} repeats an earlier one");
        }
    }

    fn flat(rates: &[(usize, f64)]) -> Vec<Point> {
        rates.iter().map(|&(n, r)| Point { n, mean: r, min: r, max: r }).collect()
    }

    #[test]
    fn series_are_drawn_where_their_values_are() {
        let series = vec![
            ("RT".to_string(), flat(&[(0, 0.5), (1, 0.5), (10, 0.5)])),
            ("AVG1".to_string(), flat(&[(0, 1.0), (1, 1.0), (10, 1.0)])),
        ];
        let img = success_against_n("READ", &series);
        assert_eq!(img.dimensions(), (WIDTH, HEIGHT));
        // The first series is a horizontal line at 50 % in the first palette colour, between
        // the first and last N.
        let mid_x = ((x_of_first(0) + x_of_first(2)) / 2) as u32;
        assert_eq!(*img.get_pixel(mid_x, y_half() as u32), PALETTE[0]);
        // The average (last) is black at 100 %.
        assert_eq!(*img.get_pixel(mid_x, TOP as u32), BLACK);
        // Nothing of the series colour outside the plot and legend area.
        let stray = img
            .enumerate_pixels()
            .filter(|(x, y, p)| **p == PALETTE[0] && (*y as i32) > BOTTOM && (*x as i32) < RIGHT)
            .count();
        assert_eq!(stray, 0);
    }

    #[test]
    fn validation_curves_are_drawn_where_their_values_are() {
        let series = vec![("RT".to_string(), vec![(0, 1.0), (100, 0.5), (200, 0.25)])];
        let img = metric_against_step("VALIDATION", "PLAN DISTANCE", &series);
        // y axis 0..1: the point (100, 0.5) sits half-way along and half-way up.
        let (x, y) = (LEFT + (RIGHT - LEFT) / 2, BOTTOM - (BOTTOM - TOP) / 2);
        assert_eq!(*img.get_pixel(x as u32, y as u32), PALETTE[0]);
        // Nothing is drawn in the empty upper left corner of the axes.
        assert_eq!(*img.get_pixel((LEFT + 20) as u32, (TOP + 5) as u32), WHITE);
        for label in ["VALIDATION", "PLAN DISTANCE", "REVERSE-NETWORK TRAINING STEP", "0.20"] {
            assert!(label.chars().all(|c| c == ' ' || glyph(c).is_some()), "{label}");
        }
    }

    #[test]
    fn the_seed_range_is_a_bar_from_the_lowest_to_the_highest_seed() {
        // One series (no dodge): at N = 1 the seeds range from 20 % to 80 %, mean 50 %.
        let points = vec![
            Point { n: 0, mean: 0.5, min: 0.5, max: 0.5 },
            Point { n: 1, mean: 0.5, min: 0.2, max: 0.8 },
            Point { n: 10, mean: 0.5, min: 0.5, max: 0.5 },
        ];
        let img = success_against_n("READ", &[("AVG1".to_string(), points)]);
        let x = x_of_first(1);
        let y = |rate: f64| BOTTOM - (rate * f64::from(BOTTOM - TOP)) as i32;
        // The bar: black from 20 % to 80 % at x, with caps, and nothing beyond.
        for rate in [0.2, 0.3, 0.7, 0.8] {
            assert_eq!(*img.get_pixel(x as u32, y(rate) as u32), BLACK, "at {rate}");
        }
        assert_eq!(*img.get_pixel((x + CAP) as u32, y(0.8) as u32), BLACK);
        assert_ne!(*img.get_pixel(x as u32, (y(0.8) - 3) as u32), BLACK);
        assert_ne!(*img.get_pixel(x as u32, (y(0.2) + 3) as u32), BLACK);
        // No bar where the seeds agree: above the mean at N = 0 is white (or grid).
        assert_ne!(*img.get_pixel(x_of_first(0) as u32, (y(0.5) - 20) as u32), BLACK);
    }

    fn x_of_first(i: i32) -> i32 {
        LEFT + 30 + i * (RIGHT - LEFT - 60) / 2
    }

    fn y_half() -> i32 {
        BOTTOM - (BOTTOM - TOP) / 2
    }
}
