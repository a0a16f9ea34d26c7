//! Multi-head attention reference: scores, softmax with the max subtracted,
//! weighted sum of values; one (group, head, query) at a time.

use rayon::prelude::*;

use super::{CpuOp, Values};
use crate::ops::Attention;

/// `qkv [groups, tokens, 3d]` → `y [groups, tokens, d]`.
pub fn attention(
    qkv: &[f32],
    y: &mut [f32],
    tokens: usize,
    heads: usize,
    head_dim: usize,
    causal: bool,
) {
    let d = heads * head_dim;
    let scale = 1.0 / (head_dim as f32).sqrt();
    // One chunk of y per (group, query row).
    y.par_chunks_mut(d).enumerate().for_each(|(row, out)| {
        let g = row / tokens;
        let i = row % tokens;
        let base = g * tokens * 3 * d;
        let keys = if causal { i + 1 } else { tokens };
        let mut scores = vec![0.0f32; keys];
        for h in 0..heads {
            let q = &qkv[base + i * 3 * d + h * head_dim..][..head_dim];
            for (j, s) in scores.iter_mut().enumerate() {
                let k = &qkv[base + j * 3 * d + d + h * head_dim..][..head_dim];
                *s = q.iter().zip(k).map(|(a, b)| a * b).sum::<f32>() * scale;
            }
            let max = scores.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
            let mut sum = 0.0;
            for s in scores.iter_mut() {
                *s = (*s - max).exp();
                sum += *s;
            }
            let o = &mut out[h * head_dim..(h + 1) * head_dim];
            o.fill(0.0);
            for (j, s) in scores.iter().enumerate() {
                let v = &qkv[base + j * 3 * d + 2 * d + h * head_dim..][..head_dim];
                for (oc, vc) in o.iter_mut().zip(v) {
                    *oc += s / sum * vc;
                }
            }
        }
    });
}

impl CpuOp for Attention {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let qkv = v.get(self.qkv);
        attention(qkv, y, self.tokens, self.heads, self.head_dim, self.causal);
    }
}
