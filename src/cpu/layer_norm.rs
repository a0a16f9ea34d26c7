//! LayerNorm reference: biased variance, as PyTorch and Keras.

use rayon::prelude::*;

use super::{CpuOp, Values};
use crate::ops::LayerNorm;

/// `y = (x − mean) / sqrt(var + eps) · gamma + beta` per row of `width`.
pub fn layernorm(x: &[f32], gamma: &[f32], beta: &[f32], y: &mut [f32], width: usize, eps: f32) {
    y.par_chunks_mut(width)
        .zip(x.par_chunks(width))
        .for_each(|(yr, xr)| {
            let mean = xr.iter().sum::<f32>() / width as f32;
            let var = xr.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / width as f32;
            let inv = 1.0 / (var + eps).sqrt();
            for i in 0..width {
                yr[i] = (xr[i] - mean) * inv * gamma[i] + beta[i];
            }
        });
}

impl CpuOp for LayerNorm {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let (x, g, b) = (v.get(self.x), v.get(self.gamma), v.get(self.beta));
        layernorm(x, g, b, y, self.width, self.eps);
    }
}
