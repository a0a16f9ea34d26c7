//! LayerNorm over rows of `width`: `y = (x − mean) / sqrt(var + eps) · γ + β`
//! with the biased variance `var = Σ (x − mean)² / width`, as PyTorch and
//! Keras; [`standardise`] is the same without γ and β (a LayerNorm whose
//! affine is folded into the next linear layer, `ops::RowNorm`).

use super::{ReferenceOp, Values};
use crate::ops::LayerNorm;

/// One row: `(x − mean) / sqrt(var + eps)` into `y`.
pub fn standardise_row(x: &[f32], y: &mut [f32], eps: f32) {
    let n = x.len() as f32;
    let mut sum = 0.0f32;
    for &v in x {
        sum += v;
    }
    let mean = sum / n;
    let mut squares = 0.0f32;
    for &v in x {
        squares += (v - mean) * (v - mean);
    }
    let inv = 1.0 / (squares / n + eps).sqrt();
    for (o, &v) in y.iter_mut().zip(x) {
        *o = (v - mean) * inv;
    }
}

/// Every row of `width` of `x` standardised into `y`.
pub fn standardise(x: &[f32], y: &mut [f32], width: usize, eps: f32) {
    let rows = y.len() / width.max(1);
    for r in 0..rows {
        let span = r * width..(r + 1) * width;
        standardise_row(&x[span.clone()], &mut y[span], eps);
    }
}

/// `y = standardise(x) · γ + β` per row of `width`.
pub fn layernorm(x: &[f32], gamma: &[f32], beta: &[f32], y: &mut [f32], width: usize, eps: f32) {
    standardise(x, y, width, eps);
    for (i, o) in y.iter_mut().enumerate() {
        let c = i % width;
        *o = *o * gamma[c] + beta[c];
    }
}

impl ReferenceOp for LayerNorm {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        let (x, g, b) = (v.get(self.x), v.get(self.gamma), v.get(self.beta));
        let y = &mut y[..self.rows * self.width];
        layernorm(x, g, b, y, self.width, self.eps);
    }
}
