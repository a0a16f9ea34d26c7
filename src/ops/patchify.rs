use super::{Need, OpInfo, ValueId};

/// The im2col half of the tubelet embedding: `x [batch, frames, height,
/// width, 3]` into `y [batch·nt·nh·nw, kt·kh·kw·3]` rows (t' slowest), each
/// row a tubelet's pixels in memory order (a, b, e, c): runs of `3·kw`
/// contiguous values, so both backends copy runs instead of single values.
/// A [`super::Linear`] whose weight is the Conv3d weight with its columns in
/// that order ([`Patchify::pixel_order_weight`]) finishes the convolution.
/// The sizes divide by the tubelet (config checks it).
#[derive(Clone, Debug, PartialEq)]
pub struct Patchify {
    /// Input `[batch, frames, height, width, 3]`.
    pub x: ValueId,
    /// Output `[batch·nt·nh·nw, 3·kt·kh·kw]`.
    pub y: ValueId,
    /// Clips.
    pub batch: usize,
    /// Frames per clip.
    pub frames: usize,
    /// Rows per frame.
    pub height: usize,
    /// Columns per frame.
    pub width: usize,
    /// `[kt, kh, kw]`.
    pub tubelet: [usize; 3],
}

impl Patchify {
    pub(crate) fn len(&self) -> usize {
        self.batch * self.frames * self.height * self.width * 3
    }
    /// Tokens per clip along (t, h, w).
    pub fn grid(&self) -> [usize; 3] {
        let [kt, kh, kw] = self.tubelet;
        [self.frames / kt, self.height / kh, self.width / kw]
    }
}

impl Patchify {
    /// PyTorch Conv3d weights `[d, 3, kt, kh, kw]` (columns c, a, b, e) as
    /// the `[d, kt·kh·kw·3]` weight of the linear layer after [`Patchify`]
    /// (columns a, b, e, c).
    pub fn pixel_order_weight(w: &[f32], d: usize, tubelet: [usize; 3]) -> Vec<f32> {
        let [kt, kh, kw] = tubelet;
        let plane = kt * kh * kw;
        let mut out = vec![0.0; d * 3 * plane];
        for (row_out, row_in) in out.chunks_mut(3 * plane).zip(w.chunks(3 * plane)) {
            for (i, &v) in row_in.iter().enumerate() {
                let (c, pixel) = (i / plane, i % plane);
                row_out[pixel * 3 + c] = v;
            }
        }
        out
    }
}

impl OpInfo for Patchify {
    fn name(&self) -> &'static str {
        "patchify"
    }
    fn reads(&self) -> Vec<Need> {
        vec![Need::Exactly(self.x, self.len())]
    }
    fn output(&self) -> (ValueId, usize) {
        let [kt, kh, kw] = self.tubelet;
        let cols = 3 * kt * kh * kw;
        (
            self.y,
            self.batch * self.grid().iter().product::<usize>() * cols,
        )
    }
    fn flops(&self) -> u64 {
        0
    }
}
