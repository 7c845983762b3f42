//! Parsers for numeric flags that say why a value is refused (clap's own message for
//! `--steps -1` is "unexpected argument"), with the limits the libraries enforce.

use read_planner::{MAX_BATCH_SIZE, MAX_INFERENCE_STEPS, MAX_NEIGHBOURS};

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

/// K, neighbours per training motion: 1 to [`MAX_NEIGHBOURS`].
pub fn neighbours(s: &str) -> Result<usize, String> {
    whole(s, 1, MAX_NEIGHBOURS as u64, "K, the neighbours of each training motion")
        .map(|n| n as usize)
}

/// Episodes per training step: 1 to [`MAX_BATCH_SIZE`].
pub fn batch_size(s: &str) -> Result<usize, String> {
    whole(s, 1, MAX_BATCH_SIZE as u64, "the episodes per training step").map(|n| n as usize)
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
    }
}
