//! Softmax along rows: the reference (max subtracted first, as PyTorch;
//! libm's exp) and the fast paths the plans run, which `tests/reference.rs`
//! holds to it: the same steps in loops that vectorise (`vector::max`,
//! `exp_fast`, one multiply by the sum's inverse), and rows of at most 16
//! values in two FMA registers (`softmax_rows`).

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

/// [`softmax_fast`], with rows of at most 16 values (the detector's box
/// bins, 11 a side) in two AVX2 registers each where the CPU has FMA: the
/// loops around a dozen values cost more than their exps.
pub fn softmax_rows(x: &[f32], y: &mut [f32], width: usize) {
    #[cfg(target_arch = "x86_64")]
    if (1..=16).contains(&width) && super::unary::fma::available() {
        // SAFETY: the CPU has AVX2 and FMA (checked above); 1 ≤ width ≤ 16.
        return unsafe { fma::softmax_short_rows(x, y, width) };
    }
    softmax_fast(x, y, width);
}

#[cfg(target_arch = "x86_64")]
mod fma {
    use std::arch::x86_64::*;

    use crate::cpu::lanes::F32x8;
    use crate::cpu::unary::fma::exp2_nonpositive;

    /// Every lane of `v` set to `f` folded over its eight lanes.
    #[target_feature(enable = "avx2,fma")]
    fn across(v: __m256, f: impl Fn(__m256, __m256) -> __m256) -> __m256 {
        let v = f(v, _mm256_permute2f128_ps(v, v, 1));
        let v = f(v, _mm256_shuffle_ps(v, v, 0b01_00_11_10));
        f(v, _mm256_shuffle_ps(v, v, 0b10_11_00_01))
    }

    /// [`super::softmax_fast`] on rows of `width` values, a row in two
    /// registers: lanes past the row are masked off in every load and store
    /// (so none reads or writes the next row), −∞ for the max and 0 in the sum.
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA, and 1 ≤ `width` ≤ 16.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn softmax_short_rows(x: &[f32], y: &mut [f32], width: usize) {
        debug_assert!((1..=16).contains(&width));
        let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let w = width as i32;
        let masks = [w, w - 8].map(|k| _mm256_cmpgt_epi32(_mm256_set1_epi32(k), lane));
        let log2e = _mm256_set1_ps(std::f32::consts::LOG2_E);
        let neg = _mm256_set1_ps(f32::NEG_INFINITY);
        for (yr, xr) in y.chunks_exact_mut(width).zip(x.chunks_exact(width)) {
            let at = [xr.as_ptr(), xr.as_ptr().wrapping_add(8)];
            // SAFETY: a masked load reads only its set lanes, which lie in the row.
            let v = [0, 1].map(|h| unsafe { _mm256_maskload_ps(at[h], masks[h]) });
            let keep = masks.map(|m| _mm256_castsi256_ps(m));
            let kept = [0, 1].map(|h| _mm256_blendv_ps(neg, v[h], keep[h]));
            let max = across(_mm256_max_ps(kept[0], kept[1]), |a, b| _mm256_max_ps(a, b));
            // (x − max) · log2 e in one FMA, as the attention softmax.
            let shift = _mm256_mul_ps(max, log2e);
            let e = [0, 1].map(|h| {
                // SAFETY: this function runs only where the CPU has AVX2 and FMA.
                let e = unsafe { exp2_nonpositive(F32x8(_mm256_fmsub_ps(v[h], log2e, shift))) };
                _mm256_and_ps(e.0, keep[h])
            });
            let sum = across(_mm256_add_ps(e[0], e[1]), |a, b| _mm256_add_ps(a, b));
            let out = [yr.as_mut_ptr(), yr.as_mut_ptr().wrapping_add(8)];
            for h in 0..2 {
                // SAFETY: a masked store writes only its set lanes, in the row.
                unsafe { _mm256_maskstore_ps(out[h], masks[h], _mm256_div_ps(e[h], sum)) };
            }
        }
    }
}

/// Rows per share of the cores: the detector's rows are 11 values, 14,196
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
