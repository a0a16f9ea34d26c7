//! Softmax along rows of `width`: `y_j = exp(x_j − max) / Σ_k exp(x_k − max)`,
//! the row's max subtracted first (as PyTorch), libm's `exp`.

use super::{ReferenceOp, Values};
use crate::ops::Softmax;

/// Each row of `width` values of `x` → its softmax in `y`.
pub fn softmax(x: &[f32], y: &mut [f32], width: usize) {
    let rows = y.len() / width.max(1);
    for r in 0..rows {
        let (xr, yr) = (
            &x[r * width..(r + 1) * width],
            &mut y[r * width..(r + 1) * width],
        );
        let mut max = f32::NEG_INFINITY;
        for &v in xr {
            max = max.max(v);
        }
        let mut sum = 0.0f32;
        for j in 0..width {
            yr[j] = (xr[j] - max).exp();
            sum += yr[j];
        }
        for o in yr.iter_mut() {
            *o /= sum;
        }
    }
}

impl ReferenceOp for Softmax {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        softmax(v.get(self.x), &mut y[..self.rows * self.width], self.width);
    }
}
