//! The last transposed convolution of the image encoder evaluated only at the STE sample taps.

use super::*;

/// The output of a `k x k`, stride-k transposed convolution (`Unpatchify`) sampled
/// bilinearly at given full-resolution taps, without computing the full-resolution map:
/// `x [B, h, w, c]`, `weight [c, k, k, out]`, `bias [out]` -> `[B, S, out]`.
///
/// Sample `n` reads the full-resolution pixels `index[4 n..4 n + 4]` (flat over
/// `B x (h k) x (w k)`) with weights `weight[4 n..4 n + 4]`; each such pixel is one
/// `c x out` slice of the kernel applied to one input pixel. For the reverse network this
/// replaces a `[B, 64, 64, d]` map and its backward pass by `4 B S` small products.
#[derive(Debug, Clone)]
pub struct UnpatchifySample {
    /// Kernel size and stride.
    pub k: usize,
    /// Flat full-resolution pixel index of every tap.
    pub index: Vec<u32>,
    /// Bilinear weight of every tap.
    pub weight: Vec<f32>,
}

/// One tap resolved to the input pixel and the kernel position it reads.
pub(super) struct UpsampleTap {
    pixel: usize,
    kernel: usize,
    weight: f32,
}

impl UnpatchifySample {
    fn resolve(&self, b: usize, h: usize, w: usize) -> Result<Vec<UpsampleTap>> {
        let (k, full_w) = (self.k, w * self.k);
        let full = b * h * k * full_w;
        if self.index.len() != self.weight.len() || !self.index.len().is_multiple_of(4 * b.max(1)) {
            bail!("upsample-sample: {} taps for batch {b}", self.index.len());
        }
        self.index
            .iter()
            .zip(&self.weight)
            .map(|(&i, &weight)| {
                let i = i as usize;
                if i >= full {
                    bail!("upsample-sample: tap {i} outside {b} x {} x {full_w}", h * k);
                }
                let (bi, rest) = (i / (h * k * full_w), i % (h * k * full_w));
                let (row, col) = (rest / full_w, rest % full_w);
                Ok(UpsampleTap {
                    pixel: (bi * h + row / k) * w + col / k,
                    kernel: (row % k) * k + col % k,
                    weight,
                })
            })
            .collect()
    }

    fn check(
        &self,
        x: &Shape,
        weight: &Shape,
        bias: &Shape,
    ) -> Result<(usize, usize, usize, usize, usize)> {
        let (b, h, w, c) = x.dims4()?;
        let (wc, k1, k2, out) = weight.dims4()?;
        if wc != c || k1 != self.k || k2 != self.k || bias.dims() != [out] {
            bail!(
                "upsample-sample: weight {:?} / bias {:?} do not fit x {:?} with k {}",
                weight.dims(),
                bias.dims(),
                x.dims(),
                self.k
            );
        }
        Ok((b, h, w, c, out))
    }
}

impl CustomOp3 for UnpatchifySample {
    fn name(&self) -> &'static str {
        "read-unpatchify-sample"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, wt, bias) = (slice_of(s1, l1)?, slice_of(s2, l2)?, slice_of(s3, l3)?);
        let (b, h, w, c, out) = self.check(l1.shape(), l2.shape(), l3.shape())?;
        let taps = self.resolve(b, h, w)?;
        let kk = self.k * self.k;
        let mut y = vec![0f32; taps.len() / 4 * out];
        for (yr, sample) in y.chunks_exact_mut(out).zip(taps.chunks_exact(4)) {
            for tap in sample {
                let xp = &x[tap.pixel * c..(tap.pixel + 1) * c];
                for (ci, &xv) in xp.iter().enumerate() {
                    let a = xv * tap.weight;
                    let row = (ci * kk + tap.kernel) * out;
                    yr.iter_mut().zip(&wt[row..row + out]).for_each(|(y, &wv)| *y += a * wv);
                }
                yr.iter_mut().zip(bias).for_each(|(y, &bv)| *y += tap.weight * bv);
            }
        }
        Ok((CpuStorage::F32(y), Shape::from((b, taps.len() / 4 / b.max(1), out))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        weight: &Tensor,
        bias: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (b, h, w, c, out) = self.check(x.shape(), weight.shape(), bias.shape())?;
        let taps = self.resolve(b, h, w)?;
        let kk = self.k * self.k;
        let (dx, dw, db) = with_data(x, |xd| {
            with_data(weight, |wt| {
                with_data(grad, |g| {
                    let mut dx = vec![0f32; xd.len()];
                    let mut dw = vec![0f32; wt.len()];
                    let mut db = vec![0f32; out];
                    for (gr, sample) in g.chunks_exact(out).zip(taps.chunks_exact(4)) {
                        for tap in sample {
                            let xp = &xd[tap.pixel * c..(tap.pixel + 1) * c];
                            let dxp = &mut dx[tap.pixel * c..(tap.pixel + 1) * c];
                            for ci in 0..c {
                                let row = (ci * kk + tap.kernel) * out;
                                let a = xp[ci] * tap.weight;
                                let mut dot = 0f32;
                                for ((dwv, &wv), &gv) in
                                    dw[row..row + out].iter_mut().zip(&wt[row..row + out]).zip(gr)
                                {
                                    *dwv += a * gv;
                                    dot += wv * gv;
                                }
                                dxp[ci] += tap.weight * dot;
                            }
                            db.iter_mut().zip(gr).for_each(|(d, &gv)| *d += tap.weight * gv);
                        }
                    }
                    Ok((dx, dw, db))
                })
            })
        })?;
        let dev = x.device();
        Ok((
            Some(Tensor::from_vec(dx, x.shape(), dev)?),
            Some(Tensor::from_vec(dw, weight.shape(), dev)?),
            Some(Tensor::from_vec(db, bias.shape(), dev)?),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::*;
    use crate::ops::primitive;

    #[test]
    fn fused_unpatchify_sample_matches_primitive() {
        // uv partly outside [-1, 1] (border clamp), k 2 and 4, several batches.
        for (b, h, w, c, out, k, s, seed) in [
            (2usize, 3usize, 4usize, 5usize, 6usize, 2usize, 7usize, 40u64),
            (3, 4, 4, 16, 8, 4, 11, 41),
        ] {
            let uv = (random(&[b, s, 2], seed) * 0.8).unwrap();
            let (index, tap_weight) = crate::ste::sample_taps(&uv, b, h * k, w * k).unwrap();
            let op = UnpatchifySample { k, index, weight: tap_weight };
            let inputs = [
                random(&[b, h, w, c], seed + 1),
                random(&[c, k, k, out], seed + 2),
                random(&[out], seed + 3),
            ];
            compare(
                &inputs,
                |t| t[0].apply_op3(&t[1], &t[2], op.clone()).unwrap(),
                |t| {
                    let map = primitive::unpatchify(&t[0], &t[1], &t[2], k).unwrap();
                    crate::sample_bilinear(&map, &uv).unwrap()
                },
                "unpatchify-sample",
            );
        }
    }
}
