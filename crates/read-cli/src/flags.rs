//! Parsers for numeric flags that say why a value is refused (clap's own message for
//! `--steps -1` is "unexpected argument"), with the limits the libraries enforce.

use std::str::FromStr;

use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use read_nets::Preset;
use read_planner::{MAX_INFERENCE_STEPS, MAX_NEIGHBOURS, Method, ReverseSolver};
use read_train::MAX_BATCH_SIZE;

/// A flag whose values are a library enum's names, each with its summary as help: the
/// library is the one definition of the names.
fn named<T>(
    all: &[T],
    name: fn(T) -> &'static str,
    summary: fn(T) -> &'static str,
) -> impl TypedValueParser<Value = T>
where
    T: FromStr + Copy + Send + Sync + 'static,
    T::Err: std::fmt::Display,
{
    let values = all.iter().map(|&v| PossibleValue::new(name(v)).help(summary(v)));
    PossibleValuesParser::new(values).try_map(|s| s.parse::<T>().map_err(|e| e.to_string()))
}

/// `--method`: read_planner's [`Method`] names.
pub fn method() -> impl TypedValueParser<Value = Method> {
    named(&Method::ALL, Method::name, Method::summary)
}

/// `--preset`: read_nets' [`Preset`] names.
pub fn preset() -> impl TypedValueParser<Value = Preset> {
    named(&Preset::ALL, Preset::name, Preset::summary)
}

/// `--solver`: read_planner's [`ReverseSolver`] names.
pub fn solver() -> impl TypedValueParser<Value = ReverseSolver> {
    named(&ReverseSolver::ALL, ReverseSolver::name, ReverseSolver::summary)
}

/// `--select`: read-train's choices of the model's weights, by name.
pub fn selection() -> impl TypedValueParser<Value = read_train::Selection> {
    use read_train::Selection;
    named(&Selection::ALL, Selection::name, Selection::summary)
}

fn whole(s: &str, min: u64, max: u64, meaning: &str) -> Result<u64, String> {
    let n: u64 = s.trim().parse().map_err(|_| {
        format!("`{s}` is not a whole number: {meaning} is a count from {min} to {max}")
    })?;
    if !(min..=max).contains(&n) {
        return Err(format!("{n} is outside {min}..={max} ({meaning})"));
    }
    Ok(n)
}

/// N, reverse-network calls per plan: 0 (retrieval alone) to [`MAX_INFERENCE_STEPS`].
pub fn inference_steps(s: &str) -> Result<usize, String> {
    whole(s, 0, MAX_INFERENCE_STEPS as u64, "N, the reverse-network calls per plan")
        .map(|n| n as usize)
}

/// The reverse process's start time, in (0.001, 1] (0.001 is the grids' end time).
pub fn start_time(s: &str) -> Result<f64, String> {
    let t: f64 = s.trim().parse().map_err(|_| format!("`{s}` is not a number"))?;
    if !(t.is_finite() && read_sde::AUTHORS_END_TIME < t && t <= 1.0) {
        return Err(format!(
            "{t} is outside (0.001, 1]: the reverse process starts after its end time 0.001 \
             and at most at 1"
        ));
    }
    Ok(t)
}

/// `--start-time`, `--decoded-start` and `--residual-decoding`, shared by the commands
/// that plan with a model: where READ's reverse process begins and what its calls read.
#[derive(Debug, Clone, clap::Args)]
pub struct ReverseStart {
    /// Begin the reverse process at this time instead of 1: the first call reads the
    /// retrieved motion as the forward process at T, so the plan keeps more of it (the
    /// grid becomes linspace(T, 0.001, N + 1)). Not the paper's Alg. 1, which starts at 1
    /// [default: the model's, 1].
    #[arg(long = "start-time", value_name = "T", value_parser = start_time)]
    pub start_time: Option<f64>,
    /// READ only: the first reverse call reads the motion VAE's decoding of the retrieved
    /// motion, Dec(Enc(MR)), instead of MR, as every input in training is a decoding. Not
    /// the paper's Alg. 1, which starts from MR.
    #[arg(long = "decoded-start")]
    pub decoded_start: bool,
}

impl ReverseStart {
    /// Sets the planner's start time and the calls' inputs, where given.
    pub fn apply(&self, planner: &mut read_planner::DiffusionPlanner) -> anyhow::Result<()> {
        use anyhow::Context;
        if let Some(t) = self.start_time {
            planner.set_start_time(t).with_context(|| format!("--start-time {t}"))?;
        }
        if self.decoded_start {
            planner.set_decoded_start(true).context("--decoded-start")?;
        }
        Ok(())
    }
}

/// K, neighbours per training motion: 1 to [`MAX_NEIGHBOURS`].
pub fn neighbours(s: &str) -> Result<usize, String> {
    whole(s, 1, MAX_NEIGHBOURS as u64, "K, the neighbours of each training motion")
        .map(|n| n as usize)
}

/// Episodes per training step: 1 to [`MAX_BATCH_SIZE`].
pub fn batch_size(s: &str) -> Result<usize, String> {
    whole(s, 1, MAX_BATCH_SIZE as u64, "the episodes per training step").map(|n| n as usize)
}

/// The most plans `--samples` draws per observation.
pub const MAX_SAMPLES: usize = 1000;

/// K, plans drawn per observation by `--samples`: 1 to [`MAX_SAMPLES`].
pub fn samples(s: &str) -> Result<usize, String> {
    whole(s, 1, MAX_SAMPLES as u64, "the plans drawn per observation").map(|n| n as usize)
}

/// Training steps: any count from 0.
pub fn training_steps(s: &str) -> Result<u64, String> {
    whole(s, 0, u64::MAX, "the number of training steps")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refusals_say_why() {
        assert_eq!(inference_steps("10"), Ok(10));
        let e = inference_steps("-1").unwrap_err();
        assert!(e.contains("not a whole number") && e.contains("0 to 10000"), "{e}");
        let e = inference_steps("1000000000").unwrap_err();
        assert!(e.contains("outside 0..=10000"), "{e}");
        assert!(batch_size("0").unwrap_err().contains("outside 1..=1024"));
        assert_eq!(training_steps("0"), Ok(0));
        assert!(samples("0").unwrap_err().contains("outside 1..=1000"));
        assert_eq!(samples("3"), Ok(3));
    }

    #[derive(clap::Parser)]
    struct Choices {
        #[arg(long, value_parser = method())]
        method: Method,
        #[arg(long, value_parser = preset())]
        preset: Preset,
        #[arg(long, value_parser = solver())]
        solver: ReverseSolver,
    }

    #[test]
    fn every_library_name_parses_to_its_value_and_nothing_else_does() {
        use clap::Parser as _;
        for m in Method::ALL {
            for p in Preset::ALL {
                for r in ReverseSolver::ALL {
                    let argv =
                        ["x", "--method", m.name(), "--preset", p.name(), "--solver", r.name()];
                    let c = Choices::try_parse_from(argv).unwrap();
                    assert_eq!((c.method, c.preset, c.solver), (m, p, r));
                }
            }
        }
        let argv = ["x", "--method", "read-x", "--preset", "tiny", "--solver", "cold-diffusion"];
        let e = Choices::try_parse_from(argv).err().unwrap().to_string();
        assert!(e.contains("read-x") && e.contains("read-o"), "{e}");
    }
}
