//! Softmax along rows, twice: the reference (max subtracted first, as
//! PyTorch; libm's exp) and the fast path the plans run (the same steps in
//! loops that vectorise: `vector::max`, `exp_fast`, one multiply by the
//! sum's inverse), which `tests/reference.rs` holds to the reference.

use super::unary::exp_fast;
use super::{CpuOp, Values};
use crate::ops::Softmax;

/// Each row of `width` values of `x` → its softmax in `y`.
pub fn softmax_reference(x: &[f32], y: &mut [f32], width: usize) {
    for (yr, xr) in y.chunks_mut(width).zip(x.chunks(width)) {
        let max = xr.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut sum = 0.0;
        for (o, &x) in yr.iter_mut().zip(xr) {
            *o = (x - max).exp();
            sum += *o;
        }
        yr.iter_mut().for_each(|o| *o /= sum);
    }
}

super::wide_fn! {
    /// The fast path of [`softmax_reference`].
    pub fn softmax_fast(x: &[f32], y: &mut [f32], width: usize) {
        for (yr, xr) in y.chunks_mut(width).zip(x.chunks(width)) {
            let max = super::vector::max(xr);
            yr.iter_mut().zip(xr).for_each(|(o, &x)| *o = exp_fast(x - max));
            let inv = 1.0 / super::vector::sum(yr);
            yr.iter_mut().for_each(|o| *o *= inv);
        }
    }
}

/// [`softmax_fast`], with rows of eight values (the detector's box bins) in
/// one AVX2 register each where the CPU has FMA: the loops around eight
/// values cost more than their exps.
pub fn softmax_rows(x: &[f32], y: &mut [f32], width: usize) {
    #[cfg(target_arch = "x86_64")]
    if width == 8 && std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA (checked above).
        return unsafe { fma::softmax_rows8(x, y) };
    }
    softmax_fast(x, y, width);
}

#[cfg(target_arch = "x86_64")]
mod fma {
    use std::arch::x86_64::*;

    use crate::cpu::unary::fma::exp2_8;

    /// Every value of the register `v`'s eight lanes set to `f` of them all.
    #[target_feature(enable = "avx2,fma")]
    fn across(v: __m256, f: impl Fn(__m256, __m256) -> __m256) -> __m256 {
        let v = f(v, _mm256_permute2f128_ps(v, v, 1));
        let v = f(v, _mm256_shuffle_ps(v, v, 0b01_00_11_10));
        f(v, _mm256_shuffle_ps(v, v, 0b10_11_00_01))
    }

    /// [`super::softmax_fast`] on rows of eight values, a row a register.
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn softmax_rows8(x: &[f32], y: &mut [f32]) {
        let log2e = _mm256_set1_ps(std::f32::consts::LOG2_E);
        for (yr, xr) in y.chunks_exact_mut(8).zip(x.chunks_exact(8)) {
            // SAFETY: each row holds eight values.
            unsafe {
                let v = _mm256_loadu_ps(xr.as_ptr());
                let max = across(v, |a, b| _mm256_max_ps(a, b));
                // (x − max) · log2 e in one FMA, as the attention softmax.
                let e = exp2_8(_mm256_fmsub_ps(v, log2e, _mm256_mul_ps(max, log2e)));
                let sum = across(e, |a, b| _mm256_add_ps(a, b));
                _mm256_storeu_ps(yr.as_mut_ptr(), _mm256_div_ps(e, sum));
            }
        }
    }
}

/// Rows per share of the cores: the detector's rows are 8 values, 14,196
/// of them a frame, too short to hand over one at a time.
const ROWS_PER_SHARE: usize = 64;

impl CpuOp for Softmax {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let x = v.get(self.x);
        let share = self.width * ROWS_PER_SHARE;
        // Each row's exp is a dozen flops a value.
        super::for_rows(&mut y[..x.len()], share, 12 * x.len(), |i, out| {
            softmax_rows(&x[i * share..][..out.len()], out, self.width);
        });
    }
}
