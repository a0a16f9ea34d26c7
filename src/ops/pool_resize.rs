use super::conv2d::{check_window, window_out};
use super::{product, Need, OpInfo, ValueId};

/// Max over `kernel` windows of channels-last images, stride `stride`,
/// padding that never wins (−∞): `y [batch, oh, ow, channels]`.
#[derive(Clone, Debug, PartialEq)]
pub struct MaxPool2d {
    /// Input `[batch, height, width, channels]`.
    pub x: ValueId,
    /// Output `[batch, oh, ow, channels]`.
    pub y: ValueId,
    /// Images.
    pub batch: usize,
    /// Input height.
    pub height: usize,
    /// Input width.
    pub width: usize,
    /// Channels.
    pub channels: usize,
    /// `[kh, kw]`.
    pub kernel: [usize; 2],
    /// `[sh, sw]`.
    pub stride: [usize; 2],
    /// `[top, left, bottom, right]`.
    pub pad: [usize; 4],
}

impl MaxPool2d {
    /// `[oh, ow]`, as for a convolution.
    pub fn out_size(&self) -> [usize; 2] {
        window_out(
            [self.height, self.width],
            self.kernel,
            self.stride,
            self.pad,
        )
    }
}

impl OpInfo for MaxPool2d {
    fn name(&self) -> &'static str {
        "max_pool2d"
    }
    fn reads(&self) -> Vec<Need> {
        vec![Need::Exactly(
            self.x,
            product(&[self.batch, self.height, self.width, self.channels]) as usize,
        )]
    }
    fn output(&self) -> (ValueId, usize) {
        let [oh, ow] = self.out_size();
        (
            self.y,
            product(&[self.batch, oh, ow, self.channels]) as usize,
        )
    }
    fn flops(&self) -> u64 {
        let [oh, ow] = self.out_size();
        product(&[
            self.batch,
            oh,
            ow,
            self.channels,
            self.kernel[0],
            self.kernel[1],
        ])
    }
    fn check(&self) -> std::result::Result<(), String> {
        check_window(
            [self.height, self.width],
            self.kernel,
            self.stride,
            self.pad,
        )
    }
}

/// How [`Resize2d`] samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResizeMode {
    /// The source pixel ⌊(o + ½)·in/out⌋ (TF's `half_pixel_centers`).
    Nearest,
    /// Bilinear between the pixels around (o + ½)·in/out − ½, edges clamped
    /// (TF's `ResizeBilinear` with `half_pixel_centers`, OpenCV's INTER_LINEAR).
    Bilinear,
}

/// The two source indices along an axis and the weight of the second, for
/// output `o` of `out` samples over `len` ([`ResizeMode::Bilinear`]'s
/// geometry: half-pixel centres, edges clamped). Both backends' CPU code
/// take their taps from here.
pub fn bilinear_taps(o: usize, out: usize, len: usize) -> (usize, usize, f32) {
    let src = (o as f32 + 0.5) * len as f32 / out as f32 - 0.5;
    let f = src.floor();
    let lo = (f.max(0.0) as usize).min(len - 1);
    let hi = ((f + 1.0).max(0.0) as usize).min(len - 1);
    (lo, hi, src - f)
}

/// The source index of output `o` of `out` samples over `len`
/// ([`ResizeMode::Nearest`]'s geometry: half-pixel centres).
pub fn nearest_tap(o: usize, out: usize, len: usize) -> usize {
    (((o as f32 + 0.5) * len as f32 / out as f32).floor() as usize).min(len - 1)
}

/// Channels-last images resized to `[out_height, out_width]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Resize2d {
    /// Input `[batch, height, width, channels]`.
    pub x: ValueId,
    /// Output `[batch, out_height, out_width, channels]`.
    pub y: ValueId,
    /// Images.
    pub batch: usize,
    /// Input height.
    pub height: usize,
    /// Input width.
    pub width: usize,
    /// Channels.
    pub channels: usize,
    /// Output `[height, width]`.
    pub out: [usize; 2],
    /// Sampling.
    pub mode: ResizeMode,
}

impl OpInfo for Resize2d {
    fn name(&self) -> &'static str {
        "resize2d"
    }
    fn reads(&self) -> Vec<Need> {
        vec![Need::Exactly(
            self.x,
            product(&[self.batch, self.height, self.width, self.channels]) as usize,
        )]
    }
    fn output(&self) -> (ValueId, usize) {
        (
            self.y,
            product(&[self.batch, self.out[0], self.out[1], self.channels]) as usize,
        )
    }
    fn flops(&self) -> u64 {
        8 * product(&[self.batch, self.out[0], self.out[1], self.channels])
    }
    fn check(&self) -> std::result::Result<(), String> {
        if self.height == 0 || self.width == 0 || self.out.contains(&0) {
            return Err(format!(
                "sizes {}x{} -> {:?} must not be empty",
                self.height, self.width, self.out
            ));
        }
        Ok(())
    }
}
