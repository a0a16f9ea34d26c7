//! The FT-Transformer feature tokenizer: `x [rows, features]` →
//! `y[r, f, c] = x[r, f] · w[f, c] + b[f, c]`, `y [rows, features, width]`.

use super::{ReferenceOp, Values};
use crate::ops::FeatureTokens;

/// `y[r, f, c] = x[r, f] · w[f, c] + b[f, c]`.
pub fn feature_tokens(
    x: &[f32],
    w: &[f32],
    b: &[f32],
    y: &mut [f32],
    [rows, features, width]: [usize; 3],
) {
    for r in 0..rows {
        for f in 0..features {
            for c in 0..width {
                y[(r * features + f) * width + c] =
                    x[r * features + f] * w[f * width + c] + b[f * width + c];
            }
        }
    }
}

impl ReferenceOp for FeatureTokens {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        let (x, w, b) = (v.get(self.x), v.get(self.w), v.get(self.b));
        feature_tokens(x, w, b, y, [self.rows, self.features, self.width]);
    }
}
