//! Multi-head attention reference: scores, softmax with the max subtracted,
//! weighted sum of values; one (group, head, query) at a time.

use rayon::prelude::*;

use super::unary::exp_fast;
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

/// The fast path: per (group, head), S = Q·Kᵀ·scale and O = softmax(S)·V as
/// two GEMMs (`matrixmultiply`) reading Q, K and V in place at the 3d row stride,
/// the softmax in a loop the compiler vectorises. Heads run in parallel when
/// the op is big enough to pay for rayon's hand-off, one after the other
/// (with one pair of scratch buffers) below that.
///
/// # Panics
/// When `qkv` or `y` is shorter than the shape says.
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
    let head = |gh: usize, scores: &mut [f32], out: &mut [f32]| {
        one_head(qkv, gh, n, heads, head_dim, causal, scores, out)
    };
    let place = |y: &mut [f32], gh: usize, out: &[f32]| {
        let (g, h) = (gh / heads, gh % heads);
        for (t, row) in out.chunks(head_dim).enumerate() {
            let at = (g * n + t) * d + h * head_dim;
            y[at..at + head_dim].copy_from_slice(row);
        }
    };
    if groups * heads * n * n * head_dim < PARALLEL_WORK || groups * heads == 1 {
        let (mut scores, mut out) = (vec![0f32; n * n], vec![0f32; n * head_dim]);
        for gh in 0..groups * heads {
            head(gh, &mut scores, &mut out);
            place(y, gh, &out);
        }
        return;
    }
    let outs: Vec<Vec<f32>> = (0..groups * heads)
        .into_par_iter()
        .map_init(
            || vec![0f32; n * n],
            |scores, gh| {
                let mut out = vec![0f32; n * head_dim];
                head(gh, scores, &mut out);
                out
            },
        )
        .collect();
    for (gh, out) in outs.iter().enumerate() {
        place(y, gh, out);
    }
}

/// Below this many score multiply-adds in all, heads run on one thread.
const PARALLEL_WORK: usize = 1 << 17;

/// One (group, head): `out [n, head_dim]` from the 3d-strided Q, K, V.
#[allow(clippy::too_many_arguments)]
fn one_head(
    qkv: &[f32],
    gh: usize,
    n: usize,
    heads: usize,
    head_dim: usize,
    causal: bool,
    scores: &mut [f32],
    out: &mut [f32],
) {
    let d = heads * head_dim;
    let (g, h) = (gh / heads, gh % heads);
    let base = g * n * 3 * d + h * head_dim;
    let scale = 1.0 / (head_dim as f32).sqrt();
    // SAFETY (both calls): the caller checked qkv holds groups·n rows of 3d;
    // Q, K and V of this head start at base, base + d, base + 2d and span n
    // rows of stride 3d and head_dim columns; scores is n×n, out n×head_dim.
    unsafe {
        matrixmultiply::sgemm(
            n,
            head_dim,
            n,
            scale,
            qkv.as_ptr().add(base),
            (3 * d) as isize,
            1,
            qkv.as_ptr().add(base + d),
            1,
            (3 * d) as isize,
            0.0,
            scores.as_mut_ptr(),
            n as isize,
            1,
        );
    }
    softmax_rows(&mut scores[..n * n], n, causal);
    unsafe {
        matrixmultiply::sgemm(
            n,
            n,
            head_dim,
            1.0,
            scores.as_ptr(),
            n as isize,
            1,
            qkv.as_ptr().add(base + 2 * d),
            (3 * d) as isize,
            1,
            0.0,
            out.as_mut_ptr(),
            head_dim as isize,
            1,
        );
    }
}

super::wide_fn! {
    /// Each row of `n` scores → its softmax; causal rows keep keys 0..=i.
    fn softmax_rows(scores: &mut [f32], n: usize, causal: bool) {
        for (i, row) in scores.chunks_mut(n).enumerate() {
            if causal {
                row[i + 1..].fill(f32::NEG_INFINITY);
            }
            // A compare-and-select max vectorises; f32::max (NaN rules) does not.
            let max = row
                .iter()
                .fold(f32::NEG_INFINITY, |a, &b| if b > a { b } else { a });
            // Three loops: the exp one vectorises only without the running sum.
            row.iter_mut().for_each(|s| *s = exp_fast(*s - max));
            let inv = 1.0 / super::vector::sum(row);
            row.iter_mut().for_each(|s| *s *= inv);
        }
    }
}

impl CpuOp for Attention {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        attention_gemm(
            v.get(self.qkv),
            y,
            self.groups,
            self.tokens,
            self.heads,
            self.head_dim,
            self.causal,
        );
    }
}
