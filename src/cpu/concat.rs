//! Strided copies: concatenation, CLS prepending, token selection.

use super::{CpuOp, Values};
use crate::ops::{Concat, CopyPart};

/// One part of a `Concat`: see [`CopyPart`].
pub fn copy_part(src: &[f32], part: &CopyPart, y: &mut [f32], groups: usize, out_width: usize) {
    if out_width == 0 {
        return;
    }
    for (g, out) in y.chunks_mut(out_width).take(groups).enumerate() {
        copy_group(src, part, g, out);
    }
}

/// Group `g` of `part` into its output row `out` (`out_width` values).
fn copy_group(src: &[f32], part: &CopyPart, g: usize, out: &mut [f32]) {
    let s = g * part.src_stride + part.src_offset;
    out[part.dst_offset..part.dst_offset + part.len].copy_from_slice(&src[s..s + part.len]);
}

impl CpuOp for Concat {
    /// Output row by output row (a pixel's channels, in NHWC), on every core
    /// where the copy is large enough to share.
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let y = &mut y[..self.groups * self.out_width];
        let srcs: Vec<&[f32]> = self.parts.iter().map(|p| v.get(p.src)).collect();
        super::for_rows(y, self.out_width, y.len(), |g, out| {
            for (p, src) in self.parts.iter().zip(&srcs) {
                copy_group(src, p, g, out);
            }
        });
    }
}
