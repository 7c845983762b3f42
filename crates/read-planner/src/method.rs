//! The planning methods: READ, its two variants and the paper's Table 1 baselines.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{PlannerError, Result, invalid};

/// A planning method: the paper's three diffusion variants and the baselines of its
/// Table 1 that are built (ALGORITHMS.md section 8; [`crate::baselines`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Method {
    /// Forward process in the motion VAE's latent space, reverse in task space (the paper's method).
    #[serde(rename = "read")]
    Read,
    /// Forward and reverse both in task space.
    #[serde(rename = "read-o")]
    ReadO,
    /// Forward and reverse both in latent space (no spatially aligned image features).
    #[serde(rename = "read-l")]
    ReadL,
    /// SDEdit from the retrieved motion with a DDPM whose noise level is fitted to the
    /// retrieval gap (baseline).
    #[serde(rename = "r2-diff")]
    R2Diff,
    /// The image-conditioned network regressing the motion directly (baseline).
    #[serde(rename = "deterministic")]
    Deterministic,
    /// Noise prediction, 1000 discrete steps, ancestral sampling from noise (baseline).
    #[serde(rename = "ddpm")]
    Ddpm,
    /// Noise prediction on the continuous VP-SDE, probability-flow ODE by adaptive RKF45
    /// (baseline).
    #[serde(rename = "vpsde")]
    Vpsde,
    /// VPSDE conditioned on the retrieved motion, with classifier-free guidance (baseline).
    #[serde(rename = "vpsde-cg")]
    VpsdeCg,
    /// A BYOL image embedding and locally weighted regression over the k nearest
    /// demonstrations (baseline).
    #[serde(rename = "vinn")]
    Vinn,
    /// An energy model E(I, M) trained contrastively; the retrieved motion descends it
    /// (baseline).
    #[serde(rename = "dmo-ebm")]
    DmoEbm,
}

impl Method {
    /// All methods, in the paper's table order.
    pub const ALL: [Method; 10] = [
        Method::Read,
        Method::ReadO,
        Method::ReadL,
        Method::R2Diff,
        Method::Deterministic,
        Method::Ddpm,
        Method::Vpsde,
        Method::VpsdeCg,
        Method::Vinn,
        Method::DmoEbm,
    ];

    /// READ and its two variants.
    pub const DIFFUSION: [Method; 3] = [Method::Read, Method::ReadO, Method::ReadL];

    /// The name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Method::Read => "read",
            Method::ReadO => "read-o",
            Method::ReadL => "read-l",
            Method::R2Diff => "r2-diff",
            Method::Deterministic => "deterministic",
            Method::Ddpm => "ddpm",
            Method::Vpsde => "vpsde",
            Method::VpsdeCg => "vpsde-cg",
            Method::Vinn => "vinn",
            Method::DmoEbm => "dmo-ebm",
        }
    }

    /// What the method does, in a few words (command-line help).
    pub fn summary(self) -> &'static str {
        match self {
            Method::Read => {
                "Forward process in the VAE latent, reverse in task space (the paper's method)"
            }
            Method::ReadO => "Forward and reverse in task space",
            Method::ReadL => "Forward and reverse in the VAE latent",
            Method::R2Diff => {
                "Baseline: SDEdit from the retrieved motion (DDPM, fitted noise level)"
            }
            Method::Deterministic => {
                "Baseline: the image-conditioned network regressing the motion"
            }
            Method::Ddpm => "Baseline: 1000-step DDPM from Gaussian noise",
            Method::Vpsde => "Baseline: VP-SDE, probability-flow ODE by adaptive RKF45",
            Method::VpsdeCg => {
                "Baseline: VP-SDE conditioned on the retrieved motion, classifier-free guidance"
            }
            Method::Vinn => {
                "Baseline: BYOL image embedding, weighted mean of the k nearest demonstrations"
            }
            Method::DmoEbm => {
                "Baseline: contrastive energy model; the retrieved motion descends the energy"
            }
        }
    }

    /// Whether the method needs the motion VAE (READ and READ-L do; the others do not).
    pub fn uses_vae(self) -> bool {
        matches!(self, Method::Read | Method::ReadL)
    }

    /// Whether the method is one of the paper's baselines ([`crate::baselines`]).
    pub fn is_baseline(self) -> bool {
        !Method::DIFFUSION.contains(&self)
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Method {
    type Err = PlannerError;
    fn from_str(s: &str) -> Result<Self> {
        Method::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| {
            let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
            invalid("method", format!("unknown method `{s}` ({})", names.join(", ")))
        })
    }
}
