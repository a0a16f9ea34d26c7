use super::{Need, OpInfo, ValueId};

/// Floats per crop in a [`CropResize`] table.
pub const CROP_ROW: usize = 16;

/// Cuts and resizes crops out of frames, all in one op: `frames [F, H, W, 3]`
/// (pixel / 255), `table [n, CROP_ROW]` (one row per crop, see
/// [`CropRow`]), `y [n, size, size, 3]`. Each crop samples the source
/// rectangle bilinearly with half-pixel centres and OpenCV's edge rule
/// (INTER_LINEAR) into its target rectangle of the output; the rest of the
/// output is 0. Pixels inside a crop's grey rectangle read as 128/255 (the
/// `local_surround` input).
#[derive(Clone, Debug, PartialEq)]
pub struct CropResize {
    /// Frames `[frame_count, height, width, 3]`, pixel / 255.
    pub frames: ValueId,
    /// One row of `CROP_ROW` floats per crop (`CropRow::encode`).
    pub table: ValueId,
    /// Output `[crops, size, size, 3]`.
    pub y: ValueId,
    /// Frames in `frames`.
    pub frame_count: usize,
    /// Frame rows.
    pub height: usize,
    /// Frame columns.
    pub width: usize,
    /// Crops cut.
    pub crops: usize,
    /// Output side.
    pub size: usize,
}

/// One crop, as the table stores it (integers as f32, exact below 2^24).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CropRow {
    /// Which frame of `frames`.
    pub frame: usize,
    /// Source rectangle: left, top, width, height (pixels, inside the frame).
    pub src: [usize; 4],
    /// Target rectangle in the `size × size` output: left, top, width, height.
    pub dst: [usize; 4],
    /// Pixels x0..x1, y0..y1 of the frame that read as grey: `[x0, y0, x1, y1]`.
    pub grey: Option<[usize; 4]>,
}

impl CropRow {
    /// The row as the table holds it.
    pub fn encode(&self) -> [f32; CROP_ROW] {
        let mut r = [0f32; CROP_ROW];
        r[0] = self.frame as f32;
        for i in 0..4 {
            r[1 + i] = self.src[i] as f32;
            r[5 + i] = self.dst[i] as f32;
        }
        match self.grey {
            Some(g) => {
                for i in 0..4 {
                    r[9 + i] = g[i] as f32;
                }
            }
            // An empty rectangle: nothing is grey.
            None => r[9..13].copy_from_slice(&[0.0, 0.0, 0.0, 0.0]),
        }
        r
    }
}

impl OpInfo for CropResize {
    fn name(&self) -> &'static str {
        "crop_resize"
    }
    fn reads(&self) -> Vec<Need> {
        vec![
            Need::Exactly(self.frames, self.frame_count * self.height * self.width * 3),
            Need::Exactly(self.table, self.crops * CROP_ROW),
        ]
    }
    fn output(&self) -> (ValueId, usize) {
        (self.y, self.crops * self.size * self.size * 3)
    }
    fn flops(&self) -> u64 {
        // Four taps and their weights per output value.
        12 * (self.crops * self.size * self.size * 3) as u64
    }
}
