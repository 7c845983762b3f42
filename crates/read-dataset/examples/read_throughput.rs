//! How fast the reader hands out episodes: the Rust side of the Python-against-Rust
//! reading comparison in docs/performance.md (`crates/read-py/bench/read_throughput.py` is
//! the Python side, doing the same with `read_rs.Dataset`).
//!
//! ```text
//! cargo run --release -p read-dataset --example read_throughput -- DATASET_DIR [REPEATS]
//! ```
//!
//! Two passes over every episode, each timed `REPEATS` times (median reported): `access`
//! takes each episode's views (no byte touched), `copy` copies the four arrays into owned
//! arrays, as a batch loader does.

use std::time::Instant;

use read_dataset::Dataset;

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = args.next().ok_or("usage: read_throughput DATASET_DIR [REPEATS]")?;
    let repeats: usize = args.next().map_or(Ok(21), |s| s.parse())?;
    let dataset = Dataset::open(&dir)?;
    let n = dataset.len();
    let mut access = Vec::new();
    let mut copy = Vec::new();
    let mut checksum = 0.0f64;
    for _ in 0..repeats {
        let started = Instant::now();
        for i in 0..n {
            let view = dataset.episode(i)?;
            checksum += view.depth.len() as f64;
        }
        access.push(started.elapsed().as_secs_f64());
        let started = Instant::now();
        for i in 0..n {
            let view = dataset.episode(i)?;
            let (rgb, depth) = (view.rgb.to_owned(), view.depth.to_owned());
            let (motion, world) = (view.motion.to_owned(), view.motion_world.to_owned());
            checksum += f64::from(rgb[[0, 0, 0]]) + f64::from(depth[[0, 0]]);
            checksum += f64::from(motion[[0, 0]]) + f64::from(world[[0, 0]]);
        }
        copy.push(started.elapsed().as_secs_f64());
    }
    let bytes = read_dataset::episode_bytes(&dataset.header()) as f64;
    let (a, c) = (median(access), median(copy));
    println!(
        "{n} episodes of {} bytes, {repeats} repeats (checksum {checksum:.0})",
        bytes as usize
    );
    println!("access: {:.3} us/episode ({:.0} episodes/s)", a / n as f64 * 1e6, n as f64 / a);
    println!(
        "copy:   {:.3} us/episode ({:.0} episodes/s, {:.2} GB/s)",
        c / n as f64 * 1e6,
        n as f64 / c,
        bytes * n as f64 / c / 1e9
    );
    Ok(())
}
