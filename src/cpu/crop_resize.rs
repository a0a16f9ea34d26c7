//! Crops and bilinear resizes, as OpenCV's INTER_LINEAR computes them
//! (`reference::crop_resize`, whose arithmetic this repeats operation for
//! operation, so the two agree to the bit): each target column's taps and
//! weight worked out once per crop instead of once per pixel and channel,
//! each target row blending two source rows, rows spread over the cores.
//! Crops with a grey rectangle run the reference's per-pixel test.
//! `tests/reference.rs` holds it to the reference.

use super::{CpuOp, Values};
use crate::ops::{CropResize, CROP_ROW};
use crate::reference::crop_resize::tap;

impl CpuOp for CropResize {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        crop_resize(self, v.get(self.frames), v.get(self.table), y);
    }
}

/// Every crop of `table` into `y` (`[crops, size, size, 3]`), zeros
/// outside each crop's target rectangle.
///
/// # Panics
/// When a slice is shorter than the op's shapes say, or a table row points
/// outside its frame (the graph checks the shapes; the crop tables are made
/// by `CropRow::encode` from rectangles inside the frame).
pub fn crop_resize(op: &CropResize, frames: &[f32], table: &[f32], y: &mut [f32]) {
    let per = op.size * op.size * 3;
    let y = &mut y[..op.crops * per];
    y.fill(0.0);
    let rows: Vec<Row> = (0..op.crops)
        .map(|c| Row::of(op, &table[c * CROP_ROW..(c + 1) * CROP_ROW]))
        .collect();
    if rows.iter().any(|r| r.grey.is_some()) {
        crate::reference::crop_resize::crop_resize(op, frames, table, y);
        return;
    }
    let columns: Vec<Vec<(usize, usize, f32)>> = rows.iter().map(Row::columns).collect();
    let line = op.size * 3;
    super::for_rows(y, line, op.crops * per * 4, |r, out| {
        let (c, dy) = (r / op.size, r % op.size);
        let row = &rows[c];
        let [_, oy, _, rh] = row.dst;
        if (oy..oy + rh).contains(&dy) {
            let frame = &frames[row.frame * op.height * op.width * 3..][..op.height * op.width * 3];
            row.target_row(op.width, frame, &columns[c], dy - oy, out);
        }
    });
}

/// One crop's table row, decoded.
struct Row {
    frame: usize,
    src: [usize; 4],
    dst: [usize; 4],
    grey: Option<[usize; 4]>,
}

impl Row {
    fn of(op: &CropResize, r: &[f32]) -> Self {
        let u = |i: usize| r[i] as usize;
        let grey = [u(9), u(10), u(11), u(12)];
        let frame = u(0);
        assert!(
            frame < op.frame_count,
            "crop frame {frame} of {}",
            op.frame_count
        );
        let (src, dst) = ([u(1), u(2), u(3), u(4)], [u(5), u(6), u(7), u(8)]);
        assert!(src[0] + src[2] <= op.width && src[1] + src[3] <= op.height);
        assert!(dst[0] + dst[2] <= op.size && dst[1] + dst[3] <= op.size);
        Row {
            frame,
            src,
            dst,
            // An empty rectangle greys nothing.
            grey: (grey[0] < grey[2] && grey[1] < grey[3]).then_some(grey),
        }
    }

    /// Each target column's two source columns (frame pixels) and the
    /// right one's weight.
    fn columns(&self) -> Vec<(usize, usize, f32)> {
        let ([sx, _, sw, _], rw) = (self.src, self.dst[2]);
        (0..rw)
            .map(|dx| {
                let (x0, ax) = tap(dx, sw, rw);
                (sx + x0, sx + (x0 + 1).min(sw - 1), ax)
            })
            .collect()
    }

    /// Target row `dy` (of the target rectangle) into the output row `out`.
    fn target_row(
        &self,
        width: usize,
        frame: &[f32],
        columns: &[(usize, usize, f32)],
        dy: usize,
        out: &mut [f32],
    ) {
        let [_, sy, _, sh] = self.src;
        let (y0, ay) = tap(dy, sh, self.dst[3]);
        let y1 = (y0 + 1).min(sh - 1);
        let top = &frame[(sy + y0) * width * 3..][..width * 3];
        let bottom = &frame[(sy + y1) * width * 3..][..width * 3];
        let out = &mut out[self.dst[0] * 3..][..columns.len() * 3];
        for (o, &(x0, x1, ax)) in out.chunks_exact_mut(3).zip(columns) {
            for (ch, o) in o.iter_mut().enumerate() {
                let (a, b) = (x0 * 3 + ch, x1 * 3 + ch);
                let t = top[a] * (1.0 - ax) + top[b] * ax;
                let u = bottom[a] * (1.0 - ax) + bottom[b] * ax;
                *o = t * (1.0 - ay) + u * ay;
            }
        }
    }
}
