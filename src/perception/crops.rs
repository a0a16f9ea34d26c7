//! The geometry of the visual inputs (docs/FORMAT.md, "Visual inputs"): from
//! a pedestrian's box and the frame's size to the crop the `crop_resize` op
//! cuts. Computed in f64, as the PedestrianActionBenchmark's Python does.

use crate::config::VisualInput;
use crate::ops::CropRow;

/// A box `[x1, y1, x2, y2]` in pixels.
pub type BoxF = [f64; 4];

/// Steps 1-4: enlarge by 1.5 of the shorter side, clip, squarify, truncate.
/// Returns the crop `[x1, y1, x2, y2]` (columns x1..x2, rows y1..y2); a box
/// wider than the frame after squarifying is clamped at 0 on the left.
pub fn crop_box(b: BoxF, width: usize, height: usize) -> [usize; 4] {
    let (w, h) = (width as f64, height as f64);
    let [mut x1, mut y1, mut x2, mut y2] = b;
    let c = 1.5 * (x2 - x1).min(y2 - y1);
    let half = (c / 2.0).floor();
    x1 -= half;
    y1 -= half;
    x2 += half;
    y2 += half;
    x1 = x1.max(0.0);
    y1 = y1.max(0.0);
    x2 = x2.min(w - 1.0);
    y2 = y2.min(h - 1.0);
    let d = (y2 - y1) - (x2 - x1);
    x1 -= d / 2.0;
    x2 += d / 2.0;
    if x1 < 0.0 {
        x1 = 0.0;
    }
    if x2 > w {
        x1 -= x2 - w;
        x2 = w;
    }
    let t = |v: f64, hi: f64| v.clamp(0.0, hi).trunc() as usize;
    [t(x1, w), t(y1, h), t(x2, w), t(y2, h)]
}

/// Step 5: where a `w × h` crop lands in the `size × size` output.
pub fn pad_resize(w: usize, h: usize, size: usize) -> [usize; 4] {
    let m = w.max(h);
    if m == 0 {
        return [0; 4];
    }
    let k = size as f64 / m as f64;
    let (rw, rh) = (
        (w as f64 * k).floor() as usize,
        (h as f64 * k).floor() as usize,
    );
    [(size - rw) / 2, (size - rh) / 2, rw, rh]
}

/// The crop of one visual input for box `b` of frame `frame` (`width ×
/// height`), resized to `size`.
pub fn crop_row(
    input: VisualInput,
    b: BoxF,
    frame: usize,
    width: usize,
    height: usize,
    size: usize,
) -> CropRow {
    if input == VisualInput::GlobalContext {
        return CropRow {
            frame,
            src: [0, 0, width, height],
            dst: [0, 0, size, size],
            grey: None,
        };
    }
    let [x1, y1, x2, y2] = crop_box(b, width, height);
    let (cw, ch) = (x2.saturating_sub(x1), y2.saturating_sub(y1));
    let mut dst = pad_resize(cw, ch, size);
    if cw == 0 || ch == 0 {
        dst = [0; 4];
    }
    let grey = (input == VisualInput::LocalSurround).then(|| {
        let f = |v: f64, hi: usize| (v.max(0.0).floor() as usize).min(hi);
        [
            f(b[0], width),
            f(b[1], height),
            f(b[2], width),
            f(b[3], height),
        ]
    });
    CropRow {
        frame,
        src: [x1, y1, cw.max(1), ch.max(1)],
        dst,
        grey,
    }
}
