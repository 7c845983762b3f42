//! Re-creating an episode's scene from its seed, and checking it against the dataset.

use read_dataset::EpisodeView;
use read_motion::Camera;
use read_sim::{RenderConfig, Scene, render_scene};
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};

/// How each test episode's scene, re-created from its seed, is checked against the dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SceneCheck {
    /// The camera, and the re-rendered RGB-D image against the stored one.
    Render,
    /// The camera only (for datasets rendered with other settings).
    Camera,
}

impl SceneCheck {
    /// Every check, by its name.
    pub const ALL: [SceneCheck; 2] = [SceneCheck::Render, SceneCheck::Camera];

    /// The name used in reports and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            SceneCheck::Render => "render",
            SceneCheck::Camera => "camera",
        }
    }
}

impl std::fmt::Display for SceneCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for SceneCheck {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        SceneCheck::ALL
            .into_iter()
            .find(|c| c.name() == s)
            .ok_or_else(|| format!("unknown scene check `{s}` (expected `render` or `camera`)"))
    }
}

/// Whether two cameras agree to rounding (the manifest stores a camera through JSON).
pub fn same_camera(a: &Camera, b: &Camera) -> bool {
    let (ka, kb) = (a.intrinsics, b.intrinsics);
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * (1.0 + x.abs().max(y.abs()));
    ka.width == kb.width
        && ka.height == kb.height
        && [(ka.fx, kb.fx), (ka.fy, kb.fy), (ka.cx, kb.cx), (ka.cy, kb.cy)]
            .iter()
            .all(|&(x, y)| close(x, y))
        && a.world_from_camera
            .to_homogeneous()
            .iter()
            .zip(b.world_from_camera.to_homogeneous().iter())
            .all(|(&x, &y)| close(x, y))
}

/// Checks the re-created `scene` against the stored `episode` of a dataset whose camera is
/// `dataset_camera`.
pub fn check_scene(
    scene: &Scene,
    dataset_camera: &Camera,
    episode: &EpisodeView<'_>,
    check: SceneCheck,
) -> Result<()> {
    let (index, seed) = (episode.index, episode.record.seed);
    if !same_camera(&scene.camera, dataset_camera) {
        return Err(EvalError::CameraMismatch { episode: index, seed });
    }
    if check == SceneCheck::Camera {
        return Ok(());
    }
    let rendered = render_scene(scene, &RenderConfig::standard());
    let rgb_diff = rendered
        .rgb
        .iter()
        .zip(episode.rgb.iter())
        .map(|(&a, &b)| a.abs_diff(b))
        .max()
        .unwrap_or(0);
    let depth_diff = rendered
        .depth
        .iter()
        .zip(episode.depth.iter())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    // Rendering is deterministic; the slack only absorbs last-bit differences in shading.
    if rgb_diff > 1 || depth_diff > 1e-4 {
        return Err(EvalError::SceneMismatch { episode: index, seed, rgb_diff, depth_diff });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cameras_compare_to_rounding() {
        let a = read_sim::front_camera(32).unwrap();
        let mut b = a;
        assert!(same_camera(&a, &b));
        b.intrinsics.fx += 1e-12;
        assert!(same_camera(&a, &b));
        b.intrinsics.fx += 1e-3;
        assert!(!same_camera(&a, &b));
        assert!(!same_camera(&a, &read_sim::front_camera(64).unwrap()));
    }

    #[test]
    fn scene_checks_have_names() {
        for check in SceneCheck::ALL {
            assert_eq!(check.name().parse::<SceneCheck>().unwrap(), check);
            let json = serde_json::to_string(&check).unwrap();
            assert_eq!(json, format!("\"{check}\""));
        }
        assert!("pixels".parse::<SceneCheck>().unwrap_err().contains("pixels"));
    }
}
