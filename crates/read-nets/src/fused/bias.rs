//! Bias addition with a contiguous bias-gradient reduction.

use super::*;

/// `x + b` with `b` broadcast over the rows of `x` (last dimension = `b`'s length). The
/// bias gradient is a contiguous column sum (candle's strided reduction over the leading
/// dimension is slow).
#[derive(Debug, Clone, Copy)]
pub struct BiasAdd;

impl CustomOp2 for BiasAdd {
    fn name(&self) -> &'static str {
        "read-bias-add"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, b) = (slice_of(s1, l1)?, slice_of(s2, l2)?);
        let c = b.len();
        if c == 0 || x.len() % c != 0 {
            bail!("bias add: {} values do not split into rows of {c}", x.len());
        }
        // The sums are written in one pass (a copy of `x`, or zeroing, first would be two).
        let y = if parallel(x.len()) {
            let mut y = vec![0f32; x.len()];
            let add = |(out, row): (&mut [f32], &[f32])| {
                out.iter_mut().zip(row).zip(b).for_each(|((o, v), bv)| *o = v + bv)
            };
            let rows = y.par_chunks_mut(c).zip(x.par_chunks(c));
            rows.with_min_len(PARALLEL_MIN / c + 1).for_each(add);
            y
        } else {
            let mut y = Vec::with_capacity(x.len());
            for row in x.chunks(c) {
                y.extend(row.iter().zip(b).map(|(v, bv)| v + bv));
            }
            y
        };
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        _x: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let db = with_data(grad, |g| Ok(column_sums(g, b.elem_count())))?;
        Ok((Some(grad.clone()), Some(Tensor::from_vec(db, b.shape(), b.device())?)))
    }
}

/// Sums of the columns of a row-major `[rows, c]` slice (contiguous row additions).
pub(super) fn column_sums(g: &[f32], c: usize) -> Vec<f32> {
    let sum_rows = |rows: &[f32]| {
        let mut acc = vec![0f32; c];
        for row in rows.chunks(c) {
            acc.iter_mut().zip(row).for_each(|(a, v)| *a += v);
        }
        acc
    };
    if g.len() >= PARALLEL_MIN {
        // Partial sums over fixed chunks, added in order: the same bits on any pool.
        let chunk = rows_per_task(c) * c;
        if multithreaded() {
            add_in_order(g.par_chunks(chunk).map(sum_rows).collect::<Vec<_>>(), c)
        } else {
            add_in_order(g.chunks(chunk).map(sum_rows), c)
        }
    } else {
        sum_rows(g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::*;

    #[test]
    fn fused_bias_add_matches_primitive() {
        for (rows, c, seed) in [(5usize, 3usize, 14u64), (3000, 16, 15)] {
            let inputs = [random(&[rows, c], seed), random(&[c], seed + 1)];
            compare(
                &inputs,
                |t| t[0].apply_op2(&t[1], BiasAdd).unwrap(),
                |t| t[0].broadcast_add(&t[1]).unwrap(),
                "bias",
            );
        }
    }
}
