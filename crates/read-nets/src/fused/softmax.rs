//! Softmax over the last dimension.

use super::*;

/// Softmax over the last dimension, backward `y (g - sum(g y))`.
#[derive(Debug, Clone, Copy)]
pub struct SoftmaxLast;

pub(super) fn softmax_rows(x: &[f32], y: &mut [f32], n: usize) {
    for (xr, yr) in x.chunks(n).zip(y.chunks_mut(n)) {
        let max = xr.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
        for (a, b) in xr.iter().zip(yr.iter_mut()) {
            *b = fast_exp(a - max);
        }
        let inv = 1.0 / yr.iter().sum::<f32>();
        yr.iter_mut().for_each(|v| *v *= inv);
    }
}

pub(super) fn softmax_backward_rows(y: &[f32], g: &[f32], dx: &mut [f32], n: usize) {
    for ((yr, gr), dr) in y.chunks(n).zip(g.chunks(n)).zip(dx.chunks_mut(n)) {
        let dot: f32 = yr.iter().zip(gr).map(|(a, b)| a * b).sum();
        for ((a, b), d) in yr.iter().zip(gr).zip(dr.iter_mut()) {
            *d = a * (b - dot);
        }
    }
}

impl CustomOp1 for SoftmaxLast {
    fn name(&self) -> &'static str {
        "read-softmax-last"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = slice_of(storage, layout)?;
        let n = layout.shape().dims().last().copied().unwrap_or(1).max(1);
        let mut y = vec![0f32; x.len()];
        let chunk = rows_per_task(n) * n;
        if parallel(x.len()) {
            x.par_chunks(chunk)
                .zip(y.par_chunks_mut(chunk))
                .for_each(|(a, b)| softmax_rows(a, b, n));
        } else {
            softmax_rows(x, &mut y, n);
        }
        Ok((CpuStorage::F32(y), layout.shape().clone()))
    }

    fn bwd(&self, arg: &Tensor, res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let n = arg.dims().last().copied().unwrap_or(1).max(1);
        let dx = with_data(res, |y| {
            with_data(grad, |g| {
                let mut dx = vec![0f32; y.len()];
                let chunk = rows_per_task(n) * n;
                if parallel(y.len()) {
                    y.par_chunks(chunk)
                        .zip(g.par_chunks(chunk))
                        .zip(dx.par_chunks_mut(chunk))
                        .for_each(|((a, b), d)| softmax_backward_rows(a, b, d, n));
                } else {
                    softmax_backward_rows(y, g, &mut dx, n);
                }
                Ok(dx)
            })
        })?;
        Ok(Some(Tensor::from_vec(dx, arg.shape(), arg.device())?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::*;
    use crate::ops::primitive;
    use proptest::prelude::*;

    #[test]
    fn fused_softmax_matches_primitive() {
        for (shape, seed) in [(vec![2usize, 3, 7], 7u64), (vec![8, 4, 203, 40], 8)] {
            let inputs = [(random(&shape, seed) * 4.0).unwrap()];
            compare(
                &inputs,
                |t| t[0].apply_op1(SoftmaxLast).unwrap(),
                |t| primitive::softmax_last(&t[0]).unwrap(),
                "softmax",
            );
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn softmax_rows_are_distributions(rows in 1usize..5, n in 1usize..40, seed in 0u64..1000, scale in 0.1f64..30.0) {
            let x = (random(&[rows, n], seed) * scale).unwrap();
            let y = x.apply_op1(SoftmaxLast).unwrap().to_vec2::<f32>().unwrap();
            for row in y {
                let s: f32 = row.iter().sum();
                prop_assert!((s - 1.0).abs() < 1e-5);
                prop_assert!(row.iter().all(|v| *v >= 0.0 && v.is_finite()));
            }
        }
    }
}
