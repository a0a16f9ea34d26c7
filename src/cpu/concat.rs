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
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        for p in &self.parts {
            copy_part(v.get(p.src), p, y, self.groups, self.out_width);
        }
    }
}
