//! STE, the spatially-aligned temporal encoding's sampler: bilinear sampling of a
//! channels-last feature map at normalised image coordinates.
//!
//! Conventions (PyTorch `grid_sample(align_corners=True, padding_mode="border")`):
//! `u = -1` is the centre of column 0 and `u = 1` the centre of column `W-1`
//! (`x = (u + 1) / 2 * (W - 1)`), likewise v for rows; coordinates outside the image are
//! clamped to the border. The result is differentiable in the feature map (an
//! `index_select` plus fixed weights); the coordinates are treated as constants, as in the
//! authors' code, where the taps are computed under `no_grad`.

use candle_core::{DType, Device, Tensor};

use crate::error::{NetsError, Result};

/// The four taps of one bilinear sample: flat pixel indices `row * W + col` and weights
/// (summing to 1), in the order top-left, top-right, bottom-left, bottom-right.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BilinearTaps {
    /// Flat pixel indices.
    pub index: [usize; 4],
    /// Interpolation weights.
    pub weight: [f32; 4],
}

/// The taps for normalised coordinates `(u, v)` on an `h x w` map (border clamp).
pub fn bilinear_taps(u: f32, v: f32, h: usize, w: usize) -> BilinearTaps {
    let axis = |c: f32, n: usize| -> (usize, usize, f32) {
        if n == 1 {
            return (0, 0, 0.0);
        }
        let x = ((c + 1.0) * 0.5 * (n - 1) as f32).clamp(0.0, (n - 1) as f32);
        let x0 = (x.floor() as usize).min(n - 2);
        (x0, x0 + 1, x - x0 as f32)
    };
    let (c0, c1, fx) = axis(u, w);
    let (r0, r1, fy) = axis(v, h);
    BilinearTaps {
        index: [r0 * w + c0, r0 * w + c1, r1 * w + c0, r1 * w + c1],
        weight: [(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy],
    }
}

/// The taps of every sample of `uv [B, S, 2]` on `B` maps of `h x w` pixels: flat
/// indices `(b * h + row) * w + col` and weights, four per sample, sample-major. Checks
/// the shape and finiteness of `uv`.
pub(crate) fn sample_taps(
    uv: &Tensor,
    b: usize,
    h: usize,
    w: usize,
) -> Result<(Vec<u32>, Vec<f32>)> {
    let (s, coords) = coordinates(uv, b)?;
    let mut index = Vec::with_capacity(b * s * 4);
    let mut weight = Vec::with_capacity(b * s * 4);
    for bi in 0..b {
        for si in 0..s {
            let k = (bi * s + si) * 2;
            let taps = bilinear_taps(coords[k], coords[k + 1], h, w);
            index.extend(taps.index.iter().map(|&i| (bi * h * w + i) as u32));
            weight.extend_from_slice(&taps.weight);
        }
    }
    Ok((index, weight))
}

/// The number of samples `S` of `uv [B, S, 2]` and its values, checked for shape and
/// finiteness.
fn coordinates(uv: &Tensor, b: usize) -> Result<(usize, Vec<f32>)> {
    let uv_dims = uv.dims();
    if uv_dims.len() != 3 || uv_dims[0] != b || uv_dims[2] != 2 {
        return Err(NetsError::InputShape {
            name: "uv",
            expected: format!("[{b}, S, 2]"),
            actual: uv_dims.to_vec(),
        });
    }
    let coords = uv.detach().to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
    if let Some(index) = coords.iter().position(|x| !x.is_finite()) {
        return Err(NetsError::NonFinite { name: "uv", index });
    }
    Ok((uv_dims[1], coords))
}

/// Samples `features [B, H, W, C]` at `uv [B, S, 2]` (`u, v` in [-1, 1], clamped) and
/// returns `[B, S, C]`. Differentiable in `features`.
///
/// A map that needs no gradient (planning's cached features) is sampled in place with
/// [`sample_bilinear_slice`], the same values bit for bit, without gathering its taps
/// into tensors.
pub fn sample_bilinear(features: &Tensor, uv: &Tensor) -> Result<Tensor> {
    let (b, h, w, c) = features.dims4()?;
    if !features.track_op() && features.dtype() == DType::F32 && features.device().is_cpu() {
        let (s, coords) = coordinates(uv, b)?;
        let mut out = vec![0f32; b * s * c];
        let sampled = crate::fused::with_data(features, |maps| {
            let samples = maps.chunks_exact(h * w * c).zip(coords.chunks_exact(s * 2));
            for ((map, uv), out) in samples.zip(out.chunks_exact_mut(s * c)) {
                sample_bilinear_slice(map, [h, w, c], uv, out).map_err(candle_core::Error::wrap)?;
            }
            Ok(())
        });
        sampled?;
        return Ok(Tensor::from_vec(out, (b, s, c), features.device())?);
    }
    let (index, weight) = sample_taps(uv, b, h, w)?;
    let s = uv.dim(1)?;
    let device: &Device = features.device();
    let index = Tensor::from_vec(index, b * s * 4, device)?;
    let weight = Tensor::from_vec(weight, (b * s, 4, 1), device)?.to_dtype(features.dtype())?;
    let rows = features.reshape((b * h * w, c))?.index_select(&index, 0)?;
    let sampled = rows.reshape((b * s, 4, c))?.broadcast_mul(&weight)?.sum(1)?;
    Ok(sampled.reshape((b, s, c))?)
}

/// [`sample_bilinear`] on plain slices, for sampling without building tensors (retrieval's
/// re-rank samples thousands of trajectories per query): `map` is one channels-last
/// `[h, w, c]` map, `uv` holds `S` coordinate pairs, and `out` receives `[S, c]`, the same
/// values as [`sample_bilinear`] bit for bit (the same taps, products and summation order).
pub fn sample_bilinear_slice(
    map: &[f32],
    [h, w, c]: [usize; 3],
    uv: &[f32],
    out: &mut [f32],
) -> Result<()> {
    let samples = uv.len() / 2;
    if map.len() != h * w * c || !uv.len().is_multiple_of(2) || out.len() != samples * c {
        return Err(NetsError::InputShape {
            name: "uv",
            expected: format!("a [{h}, {w}, {c}] map, S x 2 coordinates and S x {c} outputs"),
            actual: vec![map.len(), uv.len(), out.len()],
        });
    }
    if let Some(index) = uv.iter().position(|x| !x.is_finite()) {
        return Err(NetsError::NonFinite { name: "uv", index });
    }
    for (pair, sample) in uv.chunks_exact(2).zip(out.chunks_exact_mut(c)) {
        let taps = bilinear_taps(pair[0], pair[1], h, w);
        sample.fill(0.0);
        for (&pixel, &weight) in taps.index.iter().zip(&taps.weight) {
            let row = &map[pixel * c..(pixel + 1) * c];
            for (acc, &x) in sample.iter_mut().zip(row) {
                *acc += x * weight;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Var};

    fn bits(x: &Tensor) -> Vec<u32> {
        x.flatten_all().unwrap().to_vec1::<f32>().unwrap().iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn the_slice_sampler_gives_the_tensor_samplers_values_bit_for_bit() {
        let (h, w, c) = (7, 9, 5);
        let features = map(h, w, c, DType::F32);
        let coords: Vec<f32> = (0..2 * 40).map(|i| ((i * 53 % 97) as f32) / 40.0 - 1.2).collect();
        let uv = Tensor::from_vec(coords.clone(), (1, 40, 2), &Device::Cpu).unwrap();
        // A variable's map takes the differentiable tensor path.
        let tracked = Var::from_tensor(&features).unwrap();
        let expected = bits(&sample_bilinear(tracked.as_tensor(), &uv).unwrap());
        let flat = features.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let mut out = vec![0.0; 40 * c];
        sample_bilinear_slice(&flat, [h, w, c], &coords, &mut out).unwrap();
        assert_eq!(out.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), expected);
        let mut short = vec![0.0; 3];
        assert!(sample_bilinear_slice(&flat, [h, w, c], &coords, &mut short).is_err());
        let nan = [0.1, f32::NAN];
        let mut one = vec![0.0; c];
        assert!(sample_bilinear_slice(&flat, [h, w, c], &nan, &mut one).is_err());
    }

    #[test]
    fn a_map_without_gradient_is_sampled_in_place_with_the_same_bits() {
        let (h, w, c) = (6, 5, 3);
        let features =
            Tensor::cat(&[map(h, w, c, DType::F32), map(h, w, c, DType::F32).neg().unwrap()], 0)
                .unwrap();
        let coords: Vec<f32> =
            (0..2 * 2 * 30).map(|i| ((i * 29 % 83) as f32) / 35.0 - 1.1).collect();
        let uv = Tensor::from_vec(coords, (2, 30, 2), &Device::Cpu).unwrap();
        let tracked = Var::from_tensor(&features).unwrap();
        let through_tensors = sample_bilinear(tracked.as_tensor(), &uv).unwrap();
        assert!(through_tensors.track_op());
        let in_place = sample_bilinear(&features, &uv).unwrap();
        assert!(!in_place.track_op());
        assert_eq!(in_place.dims(), &[2, 30, c]);
        assert_eq!(bits(&in_place), bits(&through_tensors));
        let nan = Tensor::from_vec(vec![0.0f32, f32::NAN], (1, 1, 2), &Device::Cpu).unwrap();
        let one_map = map(h, w, c, DType::F32);
        assert!(matches!(sample_bilinear(&one_map, &nan), Err(NetsError::NonFinite { .. })));
        assert!(matches!(sample_bilinear(&features, &nan), Err(NetsError::InputShape { .. })));
    }

    fn map(h: usize, w: usize, c: usize, dtype: DType) -> Tensor {
        let values: Vec<f64> =
            (0..h * w * c).map(|i| ((i * 37 % 101) as f64) / 10.0 - 5.0).collect();
        Tensor::from_vec(values, (1, h, w, c), &Device::Cpu).unwrap().to_dtype(dtype).unwrap()
    }

    #[test]
    fn taps_follow_align_corners_and_clamp() {
        // u = -1 is column 0, u = 1 the last column; v likewise for rows.
        let t = bilinear_taps(-1.0, -1.0, 3, 5);
        assert_eq!(t.index[0], 0);
        assert_eq!(t.weight, [1.0, 0.0, 0.0, 0.0]);
        let t = bilinear_taps(1.0, 1.0, 3, 5);
        assert_eq!(t.index[3], 2 * 5 + 4);
        assert_eq!(t.weight, [0.0, 0.0, 0.0, 1.0]);
        // Outside the image: clamped to the border.
        assert_eq!(bilinear_taps(3.0, -7.0, 3, 5), bilinear_taps(1.0, -1.0, 3, 5));
        for (u, v) in [(0.3f32, -0.2f32), (0.99, 0.01), (-0.5, 0.75)] {
            let s: f32 = bilinear_taps(u, v, 4, 6).weight.iter().sum();
            assert!((s - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn matches_a_hand_computation() {
        // 2 x 3 map with one channel: values 0 1 2 / 10 11 12.
        let f =
            Tensor::new(&[[[[0f32], [1.], [2.]], [[10.], [11.], [12.]]]], &Device::Cpu).unwrap();
        // u = 0.5 -> x = 1.5 (between columns 1 and 2); v = 0 -> y = 0.5.
        let uv = Tensor::new(&[[[0.5f32, 0.0], [-1.0, 1.0], [2.0, 2.0]]], &Device::Cpu).unwrap();
        let out =
            sample_bilinear(&f, &uv).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let expected0 = 0.25 * (1.0 + 2.0 + 11.0 + 12.0);
        assert!((out[0] - expected0).abs() < 1e-6, "{out:?}");
        assert!((out[1] - 10.0).abs() < 1e-6);
        assert!((out[2] - 12.0).abs() < 1e-6);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let (h, w, c) = (4, 5, 3);
        let features = Var::from_tensor(&map(h, w, c, DType::F64)).unwrap();
        let uv = Tensor::new(&[[[0.3f64, -0.6], [-0.9, 0.45], [1.2, 0.1]]], &Device::Cpu).unwrap();
        let probe =
            Tensor::new(&[[[1.0f64, -2.0, 0.5], [0.3, 0.7, -1.1], [2.0, 1.0, -0.4]]], &Device::Cpu)
                .unwrap();
        let loss =
            |f: &Tensor| sample_bilinear(f, &uv).unwrap().mul(&probe).unwrap().sum_all().unwrap();
        let grads = loss(features.as_tensor()).backward().unwrap();
        let g = grads.get(&features).unwrap().flatten_all().unwrap().to_vec1::<f64>().unwrap();
        let base = features.as_tensor().flatten_all().unwrap().to_vec1::<f64>().unwrap();
        let eps = 1e-4;
        let mut nonzero = 0;
        for i in 0..base.len() {
            let mut plus = base.clone();
            plus[i] += eps;
            let mut minus = base.clone();
            minus[i] -= eps;
            let at = |v: Vec<f64>| {
                let t = Tensor::from_vec(v, (1, h, w, c), &Device::Cpu).unwrap();
                loss(&t).to_scalar::<f64>().unwrap()
            };
            let fd = (at(plus) - at(minus)) / (2.0 * eps);
            assert!((fd - g[i]).abs() < 1e-6, "index {i}: fd {fd}, backward {}", g[i]);
            if g[i] != 0.0 {
                nonzero += 1;
            }
        }
        assert!(nonzero >= 6, "only {nonzero} non-zero gradient entries");
    }

    #[test]
    fn rejects_bad_coordinates() {
        let f = map(2, 2, 1, DType::F32);
        let uv = Tensor::new(&[[[0.0f32, f32::NAN]]], &Device::Cpu).unwrap();
        assert!(matches!(
            sample_bilinear(&f, &uv),
            Err(NetsError::NonFinite { name: "uv", index: 1 })
        ));
        let uv = Tensor::new(&[[[0.0f32, 0.0, 0.0]]], &Device::Cpu).unwrap();
        assert!(matches!(sample_bilinear(&f, &uv), Err(NetsError::InputShape { .. })));
    }
}
