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

/// Rows per share of the cores: the detector's rows are 8 values, 14,196
/// of them a frame, too short to hand over one at a time.
const ROWS_PER_SHARE: usize = 64;

impl CpuOp for Softmax {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let x = v.get(self.x);
        let share = self.width * ROWS_PER_SHARE;
        // Each row's exp is a dozen flops a value.
        super::for_rows(&mut y[..x.len()], share, 12 * x.len(), |i, out| {
            softmax_fast(&x[i * share..][..out.len()], out, self.width);
        });
    }
}
