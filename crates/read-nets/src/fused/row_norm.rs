//! Row normalisation: layer norm and `GroupNorm(1, C)` in one kernel.

use super::*;

/// Normalises rows of length `row_len` (mean 0, variance 1, biased) and applies a
/// per-channel affine map, channel = flat index mod `channels`. Layer norm is
/// `row_len == channels`; `GroupNorm(1, C)` on channels-last maps is `row_len = H W C`.
#[derive(Debug, Clone, Copy)]
pub struct RowNorm {
    /// Values per normalised row.
    pub row_len: usize,
    /// Length of the weight and bias vectors.
    pub channels: usize,
    /// Added to the variance.
    pub eps: f32,
}

/// Sum with eight independent accumulators (vectorisable, unlike a sequential sum).
#[inline(always)]
pub(super) fn lane_sum(x: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut acc = [0f32; 8];
    let chunks = x.chunks_exact(8);
    let tail: f32 = chunks.remainder().iter().map(|&v| f(v)).sum();
    for chunk in chunks {
        for l in 0..8 {
            acc[l] += f(chunk[l]);
        }
    }
    acc.iter().sum::<f32>() + tail
}

impl RowNorm {
    fn stats(&self, row: &[f32]) -> (f32, f32) {
        let n = row.len() as f32;
        let mean = lane_sum(row, |v| v) / n;
        let var = lane_sum(row, |v| (v - mean) * (v - mean)) / n;
        (mean, 1.0 / (var + self.eps).sqrt())
    }

    fn forward_rows(&self, x: &[f32], w: &[f32], b: &[f32], y: &mut [f32]) {
        let c = self.channels;
        let (w, b) = (&w[..c], &b[..c]);
        for (xr, yr) in x.chunks(self.row_len).zip(y.chunks_mut(self.row_len)) {
            let (mean, rstd) = self.stats(xr);
            // Rows are whole multiples of the channel count: one pass per pixel.
            for (xc, yc) in xr.chunks_exact(c).zip(yr.chunks_exact_mut(c)) {
                for ch in 0..c {
                    yc[ch] = (xc[ch] - mean) * rstd * w[ch] + b[ch];
                }
            }
        }
    }

    /// Returns dx and accumulates dw, db for a block of rows.
    fn backward_rows(
        &self,
        x: &[f32],
        w: &[f32],
        dy: &[f32],
        dx: &mut [f32],
        dw: &mut [f32],
        db: &mut [f32],
    ) {
        let c = self.channels;
        let n = self.row_len as f32;
        let (w, dw, db) = (&w[..c], &mut dw[..c], &mut db[..c]);
        // Per-channel partial sums of g w and g w xhat (vectorisable across channels).
        let (mut acc_g, mut acc_gx) = (vec![0f32; c], vec![0f32; c]);
        for ((xr, dyr), dxr) in
            x.chunks(self.row_len).zip(dy.chunks(self.row_len)).zip(dx.chunks_mut(self.row_len))
        {
            let (mean, rstd) = self.stats(xr);
            acc_g.fill(0.0);
            acc_gx.fill(0.0);
            for (xc, gc) in xr.chunks_exact(c).zip(dyr.chunks_exact(c)) {
                for ch in 0..c {
                    let xhat = (xc[ch] - mean) * rstd;
                    let gh = gc[ch] * w[ch];
                    acc_g[ch] += gh;
                    acc_gx[ch] += gh * xhat;
                    dw[ch] += gc[ch] * xhat;
                    db[ch] += gc[ch];
                }
            }
            let mg = lane_sum(&acc_g, |v| v) / n;
            let mgx = lane_sum(&acc_gx, |v| v) / n;
            for ((xc, gc), dc) in
                xr.chunks_exact(c).zip(dyr.chunks_exact(c)).zip(dxr.chunks_exact_mut(c))
            {
                for ch in 0..c {
                    let xhat = (xc[ch] - mean) * rstd;
                    dc[ch] = rstd * (gc[ch] * w[ch] - mg - xhat * mgx);
                }
            }
        }
    }
}

impl CustomOp3 for RowNorm {
    fn name(&self) -> &'static str {
        "read-row-norm"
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
        let (x, w, b) = (slice_of(s1, l1)?, slice_of(s2, l2)?, slice_of(s3, l3)?);
        let c = self.channels;
        if c == 0
            || !self.row_len.is_multiple_of(c)
            || !x.len().is_multiple_of(self.row_len)
            || w.len() != c
            || b.len() != c
        {
            bail!(
                "row norm: {} values, rows of {}, {c} channels, weight {} / bias {}",
                x.len(),
                self.row_len,
                w.len(),
                b.len()
            );
        }
        let mut y = vec![0f32; x.len()];
        let chunk = rows_per_task(self.row_len) * self.row_len;
        if parallel(x.len()) {
            x.par_chunks(chunk)
                .zip(y.par_chunks_mut(chunk))
                .for_each(|(xc, yc)| self.forward_rows(xc, w, b, yc));
        } else {
            self.forward_rows(x, w, b, &mut y);
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let c = self.channels;
        let (dx, dw, db) = with_data(x, |x| {
            with_data(w, |w| {
                with_data(grad, |dy| {
                    let mut dx = vec![0f32; x.len()];
                    let chunk = rows_per_task(self.row_len) * self.row_len;
                    let (dw, db) = if x.len() >= PARALLEL_MIN {
                        // Per-chunk partials of the weight and bias gradients, added in
                        // order: the same bits on any pool.
                        let chunk_grads = |((xc, gc), dc): ((&[f32], &[f32]), &mut [f32])| {
                            let (mut dw, mut db) = (vec![0f32; c], vec![0f32; c]);
                            self.backward_rows(xc, w, gc, dc, &mut dw, &mut db);
                            (dw, db)
                        };
                        let partials: Vec<(Vec<f32>, Vec<f32>)> = if multithreaded() {
                            x.par_chunks(chunk)
                                .zip(dy.par_chunks(chunk))
                                .zip(dx.par_chunks_mut(chunk))
                                .map(chunk_grads)
                                .collect()
                        } else {
                            x.chunks(chunk)
                                .zip(dy.chunks(chunk))
                                .zip(dx.chunks_mut(chunk))
                                .map(chunk_grads)
                                .collect()
                        };
                        let (dws, dbs): (Vec<_>, Vec<_>) = partials.into_iter().unzip();
                        (add_in_order(dws, c), add_in_order(dbs, c))
                    } else {
                        let (mut dw, mut db) = (vec![0f32; c], vec![0f32; c]);
                        self.backward_rows(x, w, dy, &mut dx, &mut dw, &mut db);
                        (dw, db)
                    };
                    Ok((dx, dw, db))
                })
            })
        })?;
        let device = x.device();
        Ok((
            Some(Tensor::from_vec(dx, x.shape(), device)?),
            Some(Tensor::from_vec(dw, c, device)?),
            Some(Tensor::from_vec(db, c, device)?),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::*;
    use crate::ops::primitive;
    use candle_core::Device;
    use proptest::prelude::*;

    #[test]
    fn fused_layer_norm_matches_primitive() {
        // Large enough for the parallel path, and small.
        for (rows, d, seed) in [(3, 16, 1), (600, 64, 2)] {
            let inputs =
                [random(&[rows, d], seed), random(&[d], seed + 10), random(&[d], seed + 20)];
            compare(
                &inputs,
                |t| {
                    t[0].apply_op3(&t[1], &t[2], RowNorm { row_len: d, channels: d, eps: 1e-5 })
                        .unwrap()
                },
                |t| primitive::layer_norm(&t[0], &t[1], &t[2], 1e-5).unwrap(),
                "layer_norm",
            );
        }
    }

    #[test]
    fn fused_group_norm_matches_primitive() {
        for (shape, seed) in [([2usize, 4, 4, 8], 3u64), ([3, 16, 16, 32], 4)] {
            let c = shape[3];
            let inputs = [random(&shape, seed), random(&[c], seed + 10), random(&[c], seed + 20)];
            let row_len = shape[1] * shape[2] * c;
            compare(
                &inputs,
                |t| {
                    t[0].apply_op3(&t[1], &t[2], RowNorm { row_len, channels: c, eps: 1e-5 })
                        .unwrap()
                },
                |t| primitive::group_norm1(&t[0], &t[1], &t[2], 1e-5).unwrap(),
                "group_norm",
            );
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn layer_norm_rows_are_standardised(rows in 1usize..6, d in 2usize..50, seed in 0u64..1000, shift in -100f64..100.0) {
            let x = ((random(&[rows, d], seed) * 3.0).unwrap() + shift).unwrap();
            let ones = Tensor::ones(d, candle_core::DType::F32, &Device::Cpu).unwrap();
            let zeros = Tensor::zeros(d, candle_core::DType::F32, &Device::Cpu).unwrap();
            let y = x.apply_op3(&ones, &zeros, RowNorm { row_len: d, channels: d, eps: 1e-5 }).unwrap();
            for row in y.to_vec2::<f32>().unwrap() {
                let mean: f32 = row.iter().sum::<f32>() / d as f32;
                let var: f32 = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
                prop_assert!(mean.abs() < 1e-3);
                prop_assert!((var - 1.0).abs() < 1e-2);
            }
        }
    }
}
