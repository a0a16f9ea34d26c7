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

/// The fast path: per (group, head), scores = q·kᵀ and out = softmax·v as
/// two GEMMs (the `gemm` crate, reading q, k and v in place at their 3d row
/// stride), (group, head) pairs in parallel. No allocation per query row;
/// causal scores above the diagonal are set to −∞ before the softmax.
/// Tested against [`attention`].
#[allow(clippy::too_many_arguments)]
pub fn attention_gemm(
    qkv: &[f32],
    y: &mut [f32],
    groups: usize,
    tokens: usize,
    heads: usize,
    head_dim: usize,
    causal: bool,
) {
    let d = heads * head_dim;
    let n = tokens;
    assert!(qkv.len() >= groups * n * 3 * d && y.len() >= groups * n * d);
    let scale = 1.0 / (head_dim as f32).sqrt();
    let outs: Vec<Vec<f32>> = (0..groups * heads)
        .into_par_iter()
        .map(|gh| {
            let (g, h) = (gh / heads, gh % heads);
            let base = g * n * 3 * d + h * head_dim;
            let mut scores = vec![0f32; n * n];
            let mut out = vec![0f32; n * head_dim];
            // SAFETY: q, k and v are read at offsets base, base + d, base + 2d
            // with row stride 3d over n rows of head_dim columns, inside the
            // asserted length; scores and out are this task's own buffers.
            unsafe {
                gemm::gemm(
                    n,
                    n,
                    head_dim,
                    scores.as_mut_ptr(),
                    1,
                    n as isize,
                    false,
                    qkv.as_ptr().add(base),
                    1,
                    (3 * d) as isize,
                    qkv.as_ptr().add(base + d),
                    (3 * d) as isize,
                    1,
                    0.0,
                    scale,
                    false,
                    false,
                    false,
                    gemm::Parallelism::None,
                );
            }
            for (i, row) in scores.chunks_mut(n).enumerate() {
                if causal {
                    row[i + 1..].fill(f32::NEG_INFINITY);
                }
                let max = row.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
                let mut sum = 0.0;
                for s in row.iter_mut() {
                    *s = (*s - max).exp();
                    sum += *s;
                }
                let inv = 1.0 / sum;
                row.iter_mut().for_each(|s| *s *= inv);
            }
            // SAFETY: as above; v at base + 2d, row stride 3d.
            unsafe {
                gemm::gemm(
                    n,
                    head_dim,
                    n,
                    out.as_mut_ptr(),
                    1,
                    head_dim as isize,
                    false,
                    scores.as_ptr(),
                    1,
                    n as isize,
                    qkv.as_ptr().add(base + 2 * d),
                    1,
                    (3 * d) as isize,
                    0.0,
                    1.0,
                    false,
                    false,
                    false,
                    gemm::Parallelism::None,
                );
            }
            out
        })
        .collect();
    for (gh, out) in outs.iter().enumerate() {
        let (g, h) = (gh / heads, gh % heads);
        for (t, row) in out.chunks(head_dim).enumerate() {
            let at = (g * n + t) * d + h * head_dim;
            y[at..at + head_dim].copy_from_slice(row);
        }
    }
}

/// Below this many score multiply-adds per head the reference loop is faster.
const GEMM_WORK: usize = 4096;

impl CpuOp for Attention {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let qkv = v.get(self.qkv);
        if self.tokens * self.tokens * self.head_dim >= GEMM_WORK {
            attention_gemm(
                qkv,
                y,
                self.groups,
                self.tokens,
                self.heads,
                self.head_dim,
                self.causal,
            );
        } else {
            attention(qkv, y, self.tokens, self.heads, self.head_dim, self.causal);
        }
    }
}
