//! Warnings about inputs that are valid but probably not what the user meant: data from
//! another task or camera than the model was trained on, and depth images whose values a
//! millimetre image of a table-top scene cannot have.

use read_motion::Camera;
use read_planner::ModelInput;

use crate::output::note;

/// Warns when `task` or `camera` (of the data `what` names) differ from the model's
/// training data. A model saved without its input recorded says neither, so nothing is said.
pub fn other_data(
    training: Option<&ModelInput>,
    task: &str,
    camera: &Camera,
    what: &str,
) -> anyhow::Result<()> {
    let Some(trained) = training else { return Ok(()) };
    if trained.task != task {
        note!(
            "warning: {what} is task `{task}`, but the model was trained on `{}`: plans will follow \
             the training task's demonstrations",
            trained.task
        )?;
    }
    if !same_camera(&trained.camera, camera) {
        note!(
            "warning: {what} was taken with another camera than the model's training data \
             (intrinsics or pose differ): the planned poses are in the training camera's frame"
        )?;
    }
    Ok(())
}

/// Cameras equal up to rounding in their JSON round trip.
fn same_camera(a: &Camera, b: &Camera) -> bool {
    let (ka, kb) = (&a.intrinsics, &b.intrinsics);
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-6 * x.abs().max(y.abs()).max(1.0);
    (ka.width, ka.height) == (kb.width, kb.height)
        && [(ka.fx, kb.fx), (ka.fy, kb.fy), (ka.cx, kb.cx), (ka.cy, kb.cy)]
            .iter()
            .all(|&(x, y)| close(x, y))
        && (a.world_from_camera.to_homogeneous() - b.world_from_camera.to_homogeneous()).abs().max()
            <= 1e-6
}

/// Below this share of pixels with a reading, a depth image is "almost all zero".
const MIN_VALID_SHARE: f64 = 0.05;
/// A table-top scene seen by a camera lies between a few centimetres and some metres away.
const PLAUSIBLE_METRES: std::ops::RangeInclusive<f32> = 0.05..=20.0;

/// Why a depth map (metres, 0 = no reading) read from a millimetre PNG looks wrong, or
/// `None` when it looks like a table-top scene.
pub fn implausible_depth(metres: &[f32]) -> Option<String> {
    let mut valid: Vec<f32> = metres.iter().copied().filter(|&d| d > 0.0).collect();
    let share = valid.len() as f64 / metres.len().max(1) as f64;
    if share < MIN_VALID_SHARE {
        return Some(format!(
            "only {:.1}% of its pixels hold a reading (0 means none): is it the right image?",
            100.0 * share
        ));
    }
    valid.sort_by(f32::total_cmp);
    let median = valid[valid.len() / 2];
    if median < *PLAUSIBLE_METRES.start() {
        return Some(format!(
            "its median depth is {:.1} mm; the values look like metres (or centimetres), but the \
             PNG must hold millimetres",
            median * 1000.0
        ));
    }
    if median > *PLAUSIBLE_METRES.end() {
        return Some(format!(
            "its median depth is {median:.1} m, farther than a table-top scene; the PNG must \
             hold millimetres"
        ));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_in_the_wrong_unit_or_empty_is_noticed() {
        // A scene 0.8 to 1.5 m away, in millimetres as the PNG holds it.
        let good: Vec<f32> = (0..100).map(|i| 0.8 + 0.007 * i as f32).collect();
        assert_eq!(implausible_depth(&good), None);
        // The same scene stored in metres: PNG values 0-2, read as 0-2 mm.
        let metres: Vec<f32> = good.iter().map(|d| d.round() / 1000.0).collect();
        let why = implausible_depth(&metres).unwrap();
        assert!(why.contains("look like metres"), "{why}");
        let zeros = vec![0.0; 100];
        assert!(implausible_depth(&zeros).unwrap().contains("0.0% of its pixels"));
        let far: Vec<f32> = good.iter().map(|d| d * 100.0).collect();
        assert!(implausible_depth(&far).unwrap().contains("farther"));
    }
}
