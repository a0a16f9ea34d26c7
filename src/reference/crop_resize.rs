//! Crops cut out of frames and resized, as OpenCV's INTER_LINEAR does:
//! `frames [F, H, W, 3]`, one `table` row per crop (`ops::CropRow`: its
//! frame, source rectangle, target rectangle and grey rectangle) →
//! `y [crops, size, size, 3]`. Target pixel (dx, dy) of a crop samples its
//! source rectangle bilinearly at `(d + ½) · src/dst − ½` along each axis
//! ([`tap`]); output pixels outside the target rectangle are 0, frame
//! pixels inside the grey rectangle read as 128/255.

use super::{ReferenceOp, Values};
use crate::ops::{CropResize, CROP_ROW};

/// Where output pixel `d` of a `dst`-wide target samples a `src`-wide source:
/// the left tap and the weight of the right one. Half-pixel centres; a tap
/// left of 0 or at the last pixel clamps with weight 0 (OpenCV's rule).
pub fn tap(d: usize, src: usize, dst: usize) -> (usize, f32) {
    let f = (d as f32 + 0.5) * (src as f32 / dst as f32) - 0.5;
    let s = f.floor();
    let (mut s, mut a) = (s as i64, f - s);
    if s < 0 {
        s = 0;
        a = 0.0;
    }
    if s >= src as i64 - 1 {
        s = src as i64 - 1;
        a = 0.0;
    }
    (s as usize, a)
}

/// One crop, described by its table row `r`, into `out [size, size, 3]`.
fn crop(op: &CropResize, frames: &[f32], r: &[f32], out: &mut [f32]) {
    let (h, w, s) = (op.height, op.width, op.size);
    let u = |i: usize| r[i] as usize;
    let frame = &frames[u(0) * h * w * 3..(u(0) + 1) * h * w * 3];
    let [sx, sy, sw, sh] = [u(1), u(2), u(3), u(4)];
    let [ox, oy, rw, rh] = [u(5), u(6), u(7), u(8)];
    let [gx0, gy0, gx1, gy1] = [u(9), u(10), u(11), u(12)];
    let px = |x: usize, y: usize, ch: usize| {
        if x >= gx0 && x < gx1 && y >= gy0 && y < gy1 {
            128.0 / 255.0
        } else {
            frame[(y * w + x) * 3 + ch]
        }
    };
    for dy in 0..rh {
        let (y0, ay) = tap(dy, sh, rh);
        let y1 = (y0 + 1).min(sh - 1);
        for dx in 0..rw {
            let (x0, ax) = tap(dx, sw, rw);
            let x1 = (x0 + 1).min(sw - 1);
            let o = ((oy + dy) * s + ox + dx) * 3;
            for ch in 0..3 {
                let top = px(sx + x0, sy + y0, ch) * (1.0 - ax) + px(sx + x1, sy + y0, ch) * ax;
                let bottom = px(sx + x0, sy + y1, ch) * (1.0 - ax) + px(sx + x1, sy + y1, ch) * ax;
                out[o + ch] = top * (1.0 - ay) + bottom * ay;
            }
        }
    }
}

/// Every crop of `table` (see the module's doc); `y` must be zeroed.
pub fn crop_resize(op: &CropResize, frames: &[f32], table: &[f32], y: &mut [f32]) {
    let per = op.size * op.size * 3;
    for c in 0..op.crops {
        let r = &table[c * CROP_ROW..(c + 1) * CROP_ROW];
        crop(op, frames, r, &mut y[c * per..(c + 1) * per]);
    }
}

impl ReferenceOp for CropResize {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        crop_resize(self, v.get(self.frames), v.get(self.table), y);
    }
}
