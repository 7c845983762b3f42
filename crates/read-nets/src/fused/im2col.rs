//! im2col / col2im of the 3x3, padding-1 convolution on channels-last maps.

use super::*;

/// im2col for a 3x3, padding-1 convolution on channels-last `[B, H, W, C]`, giving
/// `[B, H, W, 9 C]` (tap-major); backward is the matching col2im (sum of shifted taps).
#[derive(Debug, Clone, Copy)]
pub struct Im2Col3x3;

pub(super) fn im2col_rows(x: &[f32], out: &mut [f32], row0: usize, h: usize, w: usize, c: usize) {
    // `out` holds whole output rows (b, y) starting at global row `row0`.
    for (r, orow) in out.chunks_mut(w * 9 * c).enumerate() {
        let gr = row0 + r;
        let (b, y) = (gr / h, gr % h);
        for xx in 0..w {
            let cell = &mut orow[xx * 9 * c..(xx + 1) * 9 * c];
            for dy in 0..3 {
                for dx in 0..3 {
                    let tap = &mut cell[(dy * 3 + dx) * c..(dy * 3 + dx + 1) * c];
                    let (sy, sx) = (y as isize + dy as isize - 1, xx as isize + dx as isize - 1);
                    if sy < 0 || sx < 0 || sy >= h as isize || sx >= w as isize {
                        tap.fill(0.0);
                    } else {
                        let src = ((b * h + sy as usize) * w + sx as usize) * c;
                        tap.copy_from_slice(&x[src..src + c]);
                    }
                }
            }
        }
    }
}

pub(super) fn col2im_rows(g: &[f32], dx: &mut [f32], row0: usize, h: usize, w: usize, c: usize) {
    // `dx` holds whole input rows (b, y) starting at global row `row0`: gather every
    // output cell whose tap reads this input pixel.
    for (r, drow) in dx.chunks_mut(w * c).enumerate() {
        let gr = row0 + r;
        let (b, y) = (gr / h, gr % h);
        drow.fill(0.0);
        for dy in 0..3 {
            // Output row oy reads input row oy + dy - 1 = y.
            let oy = y as isize + 1 - dy as isize;
            if oy < 0 || oy >= h as isize {
                continue;
            }
            for dxk in 0..3 {
                let tap = dy * 3 + dxk;
                for xx in 0..w {
                    let ox = xx as isize + 1 - dxk as isize;
                    if ox < 0 || ox >= w as isize {
                        continue;
                    }
                    let src = ((b * h + oy as usize) * w + ox as usize) * 9 * c + tap * c;
                    let dst = &mut drow[xx * c..(xx + 1) * c];
                    dst.iter_mut().zip(&g[src..src + c]).for_each(|(d, s)| *d += s);
                }
            }
        }
    }
}

impl CustomOp1 for Im2Col3x3 {
    fn name(&self) -> &'static str {
        "read-im2col3x3"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = slice_of(storage, layout)?;
        let (b, h, w, c) = layout.shape().dims4()?;
        let row = w * 9 * c;
        let mut out = vec![0f32; b * h * row];
        let rows = rows_per_task(row);
        if parallel(out.len()) {
            out.par_chunks_mut(rows * row)
                .enumerate()
                .for_each(|(i, o)| im2col_rows(x, o, i * rows, h, w, c));
        } else {
            im2col_rows(x, &mut out, 0, h, w, c);
        }
        Ok((CpuStorage::F32(out), Shape::from((b, h, w, 9 * c))))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let (b, h, w, c) = arg.dims4()?;
        let dx = with_data(grad, |g| {
            let row = w * c;
            let mut dx = vec![0f32; b * h * row];
            let rows = rows_per_task(row * 9);
            if parallel(dx.len() * 9) {
                dx.par_chunks_mut(rows * row)
                    .enumerate()
                    .for_each(|(i, d)| col2im_rows(g, d, i * rows, h, w, c));
            } else {
                col2im_rows(g, &mut dx, 0, h, w, c);
            }
            Ok(dx)
        })?;
        Ok(Some(Tensor::from_vec(dx, arg.shape(), arg.device())?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::*;
    use crate::ops::primitive;

    #[test]
    fn fused_im2col_matches_primitive() {
        for (shape, seed) in [([1usize, 3, 4, 2], 9u64), ([2, 16, 16, 8], 10)] {
            let inputs = [random(&shape, seed)];
            compare(
                &inputs,
                |t| t[0].apply_op1(Im2Col3x3).unwrap(),
                |t| primitive::im2col3x3(&t[0]).unwrap(),
                "im2col",
            );
        }
    }
}
