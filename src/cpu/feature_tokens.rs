//! FT-Transformer feature tokenizer.

use super::{CpuOp, Values};
use crate::ops::FeatureTokens;

/// `y[r, f, :] = x[r, f] · w[f, :] + b[f, :]`.
pub fn feature_tokens(
    x: &[f32],
    w: &[f32],
    b: &[f32],
    y: &mut [f32],
    features: usize,
    width: usize,
) {
    for (i, &v) in x.iter().enumerate() {
        let f = i % features;
        let out = &mut y[i * width..(i + 1) * width];
        for c in 0..width {
            out[c] = v * w[f * width + c] + b[f * width + c];
        }
    }
}

impl CpuOp for FeatureTokens {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let (x, w, b) = (v.get(self.x), v.get(self.w), v.get(self.b));
        feature_tokens(x, w, b, y, self.features, self.width);
    }
}
