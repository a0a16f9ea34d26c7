use super::{Need, OpInfo, ValueId};

/// The im2col half of the tubelet embedding: `x [batch, frames, height,
/// width, 3]` into `y [batch·nt·nh·nw, 3·kt·kh·kw]` rows (t' slowest; columns
/// in PyTorch Conv3d weight order c, a, b, e), so a [`super::Linear`]
/// finishes the convolution. The sizes divide by the tubelet (config checks it).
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
