//! Fused CPU kernels with hand-written backward passes (`CustomOp1` / `CustomOp3`).
//!
//! Each op has a forward kernel over contiguous f32 rows and a backward kernel; the
//! wrappers in [`crate::ops`] fall back to the primitive formulas for other dtypes and
//! devices. Each kernel lives in its own file with its tests, which compare values and
//! gradients with the primitive formulas of [`crate::ops::primitive`].

use candle_core::{
    CpuStorage, CustomOp1, CustomOp2, CustomOp3, DType, Layout, Result, Shape, Storage, Tensor,
    bail,
};
use rayon::prelude::*;

/// Work below this many elements runs on the calling thread (spawning costs more).
const PARALLEL_MIN: usize = 1 << 14;

/// Whether rayon's pool has more than one thread. With one, a split only hands the work to
/// the pool's worker while the caller blocks, and the worker then spins (rayon yields a few
/// dozen times before it sleeps) until the next op wakes it: two busy threads for one
/// thread's work, which on a machine running one single-threaded job per core takes CPU
/// from the other job. So the kernels split only across several threads.
fn multithreaded() -> bool {
    rayon::current_num_threads() > 1
}

/// Whether work of `len` elements is split over the pool.
fn parallel(len: usize) -> bool {
    len >= PARALLEL_MIN && multithreaded()
}

/// Adds equal-length partial sums in their order: a reduction whose bits do not depend on
/// how many threads computed the partials (rayon's `reduce` adds in the order its work
/// splits, which depends on the pool and on stealing).
fn add_in_order(partials: impl IntoIterator<Item = Vec<f32>>, len: usize) -> Vec<f32> {
    partials.into_iter().fold(vec![0f32; len], |mut total, part| {
        total.iter_mut().zip(part).for_each(|(t, p)| *t += p);
        total
    })
}

fn slice_of<'a>(storage: &'a CpuStorage, layout: &Layout) -> Result<&'a [f32]> {
    let data = storage.as_slice::<f32>()?;
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => bail!("fused op needs a contiguous input"),
    }
}

/// Runs `f` on the contiguous f32 data of `t` (copying first if `t` is strided).
pub(crate) fn with_data<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
    let t = t.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    match &*storage {
        Storage::Cpu(cpu) => f(slice_of(cpu, layout)?),
        _ => bail!("fused op: CPU tensors only"),
    }
}

fn rows_per_task(row_len: usize) -> usize {
    (PARALLEL_MIN / row_len.max(1)).max(1)
}

mod attention;
mod bias;
mod bias_gelu;
mod gelu;
mod im2col;
mod math;
mod matmul;
mod row_norm;
mod softmax;
#[cfg(test)]
mod testing;
mod unpatchify_sample;

pub use attention::Attention;
pub use bias::*;
pub use bias_gelu::*;
pub use gelu::*;
pub use im2col::*;
pub use math::*;
pub use matmul::*;
pub use row_norm::*;
pub use softmax::*;
pub use unpatchify_sample::*;

/// Whether AVX2 is available (checked once): the hot kernels are compiled twice, for the
/// baseline target and with AVX2 enabled, and dispatched at run time.
#[cfg(target_arch = "x86_64")]
fn has_avx2() -> bool {
    static AVX2: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *AVX2.get_or_init(|| std::is_x86_feature_detected!("avx2"))
}

/// Whether AVX2 and FMA are available (checked once), for the kernels compiled with both.
#[cfg(target_arch = "x86_64")]
fn has_avx2_fma() -> bool {
    static FEATURES: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *FEATURES.get_or_init(|| has_avx2() && std::is_x86_feature_detected!("fma"))
}

/// Whether the fused kernels can run on `t` (f32 on the CPU).
pub fn supported(t: &Tensor) -> bool {
    t.dtype() == DType::F32 && t.device().is_cpu()
}

#[cfg(test)]
mod tests {
    use super::testing::*;
    use super::*;

    /// A fused op applied to its inputs.
    type Op = Box<dyn Fn(&[Tensor]) -> Tensor + Sync>;

    /// The output and every input's gradient of `f` (as [`run`] gives them), with rayon's
    /// work on a pool of `threads`.
    fn on_pool(
        threads: usize,
        inputs: &[Tensor],
        f: &(impl Fn(&[Tensor]) -> Tensor + Sync),
    ) -> (Vec<f32>, Vec<Vec<f32>>) {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let probe = random(f(inputs).dims(), 99);
            run(inputs, &probe, f)
        })
    }

    #[test]
    fn every_kernel_gives_the_same_bits_on_one_thread_and_on_several() {
        // Every size is above PARALLEL_MIN, so several threads split the work (and the
        // gradient reductions add per-chunk partials).
        let (rows, c) = (3000, 16);
        let cases: Vec<(&str, Vec<Tensor>, Op)> = vec![
            (
                "bias add",
                vec![random(&[rows, c], 1), random(&[c], 2)],
                Box::new(|t| t[0].apply_op2(&t[1], BiasAdd).unwrap()),
            ),
            (
                "bias + GELU",
                vec![random(&[rows, c], 3), random(&[c], 4)],
                Box::new(|t| t[0].apply_op2(&t[1], BiasGelu).unwrap()),
            ),
            ("GELU", vec![random(&[rows, c], 5)], Box::new(|t| t[0].apply_op1(Gelu).unwrap())),
            (
                "softmax",
                vec![random(&[rows, c], 6)],
                Box::new(|t| t[0].apply_op1(SoftmaxLast).unwrap()),
            ),
            (
                "layer norm",
                vec![random(&[rows, c], 7), random(&[c], 8), random(&[c], 9)],
                Box::new(move |t| {
                    let op = RowNorm { row_len: c, channels: c, eps: 1e-5 };
                    t[0].apply_op3(&t[1], &t[2], op).unwrap()
                }),
            ),
            (
                "im2col",
                vec![random(&[2, 16, 16, 8], 10)],
                Box::new(|t| t[0].apply_op1(Im2Col3x3).unwrap()),
            ),
            (
                "attention",
                vec![random(&[4, 40, 3 * 16], 11)],
                Box::new(|t| t[0].apply_op1(Attention { heads: 2, scale: 0.35 }).unwrap()),
            ),
        ];
        for (what, inputs, f) in &cases {
            let one = on_pool(1, inputs, f);
            assert!(one.1.iter().flatten().any(|g| *g != 0.0), "{what}: no gradient");
            assert_eq!(one, on_pool(3, inputs, f), "{what}: one thread against three");
        }
    }
}
