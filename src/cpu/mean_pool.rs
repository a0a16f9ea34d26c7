//! Mean over tokens.

use super::{CpuOp, Values};
use crate::ops::MeanPool;

/// Mean over tokens of `[groups, tokens, width]`, optionally without token 0.
pub fn mean_pool(x: &[f32], y: &mut [f32], tokens: usize, width: usize, skip_first: bool) {
    let first = usize::from(skip_first);
    let count = (tokens - first) as f32;
    for (g, out) in y.chunks_mut(width).enumerate() {
        out.fill(0.0);
        for p in first..tokens {
            let row = &x[(g * tokens + p) * width..][..width];
            for (o, v) in out.iter_mut().zip(row) {
                *o += v;
            }
        }
        for o in out.iter_mut() {
            *o /= count;
        }
    }
}

impl CpuOp for MeanPool {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        mean_pool(v.get(self.x), y, self.tokens, self.width, self.skip_first);
    }
}
