//! Strided copies into `y [groups, out_width]`: for each part, in order,
//! `y[g·out_width + dst_offset + j] = src[g·src_stride + src_offset + j]`
//! for `j < len` (concatenation along any axis, CLS tokens, token
//! selection). Output values no part writes stay 0.

use super::{ReferenceOp, Values};
use crate::ops::{Concat, CopyPart};

/// One part of a `Concat` into `y` (see the module's doc).
pub fn copy_part(src: &[f32], part: &CopyPart, y: &mut [f32], groups: usize, out_width: usize) {
    for g in 0..groups {
        for j in 0..part.len {
            y[g * out_width + part.dst_offset + j] = src[g * part.src_stride + part.src_offset + j];
        }
    }
}

impl ReferenceOp for Concat {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        for p in &self.parts {
            copy_part(v.get(p.src), p, y, self.groups, self.out_width);
        }
    }
}
