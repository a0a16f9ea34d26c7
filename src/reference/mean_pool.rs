//! The mean over tokens: `x [groups, tokens, width]` →
//! `y[g, c] = (Σ_{p=first}^{tokens−1} x[g, p, c]) / (tokens − first)`,
//! `first` = 1 where token 0 (a CLS token) is skipped, else 0.

use super::{ReferenceOp, Values};
use crate::ops::MeanPool;

/// `y [groups, width]`, the mean of each group's tokens (see the module's doc).
pub fn mean_pool(x: &[f32], y: &mut [f32], [groups, tokens, width]: [usize; 3], skip_first: bool) {
    let first = usize::from(skip_first);
    let count = (tokens - first) as f32;
    for g in 0..groups {
        for c in 0..width {
            let mut s = 0.0f32;
            for p in first..tokens {
                s += x[(g * tokens + p) * width + c];
            }
            y[g * width + c] = s / count;
        }
    }
}

impl ReferenceOp for MeanPool {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        let shape = [self.groups, self.tokens, self.width];
        mean_pool(v.get(self.x), y, shape, self.skip_first);
    }
}
