use super::{product, Need, OpInfo, ValueId};

/// The activation a convolution fuses (the detector's: NanoDet uses
/// LeakyReLU, others ReLU or SiLU).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ConvActivation {
    /// None.
    None,
    /// max(x, 0).
    Relu,
    /// min(max(x, 0), 6).
    Relu6,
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
        window_out(
            [self.height, self.width],
            self.kernel,
            self.stride,
            self.pad,
        )
    }

    /// Input channels each output channel reads.
    pub fn group_cin(&self) -> usize {
        self.cin / self.groups.max(1)
    }
}

/// `[oh, ow]` of a `kernel` window sliding by `stride` over a `size` image
/// with `pad` (`[top, left, bottom, right]`): ⌊(H + top + bottom − kh) / sh⌋ + 1
/// and the same across; 0 where the window does not fit.
pub(crate) fn window_out(
    size: [usize; 2],
    kernel: [usize; 2],
    stride: [usize; 2],
    pad: [usize; 4],
) -> [usize; 2] {
    let along = |len: usize, lo: usize, hi: usize, k: usize, s: usize| {
        (len + lo + hi)
            .checked_sub(k)
            .map_or(0, |v| v / s.max(1) + 1)
    };
    [
        along(size[0], pad[0], pad[2], kernel[0], stride[0]),
        along(size[1], pad[1], pad[3], kernel[1], stride[1]),
    ]
}

/// What is wrong with a sliding window's geometry, if anything (conv and pooling).
pub(crate) fn check_window(
    size: [usize; 2],
    kernel: [usize; 2],
    stride: [usize; 2],
    pad: [usize; 4],
) -> std::result::Result<(), String> {
    if kernel.contains(&0) || stride.contains(&0) {
        return Err(format!(
            "kernel {kernel:?} and stride {stride:?} must be at least 1"
        ));
    }
    if pad[0] >= kernel[0] || pad[2] >= kernel[0] || pad[1] >= kernel[1] || pad[3] >= kernel[1] {
        return Err(format!(
            "padding {pad:?} must be smaller than the kernel {kernel:?}"
        ));
    }
    if window_out(size, kernel, stride, pad).contains(&0) {
        return Err(format!(
            "a {}x{} image with padding {pad:?} is smaller than the kernel {kernel:?}",
            size[0], size[1]
        ));
    }
    Ok(())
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
        if self.groups == 0
            || !self.cin.is_multiple_of(self.groups)
            || !self.cout.is_multiple_of(self.groups)
        {
            return Err(format!(
                "groups {} must divide both cin {} and cout {}",
                self.groups, self.cin, self.cout
            ));
        }
        check_window(
            [self.height, self.width],
            self.kernel,
            self.stride,
            self.pad,
        )
    }
    fn flops(&self) -> u64 {
        let [oh, ow] = self.out_size();
        let [kh, kw] = self.kernel;
        2 * product(&[self.batch, oh, ow, self.cout, kh, kw, self.group_cin()])
    }
}
