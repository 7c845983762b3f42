//! A dense layer's bias and its GELU in one pass.

use super::*;

/// `gelu(x + b)` with `b` broadcast over the rows of `x` (a dense layer's bias and its
/// activation in one pass and one graph node); the backward recomputes `x + b`.
#[derive(Debug, Clone, Copy)]
pub struct BiasGelu;

impl CustomOp2 for BiasGelu {
    fn name(&self) -> &'static str {
        "read-bias-gelu"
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
            bail!("bias + GELU: {} values do not split into rows of {c}", x.len());
        }
        let mut y = vec![0f32; x.len()];
        let rows = |(xc, yc): (&[f32], &mut [f32])| {
            let mut z = vec![0f32; c];
            for (xr, yr) in xc.chunks_exact(c).zip(yc.chunks_exact_mut(c)) {
                z.iter_mut().zip(xr.iter().zip(b)).for_each(|(z, (xv, bv))| *z = xv + bv);
                gelu_forward_block(&z, yr);
            }
        };
        if parallel(x.len()) {
            let chunk = rows_per_task(c) * c;
            x.par_chunks(chunk).zip(y.par_chunks_mut(chunk)).for_each(rows);
        } else {
            rows((x, &mut y));
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let c = b.elem_count();
        let (dx, db) = with_data(x, |xd| {
            with_data(b, |bd| {
                with_data(grad, |g| {
                    let mut dx = vec![0f32; xd.len()];
                    let rows = |((xc, gc), dc): ((&[f32], &[f32]), &mut [f32])| {
                        let mut z = vec![0f32; c];
                        for ((xr, gr), dr) in
                            xc.chunks_exact(c).zip(gc.chunks_exact(c)).zip(dc.chunks_exact_mut(c))
                        {
                            z.iter_mut()
                                .zip(xr.iter().zip(bd))
                                .for_each(|(z, (xv, bv))| *z = xv + bv);
                            gelu_backward_block(&z, gr, dr);
                        }
                    };
                    if parallel(xd.len()) {
                        let chunk = rows_per_task(c) * c;
                        xd.par_chunks(chunk)
                            .zip(g.par_chunks(chunk))
                            .zip(dx.par_chunks_mut(chunk))
                            .for_each(rows);
                    } else {
                        rows(((xd, g), &mut dx));
                    }
                    let db = column_sums(&dx, c);
                    Ok((dx, db))
                })
            })
        })?;
        Ok((
            Some(Tensor::from_vec(dx, x.shape(), x.device())?),
            Some(Tensor::from_vec(db, b.shape(), b.device())?),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::*;
    use crate::ops::primitive;

    #[test]
    fn fused_bias_gelu_matches_primitive() {
        for (rows, c, seed) in [(5usize, 3usize, 60u64), (3000, 16, 61)] {
            let inputs = [(random(&[rows, c], seed) * 2.0).unwrap(), random(&[c], seed + 1)];
            compare(
                &inputs,
                |t| t[0].apply_op2(&t[1], BiasGelu).unwrap(),
                |t| primitive::gelu(&t[0].broadcast_add(&t[1]).unwrap()).unwrap(),
                "bias + GELU",
            );
        }
    }
}
