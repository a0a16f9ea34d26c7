//! LayerNorm reference: biased variance, as PyTorch and Keras.

use rayon::prelude::*;

use super::vector::{dot, sum};
use super::{CpuOp, Values};
use crate::ops::LayerNorm;

/// `y = (x − mean) / sqrt(var + eps) · gamma + beta` per row of `width`.
pub fn layernorm(x: &[f32], gamma: &[f32], beta: &[f32], y: &mut [f32], width: usize, eps: f32) {
    norm_rows(x, Some((gamma, beta)), y, width, eps);
}

/// `y = (x − mean) / sqrt(var + eps)` per row of `width`: a LayerNorm
/// without its scale and shift (folded into the next layer, `ops::RowNorm`).
pub fn standardise(x: &[f32], y: &mut [f32], width: usize, eps: f32) {
    norm_rows(x, None, y, width, eps);
}

/// [`standardise`] on this thread (for a caller that already runs blocks
/// of rows in parallel).
pub(crate) fn standardise_rows(x: &[f32], y: &mut [f32], width: usize, eps: f32) {
    rows(x, None, y, width, eps);
}

/// (gamma, beta), or none.
type Affine<'a> = Option<(&'a [f32], &'a [f32])>;

fn norm_rows(x: &[f32], affine: Affine, y: &mut [f32], width: usize, eps: f32) {
    // Rayon's hand-off costs more than a small op (tens of microseconds).
    if y.len() < super::PARALLEL_ELEMENTS {
        rows(x, affine, y, width, eps);
    } else {
        let per_task = width * (super::PARALLEL_ELEMENTS / 4 / width).max(1);
        y.par_chunks_mut(per_task)
            .zip(x.par_chunks(per_task))
            .for_each(|(yc, xc)| rows(xc, affine, yc, width, eps));
    }
}

super::wide_fn! {
    /// [`layernorm`] (or [`standardise`] without `affine`) of whole rows, on this thread.
    fn rows(x: &[f32], affine: Affine, y: &mut [f32], width: usize, eps: f32) {
        for (yr, xr) in y.chunks_mut(width).zip(x.chunks(width)) {
            let mean = sum(xr) / width as f32;
            for (o, &v) in yr.iter_mut().zip(xr) {
                *o = v - mean;
            }
            let var = dot(yr, yr) / width as f32;
            let inv = 1.0 / (var + eps).sqrt();
            match affine {
                Some((gamma, beta)) => {
                    for ((o, &g), &b) in yr.iter_mut().zip(gamma).zip(beta) {
                        *o = *o * inv * g + b;
                    }
                }
                None => yr.iter_mut().for_each(|o| *o *= inv),
            }
        }
    }
}

impl CpuOp for LayerNorm {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let (x, g, b) = (v.get(self.x), v.get(self.gamma), v.get(self.beta));
        layernorm(x, g, b, y, self.width, self.eps);
    }
}
