//! The refinement loops of READ, READ-O and READ-L, written against two small traits so
//! that tests can drive them with oracles instead of trained networks.
//!
//! A [`Denoiser`] predicts the clean sample from a noisy one at a time `t` (the reverse
//! network with the image features bound in); a [`Codec`] maps motions to the VAE latent
//! and back. Each loop takes the IR-SDE, the time grid and one noise generator per row, so
//! a plan depends only on its own row's seed.

use candle_core::Tensor;
use rand_chacha::ChaCha8Rng;
use read_nets::{DecoderQueries, LatentReverseNet, MotionVae, ReverseNet, standard_normal};
use read_sde::IrSde;

use crate::error::Result;
use crate::forward::marginal;
pub use crate::planner::to_motions;

/// Predicts the clean sample of a batch `x [B, ..]` at per-row times `t [B]`.
pub trait Denoiser {
    /// The predicted clean sample, the shape of `x`.
    fn predict_clean(&self, x: &Tensor, t: &Tensor) -> Result<Tensor>;
}

/// The motion VAE's two directions: motions `[B, S, 10]` <-> latents `[B, d]`.
pub trait Codec {
    /// `Enc^M`: motions to latents.
    fn encode(&self, motions: &Tensor) -> Result<Tensor>;
    /// `Dec^M`: latents to motions.
    fn decode(&self, latents: &Tensor) -> Result<Tensor>;
}

impl Codec for MotionVae {
    fn encode(&self, motions: &Tensor) -> Result<Tensor> {
        Ok(MotionVae::encode(self, motions)?.detach())
    }

    fn decode(&self, latents: &Tensor) -> Result<Tensor> {
        Ok(MotionVae::decode(self, latents)?.detach())
    }
}

/// The VAE with its decoder's query block ([`MotionVae::decoder_queries`]) computed once:
/// it depends on the weights alone, which a plan never changes, so the refinement's
/// decodes share it.
pub struct PlanningVae<'a> {
    vae: &'a MotionVae,
    queries: DecoderQueries,
}

impl<'a> PlanningVae<'a> {
    /// The VAE with its query block computed.
    pub fn new(vae: &'a MotionVae) -> Result<Self> {
        Ok(PlanningVae { vae, queries: vae.decoder_queries()?.detach() })
    }
}

impl Codec for PlanningVae<'_> {
    fn encode(&self, motions: &Tensor) -> Result<Tensor> {
        Codec::encode(self.vae, motions)
    }

    fn decode(&self, latents: &Tensor) -> Result<Tensor> {
        Ok(self.vae.decode_from(&self.queries, latents)?.detach())
    }
}

/// The task-space reverse network with a batch's image feature map bound in.
pub struct TaskSpaceReverse<'a> {
    /// The network.
    pub network: &'a ReverseNet,
    /// The batch's feature map, `[B, H, W, C]`.
    pub features: &'a Tensor,
}

// Planning detaches every network output: the trained weights are variables, so without
// it each step's result would keep the autograd graph of all the steps before it alive (a
// 1000-step DDPM plan on the small preset grew past 24 GB).
impl Denoiser for TaskSpaceReverse<'_> {
    fn predict_clean(&self, x: &Tensor, t: &Tensor) -> Result<Tensor> {
        Ok(self.network.forward_with_features(self.features, x, t)?.detach())
    }
}

/// READ-L's latent reverse network with a batch's image tokens bound in.
pub struct LatentReverse<'a> {
    /// The network.
    pub network: &'a LatentReverseNet,
    /// The batch's pooled image tokens.
    pub tokens: &'a Tensor,
}

impl Denoiser for LatentReverse<'_> {
    fn predict_clean(&self, z: &Tensor, t: &Tensor) -> Result<Tensor> {
        Ok(self.network.forward_with_tokens(self.tokens, z, t)?.detach())
    }
}

/// What READ's first reverse call reads. Used only with a codec.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum FirstInput {
    /// The retrieved motion `MR` itself (Alg. 1).
    #[default]
    Retrieved,
    /// Its decoding `Dec(Enc(MR))`, so that every call's input is a decoding as in
    /// training (a departure: [`crate::PlannerConfig::decoded_start`]).
    Decoded,
}

/// Alg. 1 (READ, and READ-O with the cold-diffusion solver): predict the clean motion,
/// re-noise it to the next grid time, predict again. With a `codec` (READ) the re-noising
/// runs in the VAE latent towards `Enc(MR)` and is decoded; without one (READ-O) it runs in
/// task space towards `MR`. The first call reads `MR` (Alg. 1), or with
/// [`FirstInput::Decoded`] and a codec its decoding `Dec(Enc(MR))`. Returns the last
/// prediction; the denoiser is called once per grid step, at `times[0..N]`.
pub fn cold_diffusion(
    denoiser: &dyn Denoiser,
    codec: Option<&dyn Codec>,
    sde: &IrSde,
    mr: &Tensor,
    times: &[f64],
    first: FirstInput,
    rngs: &mut [ChaCha8Rng],
) -> Result<Tensor> {
    let b = mr.dim(0)?;
    let n = times.len() - 1;
    let zr = codec.map(|codec| codec.encode(mr)).transpose()?;
    let mut x = match (codec, &zr) {
        (Some(codec), Some(zr)) if first == FirstInput::Decoded => codec.decode(zr)?,
        _ => mr.clone(),
    };
    let mut predicted = mr.clone();
    for i in 0..n {
        let (_, t) = times_tensor(times[i], b, mr)?;
        predicted = denoiser.predict_clean(&x, &t)?;
        if i + 1 == n {
            break;
        }
        let (t_next, _) = times_tensor(times[i + 1], b, mr)?;
        x = match (codec, &zr) {
            (Some(codec), Some(zr)) => {
                let z0 = codec.encode(&predicted)?;
                let noise = row_noise(rngs, &z0.dims()[1..], mr)?;
                codec.decode(&marginal(sde, &z0, zr, &t_next, &noise)?)?
            }
            _ => {
                let noise = row_noise(rngs, &predicted.dims()[1..], mr)?;
                marginal(sde, &predicted, mr, &t_next, &noise)?
            }
        };
    }
    Ok(predicted)
}

/// Euler-Maruyama on the reverse IR-SDE towards `retrieved` (READ-O in task space, READ-L
/// in the latent), from `start` at `times[0]`, with the score implied by the denoiser's
/// clean prediction. The last step adds no noise (it returns the transition's mean, the
/// usual final denoising).
pub fn euler_maruyama(
    denoiser: &dyn Denoiser,
    sde: &IrSde,
    start: &Tensor,
    retrieved: &Tensor,
    times: &[f64],
    rngs: &mut [ChaCha8Rng],
) -> Result<Tensor> {
    let b = start.dim(0)?;
    let mut x = start.clone();
    let n = times.len() - 1;
    for i in 0..n {
        let (_, t) = times_tensor(times[i], b, start)?;
        let predicted = denoiser.predict_clean(&x, &t)?;
        let noise = if i + 1 == n { StepNoise::Zero } else { StepNoise::Fresh(&mut *rngs) };
        x = euler_maruyama_step(sde, &x, &predicted, retrieved, (times[i], times[i + 1]), noise)?;
    }
    Ok(x)
}

/// READ-L: Euler-Maruyama in the VAE latent from `Enc(MR)`, decoded at the end.
pub fn latent_euler_maruyama(
    denoiser: &dyn Denoiser,
    codec: &dyn Codec,
    sde: &IrSde,
    mr: &Tensor,
    times: &[f64],
    rngs: &mut [ChaCha8Rng],
) -> Result<Tensor> {
    let zr = codec.encode(mr)?;
    codec.decode(&euler_maruyama(denoiser, sde, &zr, &zr, times, rngs)?)
}

/// The noise of one Euler-Maruyama step.
enum StepNoise<'a> {
    /// Fresh standard normal noise, row `r` from generator `r`.
    Fresh(&'a mut [ChaCha8Rng]),
    /// None: the last step returns the mean of the transition.
    Zero,
}

/// One Euler-Maruyama step of the reverse SDE from `times.0` to `times.1` for every row,
/// on host values, with the score implied by the predicted clean sample
/// (`IrSde::score_from_clean`).
fn euler_maruyama_step(
    sde: &IrSde,
    x: &Tensor,
    predicted: &Tensor,
    retrieved: &Tensor,
    times: (f64, f64),
    noise: StepNoise<'_>,
) -> Result<Tensor> {
    let (t, t_next) = times;
    let host = |v: &Tensor| -> Result<Vec<f64>> {
        Ok(v.flatten_all()?.to_vec1::<f32>()?.into_iter().map(f64::from).collect())
    };
    let (mut xs, ps, rs) = (host(x)?, host(predicted)?, host(retrieved)?);
    let noise = match noise {
        StepNoise::Fresh(rngs) => host(&row_noise(rngs, &x.dims()[1..], x)?)?,
        StepNoise::Zero => vec![0.0; xs.len()],
    };
    let mut score = vec![0.0; xs.len()];
    let rows = x.dim(0)?;
    let row = xs.len() / rows.max(1);
    for r in 0..rows {
        let span = r * row..(r + 1) * row;
        sde.score_from_clean(
            t,
            &xs[span.clone()],
            &ps[span.clone()],
            &rs[span.clone()],
            &mut score[span.clone()],
        )?;
        sde.reverse_step(
            t,
            t_next,
            &mut xs[span.clone()],
            &rs[span.clone()],
            &score[span.clone()],
            &noise[span],
        )?;
    }
    let values: Vec<f32> = xs.into_iter().map(|v| v as f32).collect();
    Ok(Tensor::from_vec(values, x.dims(), x.device())?)
}

/// Per-row standard normal noise of shape `[B, rest..]`, each row from its own generator,
/// on the device of `like`.
pub fn row_noise(rngs: &mut [ChaCha8Rng], rest: &[usize], like: &Tensor) -> Result<Tensor> {
    let rows = rngs
        .iter_mut()
        .map(|rng| Ok(standard_normal(rest, rng, like.device())?.unsqueeze(0)?))
        .collect::<Result<Vec<_>>>()?;
    Ok(Tensor::cat(&rows, 0)?)
}

/// The time `t` for each of `b` rows, as host values and as a `[B]` tensor.
fn times_tensor(t: f64, b: usize, like: &Tensor) -> Result<(Vec<f32>, Tensor)> {
    let values = vec![t as f32; b];
    let tensor = Tensor::new(values.as_slice(), like.device())?;
    Ok((values, tensor))
}

#[cfg(test)]
mod tests {
    use std::cell::RefCell;

    use candle_core::Device;
    use rand::SeedableRng;
    use read_sde::{IrSdeConfig, TimeGrid};

    use super::*;

    /// Predicts the same clean sample whatever it is given, and records the times it was
    /// called at.
    struct Oracle {
        clean: Tensor,
        calls: RefCell<Vec<Vec<f32>>>,
    }

    impl Oracle {
        fn new(clean: Tensor) -> Self {
            Oracle { clean, calls: RefCell::new(Vec::new()) }
        }
    }

    impl Denoiser for Oracle {
        fn predict_clean(&self, x: &Tensor, t: &Tensor) -> Result<Tensor> {
            assert_eq!(x.dims(), self.clean.dims(), "the loop changed the sample's shape");
            self.calls.borrow_mut().push(t.to_vec1::<f32>()?);
            Ok(self.clean.clone())
        }
    }

    /// A linear codec: `[B, S, 10]` -> `[B, 2]` (the means of the first and last five
    /// values of every pose), decoded by spreading the two means back.
    struct Means;

    impl Codec for Means {
        fn encode(&self, motions: &Tensor) -> Result<Tensor> {
            let (b, s, d) = motions.dims3()?;
            let halves = motions.reshape((b, s, 2, d / 2))?.mean(3)?.mean(1)?;
            Ok(halves)
        }

        fn decode(&self, latents: &Tensor) -> Result<Tensor> {
            let b = latents.dim(0)?;
            Ok(latents.reshape((b, 1, 2, 1))?.repeat((1, 8, 1, 5))?.reshape((b, 8, 10))?)
        }
    }

    fn sde() -> IrSde {
        IrSde::new(IrSdeConfig::paper()).unwrap()
    }

    fn rngs(b: usize) -> Vec<ChaCha8Rng> {
        (0..b as u64).map(ChaCha8Rng::seed_from_u64).collect()
    }

    fn motions(b: usize, seed: u64) -> Tensor {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        standard_normal((b, 8, 10), &mut rng, &Device::Cpu).unwrap()
    }

    fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar().unwrap()
    }

    #[test]
    fn a_perfect_clean_predictor_returns_the_truth_in_cold_diffusion() {
        let (truth, mr) = (motions(3, 1), motions(3, 2));
        let times = TimeGrid::authors().times(5).unwrap();
        for codec in [None, Some(&Means as &dyn Codec)] {
            for first in [FirstInput::Retrieved, FirstInput::Decoded] {
                let oracle = Oracle::new(truth.clone());
                let out = cold_diffusion(&oracle, codec, &sde(), &mr, &times, first, &mut rngs(3));
                assert_eq!(max_abs_diff(&out.unwrap(), &truth), 0.0);
            }
        }
    }

    #[test]
    fn a_perfect_clean_predictor_returns_the_truth_in_euler_maruyama() {
        // The exact score of a point mass pulls every path onto it as the grid gets finer;
        // the last step is noise-free, so what is left is the O(dt) discretisation error.
        let (truth, mr) = (motions(3, 3), motions(3, 4));
        let times = TimeGrid::Uniform.times(200).unwrap();
        let oracle = Oracle::new(truth.clone());
        let out = euler_maruyama(&oracle, &sde(), &mr, &mr, &times, &mut rngs(3)).unwrap();
        assert!(max_abs_diff(&out, &truth) < 0.05, "{}", max_abs_diff(&out, &truth));

        // In READ-L's latent: the truth is a motion the codec can represent exactly.
        let truth = Means.decode(&Means.encode(&truth).unwrap()).unwrap();
        let oracle = Oracle::new(Means.encode(&truth).unwrap());
        let out =
            latent_euler_maruyama(&oracle, &Means, &sde(), &mr, &times, &mut rngs(3)).unwrap();
        assert!(max_abs_diff(&out, &truth) < 0.05, "{}", max_abs_diff(&out, &truth));
    }

    /// Records every input it is given and predicts it back.
    #[derive(Default)]
    struct Echo {
        inputs: RefCell<Vec<Tensor>>,
    }

    impl Denoiser for Echo {
        fn predict_clean(&self, x: &Tensor, _t: &Tensor) -> Result<Tensor> {
            self.inputs.borrow_mut().push(x.clone());
            Ok(x.clone())
        }
    }

    #[test]
    fn a_decoded_start_gives_the_first_call_the_decoding_of_the_retrieved_motion() {
        let mr = motions(2, 7);
        let times = TimeGrid::authors().times(3).unwrap();
        let decoded = Means.decode(&Means.encode(&mr).unwrap()).unwrap();
        assert!(max_abs_diff(&mr, &decoded) > 0.1, "the codec must change MR");
        for (first, expected) in [(FirstInput::Retrieved, &mr), (FirstInput::Decoded, &decoded)] {
            let echo = Echo::default();
            let sde = sde();
            cold_diffusion(&echo, Some(&Means), &sde, &mr, &times, first, &mut rngs(2)).unwrap();
            let inputs = echo.inputs.borrow();
            assert_eq!(inputs.len(), 3, "one call per step");
            assert_eq!(max_abs_diff(&inputs[0], expected), 0.0, "{first:?}");
        }
        // Without a codec (READ-O) there is no decoding to start from: MR either way.
        let echo = Echo::default();
        let first = FirstInput::Decoded;
        cold_diffusion(&echo, None, &sde(), &mr, &times, first, &mut rngs(2)).unwrap();
        assert_eq!(max_abs_diff(&echo.inputs.borrow()[0], &mr), 0.0);
    }

    /// One refinement loop run with an oracle denoiser.
    type LoopOf<'a> = dyn Fn(&Oracle) -> Result<Tensor> + 'a;

    #[test]
    fn the_denoiser_is_called_once_per_step_at_the_grid_times() {
        let (truth, mr) = (motions(2, 5), motions(2, 6));
        for steps in [1, 2, 7] {
            let times = TimeGrid::authors().times(steps).unwrap();
            let expected: Vec<Vec<f32>> =
                times[..steps].iter().map(|&t| vec![t as f32; 2]).collect();
            let run: [&LoopOf<'_>; 4] = [
                &|o| {
                    cold_diffusion(
                        o,
                        None,
                        &sde(),
                        &mr,
                        &times,
                        FirstInput::Retrieved,
                        &mut rngs(2),
                    )
                },
                &|o| {
                    let first = FirstInput::Retrieved;
                    cold_diffusion(o, Some(&Means), &sde(), &mr, &times, first, &mut rngs(2))
                },
                &|o| euler_maruyama(o, &sde(), &mr, &mr, &times, &mut rngs(2)),
                &|o| {
                    let oracle = Oracle::new(Means.encode(&truth)?);
                    let out =
                        latent_euler_maruyama(&oracle, &Means, &sde(), &mr, &times, &mut rngs(2));
                    o.calls.borrow_mut().extend(oracle.calls.take());
                    out
                },
            ];
            for (loop_index, run) in run.iter().enumerate() {
                let oracle = Oracle::new(truth.clone());
                run(&oracle).unwrap();
                assert_eq!(*oracle.calls.borrow(), expected, "loop {loop_index}, N = {steps}");
            }
        }
    }

    /// The posterior mean `E[x0 | x(t)]` of Gaussian data `x0 ~ N(m, s^2)` under the IR-SDE
    /// towards `retrieved`: an MSE-trained network's ideal output, whose implied score is
    /// the exact score of the marginal.
    struct GaussianPosteriorMean {
        sde: IrSde,
        m: f64,
        s: f64,
        retrieved: f64,
    }

    impl Denoiser for GaussianPosteriorMean {
        fn predict_clean(&self, x: &Tensor, t: &Tensor) -> Result<Tensor> {
            let t = f64::from(t.to_vec1::<f32>()?[0]);
            let a = self.sde.mean_coefficient(t);
            let (s2, m) = (self.s * self.s, self.m);
            let mean_t = self.retrieved + (m - self.retrieved) * a;
            let var_t = a * a * s2 + self.sde.variance(t);
            let xs = x.flatten_all()?.to_vec1::<f32>()?;
            let clean: Vec<f32> =
                xs.iter().map(|&x| (m + a * s2 / var_t * (f64::from(x) - mean_t)) as f32).collect();
            Ok(Tensor::from_vec(clean, x.dims(), x.device())?)
        }
    }

    #[test]
    fn euler_maruyama_with_the_exact_gaussian_score_recovers_mean_and_variance() {
        let (m, s, retrieved) = (0.7, 0.3, -0.5);
        let sde = sde();
        // 20 rows (one generator each) of 1000 independent coordinates: 20 000 paths.
        let (rows, width) = (20, 1000);
        let paths = rows * width;
        // Start from the marginal at t = 1 (READ-O starts from MR itself, the marginal's
        // centre; here the start is drawn so the law of the end can be compared).
        let a = sde.mean_coefficient(1.0);
        let (mean1, var1) = (retrieved + (m - retrieved) * a, a * a * s * s + sde.variance(1.0));
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let start = standard_normal((rows, width), &mut rng, &Device::Cpu).unwrap();
        let start = start.affine(var1.sqrt(), mean1).unwrap();
        let retrieved_t = Tensor::full(retrieved as f32, (rows, width), &Device::Cpu).unwrap();
        let oracle = GaussianPosteriorMean { sde, m, s, retrieved };
        let times = TimeGrid::Uniform.times(400).unwrap();
        let out = euler_maruyama(&oracle, &sde, &start, &retrieved_t, &times, &mut rngs(rows))
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let n = paths as f64;
        let mean = out.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
        let var = out.iter().map(|&x| (f64::from(x) - mean).powi(2)).sum::<f64>() / (n - 1.0);
        // Five standard errors plus the O(dt) bias of the scheme (read-sde's tolerances).
        assert!((mean - m).abs() < 5.0 * s / n.sqrt() + 5e-3, "mean {mean} vs {m}");
        let var_tolerance = 5.0 * s * s * (2.0 / n).sqrt() + 5e-3;
        assert!((var - s * s).abs() < var_tolerance, "variance {var} vs {}", s * s);
    }
}
