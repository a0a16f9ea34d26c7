use super::{product, Need, OpInfo, Patchify, ValueId};

/// The tubelet embedding as one op: [`Patchify`] then a linear layer,
/// `y [rows, d] = patches(x) · wᵀ + bias`, without the patches in memory
/// where the backend can read the tubelets in place (the CPU in slabs, the
/// GPU's subgroup kernel); otherwise the two halves run in turn through
/// scratch. `w` is `[d, kt·kh·kw·3]`, the Conv3d weight in pixel order
/// ([`Patchify::pixel_order_weight`]).
#[derive(Clone, Debug, PartialEq)]
pub struct PatchEmbed {
    /// Input `[batch, frames, height, width, 3]`.
    pub x: ValueId,
    /// Weight `[d, kt·kh·kw·3]`.
    pub w: ValueId,
    /// Bias `[d]`, if any.
    pub bias: Option<ValueId>,
    /// Output `[rows, d]`, rows in [`Patchify`]'s token order.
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
    /// Output width.
    pub d: usize,
}

impl PatchEmbed {
    /// The patchify half, writing the patches into `y`.
    pub fn patchify(&self, y: ValueId) -> Patchify {
        Patchify {
            x: self.x,
            y,
            batch: self.batch,
            frames: self.frames,
            height: self.height,
            width: self.width,
            tubelet: self.tubelet,
        }
    }
    /// Tokens over all clips: the rows of `y`.
    pub fn rows(&self) -> usize {
        self.batch * self.patchify(self.y).grid().iter().product::<usize>()
    }
    /// Values per tubelet: the width of a patch row.
    pub fn cols(&self) -> usize {
        let [kt, kh, kw] = self.tubelet;
        3 * kt * kh * kw
    }
}

impl OpInfo for PatchEmbed {
    fn name(&self) -> &'static str {
        "patch_embed"
    }
    fn reads(&self) -> Vec<Need> {
        let mut v = vec![
            Need::Exactly(self.x, self.patchify(self.y).len()),
            Need::Exactly(self.w, self.d * self.cols()),
        ];
        v.extend(self.bias.map(|b| Need::Exactly(b, self.d)));
        v
    }
    fn output(&self) -> (ValueId, usize) {
        (self.y, self.rows() * self.d)
    }
    fn flops(&self) -> u64 {
        2 * product(&[self.rows(), self.cols(), self.d])
    }
    fn check(&self) -> std::result::Result<(), String> {
        let [kt, kh, kw] = self.tubelet;
        let fits = kt > 0
            && kh > 0
            && kw > 0
            && self.frames.is_multiple_of(kt)
            && self.height.is_multiple_of(kh)
            && self.width.is_multiple_of(kw);
        if fits {
            Ok(())
        } else {
            Err(format!(
                "tubelet {:?} does not divide the clip {}x{}x{}",
                self.tubelet, self.frames, self.height, self.width
            ))
        }
    }
}
