//! Pooling and data movement.

use crate::ops::CopyPart;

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

/// One part of a `Concat`: see [`CopyPart`].
pub fn copy_part(src: &[f32], part: &CopyPart, y: &mut [f32], groups: usize, out_width: usize) {
    for g in 0..groups {
        let s = g * part.src_stride + part.src_offset;
        let d = g * out_width + part.dst_offset;
        y[d..d + part.len].copy_from_slice(&src[s..s + part.len]);
    }
}
