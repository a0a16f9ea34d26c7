//! MoveNet's single-pose decoding, as its TF.js graph computes it after the
//! heads (`docs/POSE.md`): the person is the centre cell with the highest
//! weighted centre score; each keypoint is regressed from that cell, then
//! moved to the heatmap cell that best trades heat against distance from
//! the regressed point, and refined by that cell's offset. On the CPU: a
//! few thousand cells per crop.

/// One crop's head outputs, each `[cells, cells, channels]` row-major.
#[derive(Clone, Copy, Debug)]
pub struct CropHeads<'a> {
    /// 17 sigmoid scores per cell.
    pub heatmap: &'a [f32],
    /// 1 sigmoid score per cell.
    pub center: &'a [f32],
    /// 34 per cell: (dy, dx) per keypoint, in cells.
    pub regress: &'a [f32],
    /// 34 per cell: (dy, dx) per keypoint, sub-cell.
    pub offset: &'a [f32],
}

/// The decoding's constants (from the file).
#[derive(Clone, Copy, Debug)]
pub struct DecodeConsts<'a> {
    /// Cells per side.
    pub cells: usize,
    /// `[cells, cells]`, multiplies the centre scores.
    pub center_weight: &'a [f32],
    /// Added to distances.
    pub distance_bias: f32,
    /// Cells → unit square.
    pub output_scale: f32,
}

/// The index of the largest value, the first of equals (TF's ArgMax).
fn argmax(values: impl Iterator<Item = f32>) -> usize {
    let mut best = (0, f32::NEG_INFINITY);
    for (i, v) in values.enumerate() {
        if v > best.1 {
            best = (i, v);
        }
    }
    best.0
}

/// Per keypoint `[y, x, score]`, y and x in the crop's unit square (the
/// TF.js graph's output rows).
pub fn decode(h: &CropHeads<'_>, c: &DecodeConsts<'_>) -> [[f32; 3]; 17] {
    let n = c.cells;
    let at = argmax(h.center.iter().zip(c.center_weight).map(|(&s, &w)| s * w));
    let (cy, cx) = (at / n, at % n);
    let mut out = [[0f32; 3]; 17];
    for (j, row) in out.iter_mut().enumerate() {
        let reg = &h.regress[at * 34 + 2 * j..at * 34 + 2 * j + 2];
        let (ry, rx) = (cy as f32 + reg[0], cx as f32 + reg[1]);
        let best = argmax((0..n * n).map(|i| {
            let (dy, dx) = ((i / n) as f32 - ry, (i % n) as f32 - rx);
            let d = (dy * dy + dx * dx).sqrt() + c.distance_bias;
            h.heatmap[i * 17 + j] / d
        }));
        let off = &h.offset[best * 34 + 2 * j..best * 34 + 2 * j + 2];
        *row = [
            ((best / n) as f32 + off[0]) * c.output_scale,
            ((best % n) as f32 + off[1]) * c.output_scale,
            h.heatmap[best * 17 + j],
        ];
    }
    out
}
