//! The task-space loss that READ, READ-O and the task-space baselines share.

use candle_core::Tensor;
use read_nets::PoseKey;

use crate::error::{PlannerError, Result};

/// READ's training loss: the sum over the pose keys (uv, z, rot, grip) of each key's MSE.
pub fn pose_loss(predicted: &Tensor, target: &Tensor) -> Result<Tensor> {
    let mut total: Option<Tensor> = None;
    for key in PoseKey::ALL {
        let r = key.range();
        let term = (predicted.narrow(2, r.start, r.len())?
            - target.narrow(2, r.start, r.len())?)?
        .sqr()?
        .mean_all()?;
        total = Some(match total {
            Some(t) => (t + term)?,
            None => term,
        });
    }
    total.ok_or_else(|| PlannerError::InvalidData("no pose keys".into()))
}
