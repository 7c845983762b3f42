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

fn slice_of<'a>(storage: &'a CpuStorage, layout: &Layout) -> Result<&'a [f32]> {
    let data = storage.as_slice::<f32>()?;
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => bail!("fused op needs a contiguous input"),
    }
}

/// Runs `f` on the contiguous f32 data of `t` (copying first if `t` is strided).
fn with_data<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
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

/// Whether the fused kernels can run on `t` (f32 on the CPU).
pub fn supported(t: &Tensor) -> bool {
    t.dtype() == DType::F32 && t.device().is_cpu()
}
