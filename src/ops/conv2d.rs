use super::{product, Need, OpInfo, ValueId};

/// The activation a convolution fuses (the detector's: NanoDet uses
/// LeakyReLU, others ReLU or SiLU).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ConvActivation {
    /// None.
    None,
    /// max(x, 0).
    Relu,
    /// x for x ≥ 0, `slope · x` below.
    LeakyRelu(f32),
    /// x · sigmoid(x).
    Silu,
}

/// 2-D convolution over channels-last images, with explicit padding and
/// groups (groups = channels is depthwise):
/// `y[b, oy, ox, co] = act(bias[co] + Σ x[b, oy·sh + ky − top, ox·sw + kx − left, g·cin/G + ci] · w[co, ky, kx, ci])`,
/// g the group of `co`, out-of-image pixels zero.
#[derive(Clone, Debug, PartialEq)]
pub struct Conv2d {
    /// Input `[batch, height, width, cin]`.
    pub x: ValueId,
    /// Weight `[cout, kh, kw, cin / groups]`.
    pub w: ValueId,
    /// Bias `[cout]`, if any (batch norm folds into weight and bias at load time).
    pub bias: Option<ValueId>,
    /// Output `[batch, out_height, out_width, cout]`.
    pub y: ValueId,
    /// Images.
    pub batch: usize,
    /// Input height.
    pub height: usize,
    /// Input width.
    pub width: usize,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// `[kh, kw]`.
    pub kernel: [usize; 2],
    /// `[sh, sw]`.
    pub stride: [usize; 2],
    /// `[top, left, bottom, right]` zero rows and columns.
    pub pad: [usize; 4],
    /// Channel groups: cin and cout are multiples of it.
    pub groups: usize,
    /// Applied after the bias.
    pub act: ConvActivation,
}

impl Conv2d {
    /// `[out_height, out_width]`: ⌊(H + top + bottom − kh) / sh⌋ + 1, and the same across.
    pub fn out_size(&self) -> [usize; 2] {
        let [kh, kw] = self.kernel;
        let [sh, sw] = self.stride;
        let h = self.height + self.pad[0] + self.pad[2];
        let w = self.width + self.pad[1] + self.pad[3];
        [
            h.checked_sub(kh).map_or(0, |v| v / sh.max(1) + 1),
            w.checked_sub(kw).map_or(0, |v| v / sw.max(1) + 1),
        ]
    }

    /// Input channels each output channel reads.
    pub fn group_cin(&self) -> usize {
        self.cin / self.groups.max(1)
    }
}

impl OpInfo for Conv2d {
    fn name(&self) -> &'static str {
        "conv2d"
    }
    fn reads(&self) -> Vec<Need> {
        let [kh, kw] = self.kernel;
        let mut v = vec![
            Need::Exactly(
                self.x,
                product(&[self.batch, self.height, self.width, self.cin]) as usize,
            ),
            Need::Exactly(
                self.w,
                product(&[self.cout, kh, kw, self.group_cin()]) as usize,
            ),
        ];
        v.extend(self.bias.map(|b| Need::Exactly(b, self.cout)));
        v
    }
    fn output(&self) -> (ValueId, usize) {
        let [oh, ow] = self.out_size();
        (self.y, product(&[self.batch, oh, ow, self.cout]) as usize)
    }
    fn check(&self) -> std::result::Result<(), String> {
        let [kh, kw] = self.kernel;
        let [sh, sw] = self.stride;
        if self.groups == 0
            || !self.cin.is_multiple_of(self.groups)
            || !self.cout.is_multiple_of(self.groups)
        {
            return Err(format!(
                "groups {} must divide both cin {} and cout {}",
                self.groups, self.cin, self.cout
            ));
        }
        if kh == 0 || kw == 0 || sh == 0 || sw == 0 {
            return Err(format!(
                "kernel {:?} and stride {:?} must be at least 1",
                self.kernel, self.stride
            ));
        }
        if self.pad[0] >= kh || self.pad[2] >= kh || self.pad[1] >= kw || self.pad[3] >= kw {
            return Err(format!(
                "padding {:?} must be smaller than the kernel {:?}",
                self.pad, self.kernel
            ));
        }
        if self.out_size().contains(&0) {
            return Err(format!(
                "a {}x{} image with padding {:?} is smaller than the kernel {:?}",
                self.height, self.width, self.pad, self.kernel
            ));
        }
        Ok(())
    }
    fn flops(&self) -> u64 {
        let [oh, ow] = self.out_size();
        let [kh, kw] = self.kernel;
        2 * product(&[self.batch, oh, ow, self.cout, kh, kw, self.group_cin()])
    }
}
