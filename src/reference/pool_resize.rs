//! Max-pooling and resizing of channels-last images `[batch, H, W, c]`.
//! MaxPool2d: `y[b, oy, ox, c] = max over the window's taps inside the
//! image of x[b, oy·sh + ky − top, ox·sw + kx − left, c]` (padding ignored;
//! −∞ for a window of padding only), taps in (ky, kx) order. Resize2d to
//! `[oh, ow]` with half-pixel centres, edges clamped
//! (`ops::bilinear_taps`, `ops::nearest_tap`): nearest takes the tap's
//! pixel, bilinear `(1 − fy)·(x00·(1 − fx) + x01·fx) + fy·(x10·(1 − fx) + x11·fx)`.

use super::{ReferenceOp, Values};
use crate::ops::{bilinear_taps, nearest_tap, MaxPool2d, Resize2d, ResizeMode};

/// The input index of window position `i` after `pad`, if inside `len`.
fn inside(i: usize, pad: usize, len: usize) -> Option<usize> {
    i.checked_sub(pad).filter(|&i| i < len)
}

/// Output `[b, oy, ox, ch]` of a max-pool: the window's largest value.
fn window_max(op: &MaxPool2d, x: &[f32], [b, oy, ox, ch]: [usize; 4]) -> f32 {
    let mut m = f32::NEG_INFINITY;
    for ky in 0..op.kernel[0] {
        let Some(iy) = inside(oy * op.stride[0] + ky, op.pad[0], op.height) else {
            continue;
        };
        for kx in 0..op.kernel[1] {
            let Some(ix) = inside(ox * op.stride[1] + kx, op.pad[1], op.width) else {
                continue;
            };
            m = m.max(x[((b * op.height + iy) * op.width + ix) * op.channels + ch]);
        }
    }
    m
}

/// The max-pool: each output from its window (see the module's doc).
pub fn max_pool(op: &MaxPool2d, x: &[f32], y: &mut [f32]) {
    let [oh, ow] = op.out_size();
    let mut i = 0;
    for b in 0..op.batch {
        for oy in 0..oh {
            for ox in 0..ow {
                for ch in 0..op.channels {
                    y[i] = window_max(op, x, [b, oy, ox, ch]);
                    i += 1;
                }
            }
        }
    }
}

/// Output `[b, oy, ox, ch]` of a resize, from its taps.
fn sample(op: &Resize2d, x: &[f32], [b, oy, ox, ch]: [usize; 4]) -> f32 {
    let (h, w, c) = (op.height, op.width, op.channels);
    let at = |iy: usize, ix: usize| x[((b * h + iy) * w + ix) * c + ch];
    match op.mode {
        ResizeMode::Nearest => at(nearest_tap(oy, op.out[0], h), nearest_tap(ox, op.out[1], w)),
        ResizeMode::Bilinear => {
            let (y0, y1, fy) = bilinear_taps(oy, op.out[0], h);
            let (x0, x1, fx) = bilinear_taps(ox, op.out[1], w);
            let top = at(y0, x0) * (1.0 - fx) + at(y0, x1) * fx;
            let bottom = at(y1, x0) * (1.0 - fx) + at(y1, x1) * fx;
            top * (1.0 - fy) + bottom * fy
        }
    }
}

/// The resize: each output from its taps (see the module's doc).
pub fn resize(op: &Resize2d, x: &[f32], y: &mut [f32]) {
    let mut i = 0;
    for b in 0..op.batch {
        for oy in 0..op.out[0] {
            for ox in 0..op.out[1] {
                for ch in 0..op.channels {
                    y[i] = sample(op, x, [b, oy, ox, ch]);
                    i += 1;
                }
            }
        }
    }
}

impl ReferenceOp for MaxPool2d {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        max_pool(self, v.get(self.x), y);
    }
}

impl ReferenceOp for Resize2d {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        resize(self, v.get(self.x), y);
    }
}
