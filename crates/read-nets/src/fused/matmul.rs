//! A matrix product whose left operand needs no gradient.

use super::*;

/// `lhs [N, K] x rhs [K, M]` for a left operand that needs no gradient (the im2col
/// columns of the input images): candle's matmul backward always computes the left
/// gradient (for the stem, a `[B 64 64, 36]` product, zero fill and add per step); this
/// op returns only `lhs^T grad`.
#[derive(Debug, Clone, Copy)]
pub struct MatMulConstLhs;

impl CustomOp2 for MatMulConstLhs {
    fn name(&self) -> &'static str {
        "read-matmul-const-lhs"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        use candle_core::backend::BackendStorage;
        let (n, k) = l1.shape().dims2()?;
        let (k2, m) = l2.shape().dims2()?;
        if k != k2 {
            bail!("matmul: lhs {:?} and rhs {:?} do not chain", l1.dims(), l2.dims());
        }
        Ok((s1.matmul(s2, (1, n, m, k), l1, l2)?, Shape::from((n, m))))
    }

    fn bwd(
        &self,
        lhs: &Tensor,
        _rhs: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        Ok((None, Some(lhs.t()?.matmul(grad)?)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::*;
    use crate::ops::matmul;
    use candle_core::Var;

    #[test]
    fn constant_lhs_matmul_matches_primitive() {
        let lhs = random(&[37, 9], 50);
        let rhs = Var::from_tensor(&random(&[9, 5], 51)).unwrap();
        let probe = random(&[37, 5], 52);
        let grad_of = |out: Tensor| {
            let grads = out.mul(&probe).unwrap().sum_all().unwrap().backward().unwrap();
            (values(&out), values(grads.get(&rhs).unwrap()))
        };
        let (fv, fg) = grad_of(lhs.apply_op2(rhs.as_tensor(), MatMulConstLhs).unwrap());
        let (pv, pg) = grad_of(lhs.matmul(rhs.as_tensor()).unwrap());
        assert_close(&fv, &pv, 1e-5, "const-lhs matmul value");
        assert_close(&fg, &pg, 1e-5, "const-lhs matmul rhs grad");
        // The wrapper only takes the fused path for a left operand without gradient.
        let tracked = Var::from_tensor(&lhs).unwrap();
        let y = matmul(tracked.as_tensor(), rhs.as_tensor()).unwrap();
        let grads = y.sum_all().unwrap().backward().unwrap();
        assert!(grads.get(&tracked).is_some(), "a variable lhs keeps its gradient");
    }
}
