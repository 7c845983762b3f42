//! What `infer` prints: the motions in both frames, as JSON or CSV.

use std::fmt::Write as _;
use std::path::PathBuf;

use read_motion::{Camera, Motion, POSE_DIM};
use serde::Serialize;

use super::input::Source;

/// Names of the ten numbers of a camera-frame pose.
pub const CAMERA_FIELDS: [&str; POSE_DIM] =
    ["u", "v", "z", "r6_0", "r6_1", "r6_2", "r6_3", "r6_4", "r6_5", "grip"];
/// Names of the ten numbers of a world pose.
pub const WORLD_FIELDS: [&str; POSE_DIM] =
    ["x", "y", "z", "r6_0", "r6_1", "r6_2", "r6_3", "r6_4", "r6_5", "grip"];

/// A motion in both frames; a pose with no world counterpart (a degenerate rotation, say)
/// is `null` in `world`.
#[derive(Debug, Serialize)]
pub struct BothFrames {
    /// Camera frame, one row of [`CAMERA_FIELDS`] per pose.
    pub camera: Vec<[f64; POSE_DIM]>,
    /// World frame, one row of [`WORLD_FIELDS`] per pose.
    pub world: Vec<Option<[f64; POSE_DIM]>>,
}

impl BothFrames {
    /// The motion seen from `camera` and in the world.
    pub fn new(motion: &Motion, camera: &Camera) -> Self {
        let poses = motion.poses();
        BothFrames {
            camera: poses.iter().map(|p| p.to_array()).collect(),
            world: poses
                .iter()
                .map(|p| camera.world_from_pose(p).ok().map(|w| w.to_array()))
                .collect(),
        }
    }
}

#[derive(Debug, Serialize)]
pub struct Fields {
    pub camera: [&'static str; POSE_DIM],
    pub world: [&'static str; POSE_DIM],
}

#[derive(Debug, Serialize)]
pub struct RetrievedJson {
    pub index: usize,
    pub score: f32,
    pub database: String,
    #[serde(flatten)]
    pub motion: BothFrames,
}

#[derive(Debug, Serialize)]
pub struct TimingJson {
    pub encode_ms: f64,
    pub retrieval_ms: f64,
    pub refinement_ms: f64,
    pub total_ms: f64,
    pub network_calls: usize,
}

/// The JSON `infer` prints.
#[derive(Debug, Serialize)]
pub struct Report {
    pub model: PathBuf,
    pub method: String,
    pub inference_steps: usize,
    /// The time the reverse process starts at (1 in the paper's Alg. 1).
    pub start_time: f64,
    /// Whether READ's first call read the VAE's decoding of the retrieved motion.
    pub decoded_start: bool,
    pub input: Source,
    pub fields: Fields,
    pub motion: BothFrames,
    pub retrieved: RetrievedJson,
    pub timing: TimingJson,
    /// Every draw, with `--samples K` for K > 1 (draw 0 is `motion`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub samples: Option<Vec<SampleJson>>,
}

/// One draw of `--samples`: draw `sample`, the plan of noise seed `seed`.
#[derive(Debug, Serialize)]
pub struct SampleJson {
    pub sample: usize,
    pub seed: u64,
    #[serde(flatten)]
    pub motion: BothFrames,
}

pub fn millis(d: std::time::Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// One row per pose: the retrieved motion's, then each refined one's (`refined`, or
/// `refined_k` for draw k when there are several).
pub fn csv(retrieved: &BothFrames, refined: &[BothFrames]) -> String {
    let mut out = String::from("motion,pose");
    for f in CAMERA_FIELDS {
        out += &format!(",camera_{f}");
    }
    for f in WORLD_FIELDS {
        out += &format!(",world_{f}");
    }
    out.push('\n');
    let mut motions = vec![("retrieved".to_string(), retrieved)];
    match refined {
        [one] => motions.push(("refined".into(), one)),
        many => motions.extend(many.iter().enumerate().map(|(k, m)| (format!("refined_{k}"), m))),
    }
    for (name, motion) in motions {
        for (k, (c, w)) in motion.camera.iter().zip(&motion.world).enumerate() {
            let _ = write!(out, "{name},{k}");
            for x in c {
                let _ = write!(out, ",{x}");
            }
            match w {
                Some(w) => w.iter().for_each(|x| {
                    let _ = write!(out, ",{x}");
                }),
                None => out += &",".repeat(POSE_DIM),
            }
            out.push('\n');
        }
    }
    out
}


#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    #[test]
    fn both_frames_round_trip_through_the_camera() {
        let camera = Camera::look_at(Point3::new(1.0, 0.0, 0.5), Point3::origin(), Vector3::z(), 50.0, 8, 6)
            .unwrap();
        let world = read_motion::WorldMotion::new(vec![read_motion::WorldPose::new(
            Point3::new(0.1, 0.2, 0.3),
            nalgebra::Rotation3::identity(),
            0.25,
        )]);
        let motion = world.to_camera(&camera).unwrap();
        let frames = BothFrames::new(&motion, &camera);
        let frames_copy = |f: &BothFrames| BothFrames { camera: f.camera.clone(), world: f.world.clone() };
        let w = frames.world[0].unwrap();
        for (a, b) in w[..3].iter().zip([0.1, 0.2, 0.3]) {
            assert!((a - b).abs() < 1e-9, "{w:?}");
        }
        assert_eq!(w[9], 0.25);
        assert_eq!(frames.camera[0], motion.poses()[0].to_array());
        let text = csv(&frames, std::slice::from_ref(&frames));
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(lines[0].split(',').count(), 2 + 2 * POSE_DIM);
        assert!(lines[1].starts_with("retrieved,0,") && lines[2].starts_with("refined,0,"));
        let again = BothFrames::new(&motion, &camera);
        let text = csv(&frames, &[frames_copy(&frames), again]);
        let names: Vec<&str> = text.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
        assert_eq!(names, ["retrieved", "refined_0", "refined_1"], "draws are numbered");
    }

}
