//! Strided copies: concatenation, CLS prepending, token selection.

use super::{CpuOp, Values};
use crate::ops::{Concat, CopyPart};

/// One part of a `Concat`: see [`CopyPart`].
pub fn copy_part(src: &[f32], part: &CopyPart, y: &mut [f32], groups: usize, out_width: usize) {
    for g in 0..groups {
        let s = g * part.src_stride + part.src_offset;
        let d = g * out_width + part.dst_offset;
        y[d..d + part.len].copy_from_slice(&src[s..s + part.len]);
    }
}

impl CpuOp for Concat {
    /// Output row by output row (a pixel's channels, in NHWC), on every core
    /// where the copy is large enough to share.
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let y = &mut y[..self.groups * self.out_width];
        let srcs: Vec<&[f32]> = self.parts.iter().map(|p| v.get(p.src)).collect();
        super::for_rows(y, self.out_width, y.len(), |g, out| {
            for (p, src) in self.parts.iter().zip(&srcs) {
                let s = g * p.src_stride + p.src_offset;
                out[p.dst_offset..p.dst_offset + p.len].copy_from_slice(&src[s..s + p.len]);
            }
        });
    }
}
