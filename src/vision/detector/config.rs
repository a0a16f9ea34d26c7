//! The detector config of a vitped-detector-1 file (`docs/DETECTOR.md`):
//! the input, a list of layers over named channels-last values, and the
//! GFL heads that read them. Checked whole before any graph is built.

use std::collections::BTreeMap;

use serde::Deserialize;

use crate::limits::{at_most, MAX_IMAGE_SIDE, MAX_LAYERS, MAX_WIDTH};

/// Layers of one detector (NanoDet-g has 55).
pub const MAX_DETECTOR_LAYERS: usize = 4 * MAX_LAYERS;
/// Classes of one detector (COCO has 80).
pub const MAX_CLASSES: usize = 4096;
/// Distance bins per box side, minus one (NanoDet's `reg_max`; 7 to 16 in practice).
pub const MAX_REG_MAX: usize = 64;

/// The network's input: an RGB image of a fixed size, `pixel · scale`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct InputSpec {
    /// The value the first layers read.
    pub name: String,
    /// Rows the network sees (frames are resized to it).
    pub height: usize,
    /// Columns the network sees.
    pub width: usize,
    /// 3 (RGB).
    pub channels: usize,
    /// Multiplies 0–255 pixel values (NanoDet here: 1/255).
    pub scale: f32,
    /// How frames are resized to the input: `bilinear-half-pixel` (the only one).
    pub resize: String,
}

/// A convolution's fused activation, as the file names it.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ActivationName {
    /// None.
    None,
    /// max(x, 0).
    Relu,
    /// min(max(x, 0), 6) (MobileNet's).
    Relu6,
    /// x or `slope · x` below zero.
    LeakyRelu,
    /// x · sigmoid(x).
    Silu,
}

/// Batch normalisation after a convolution, folded into its weight and bias
/// when the graph is built: `y = (z − mean) · scale / √(variance + epsilon) + offset`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BatchNormSpec {
    /// Tensor `[cout]`: the running mean.
    pub mean: String,
    /// Tensor `[cout]`: the running variance.
    pub variance: String,
    /// Tensor `[cout]` (γ), or ones.
    #[serde(default)]
    pub scale: Option<String>,
    /// Tensor `[cout]` (β), or zeros.
    #[serde(default)]
    pub offset: Option<String>,
    /// Added to the variance (PyTorch's default 1e-5).
    pub epsilon: f32,
}

/// One layer: reads named values, writes one.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(tag = "op", rename_all = "snake_case", deny_unknown_fields)]
pub enum Layer {
    /// 2-D convolution with bias and a fused activation.
    Conv2d {
        /// The value read.
        input: String,
        /// The value written.
        output: String,
        /// Tensor `[cout, kh, kw, cin / groups]`.
        weight: String,
        /// Tensor `[cout]`, if any.
        bias: Option<String>,
        /// `[sh, sw]`.
        stride: [usize; 2],
        /// `[top, left, bottom, right]` zero padding.
        pad: [usize; 4],
        /// Channel groups.
        groups: usize,
        /// After the bias.
        activation: ActivationName,
        /// LeakyReLU's negative slope.
        #[serde(default)]
        slope: Option<f32>,
        /// Batch norm between the convolution and the activation, folded at load time.
        #[serde(default)]
        batch_norm: Option<BatchNormSpec>,
        /// The TF.js node it came from (informative).
        #[serde(default)]
        tf_name: Option<String>,
    },
    /// Max pooling, padding that never wins.
    MaxPool2d {
        /// The value read.
        input: String,
        /// The value written.
        output: String,
        /// `[kh, kw]`.
        kernel: [usize; 2],
        /// `[sh, sw]`.
        stride: [usize; 2],
        /// `[top, left, bottom, right]`.
        pad: [usize; 4],
    },
    /// Channel concatenation of images of one size.
    Concat {
        /// The values read, in channel order.
        inputs: Vec<String>,
        /// The value written.
        output: String,
    },
    /// Bilinear resize with half-pixel centres.
    ResizeBilinear {
        /// The value read.
        input: String,
        /// The value written.
        output: String,
        /// `[height, width]` out.
        size: [usize; 2],
    },
    /// Elementwise sum of two values of one shape.
    Add {
        /// The two values read.
        inputs: Vec<String>,
        /// The value written.
        output: String,
    },
}

impl Layer {
    /// The value this layer writes.
    pub fn output(&self) -> &str {
        match self {
            Layer::Conv2d { output, .. }
            | Layer::MaxPool2d { output, .. }
            | Layer::Concat { output, .. }
            | Layer::ResizeBilinear { output, .. }
            | Layer::Add { output, .. } => output,
        }
    }
}

/// A GFL head: one convolution output whose channels are `classes` logits
/// then 4 × (`reg_max` + 1) distance-bin logits (left, top, right, bottom).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HeadSpec {
    /// The value read.
    pub input: String,
    /// Input pixels per cell.
    pub stride: usize,
    /// `[rows, columns]` of cells.
    pub cells: [usize; 2],
    /// Class logits per cell.
    pub classes: usize,
    /// Bins per side minus one; distances are in cells, 0 to `reg_max`.
    pub reg_max: usize,
    /// The TF.js outputs this head gives (scores, distance bins), informative.
    #[serde(default)]
    pub tfjs_outputs: Vec<String>,
}

impl HeadSpec {
    /// Channels of the head's convolution.
    pub fn channels(&self) -> usize {
        self.classes + 4 * (self.reg_max + 1)
    }
}

/// The whole `config` metadata string.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DetectorConfig {
    /// `nanodet-gfl`.
    pub kind: String,
    /// Where the weights came from.
    #[serde(default)]
    pub source: String,
    /// The input.
    pub input: InputSpec,
    /// In execution order.
    pub layers: Vec<Layer>,
    /// Finest stride first.
    pub heads: Vec<HeadSpec>,
    /// Class names, by index.
    pub classes: Vec<String>,
    /// A cell's centre in cells from its corner (NanoDet's GFL head: 0.5).
    pub center_offset: f32,
}

impl DetectorConfig {
    /// Parses and checks the config.
    ///
    /// # Errors
    /// A message naming the field that is wrong.
    pub fn parse(json: &str) -> Result<Self, String> {
        let c: DetectorConfig =
            serde_json::from_str(json).map_err(|e| format!("the detector config: {e}"))?;
        c.check()?;
        Ok(c)
    }

    fn check(&self) -> Result<(), String> {
        if self.kind != "nanodet-gfl" {
            return Err(format!(
                "kind `{}`: only `nanodet-gfl` detectors are known",
                self.kind
            ));
        }
        self.check_input()?;
        at_most(self.layers.len(), MAX_DETECTOR_LAYERS, "layers")?;
        at_most(self.classes.len(), MAX_CLASSES, "classes")?;
        if !self.center_offset.is_finite() || !(0.0..=1.0).contains(&self.center_offset) {
            return Err(format!(
                "center_offset {} must be within 0 to 1",
                self.center_offset
            ));
        }
        // Every value is written once, before it is read.
        let mut written: BTreeMap<&str, usize> = BTreeMap::new();
        written.insert(&self.input.name, usize::MAX);
        for (k, layer) in self.layers.iter().enumerate() {
            check_layer(k, layer, &written)?;
            if written.insert(layer.output(), k).is_some() {
                return Err(format!(
                    "layers[{k}] writes `{}`, which is already written",
                    layer.output()
                ));
            }
        }
        self.check_heads(&written)
    }

    fn check_input(&self) -> Result<(), String> {
        let i = &self.input;
        at_most(i.height, MAX_IMAGE_SIDE, "input.height")?;
        at_most(i.width, MAX_IMAGE_SIDE, "input.width")?;
        if i.height == 0 || i.width == 0 || i.channels != 3 {
            return Err(format!(
                "input: {}x{}x{}; an RGB image (3 channels) of at least 1x1 is expected",
                i.height, i.width, i.channels
            ));
        }
        if !i.scale.is_finite() || i.scale <= 0.0 {
            return Err(format!("input.scale {} must be positive", i.scale));
        }
        if i.resize != "bilinear-half-pixel" {
            return Err(format!(
                "input.resize `{}`: only `bilinear-half-pixel` is known",
                i.resize
            ));
        }
        Ok(())
    }

    fn check_heads(&self, written: &BTreeMap<&str, usize>) -> Result<(), String> {
        if self.heads.is_empty() {
            return Err("heads: a detector needs at least one head".into());
        }
        for (k, h) in self.heads.iter().enumerate() {
            if !written.contains_key(h.input.as_str()) {
                return Err(format!(
                    "heads[{k}] reads `{}`, which no layer writes",
                    h.input
                ));
            }
            if h.classes != self.classes.len() {
                return Err(format!(
                    "heads[{k}] has {} classes, the config names {}",
                    h.classes,
                    self.classes.len()
                ));
            }
            at_most(h.reg_max, MAX_REG_MAX, "heads.reg_max")?;
            at_most(h.channels(), MAX_WIDTH, "head channels")?;
            if h.stride == 0 || h.cells.contains(&0) {
                return Err(format!("heads[{k}]: stride and cells must be at least 1"));
            }
        }
        Ok(())
    }

    /// The index of the class named `name`.
    pub fn class(&self, name: &str) -> Option<usize> {
        self.classes.iter().position(|c| c == name)
    }
}

/// Layer `k` reads only values written before it, and its own fields are sound.
pub(crate) fn check_layer(
    k: usize,
    layer: &Layer,
    written: &BTreeMap<&str, usize>,
) -> Result<(), String> {
    let reads: Vec<&String> = match layer {
        Layer::Conv2d { input, .. }
        | Layer::MaxPool2d { input, .. }
        | Layer::ResizeBilinear { input, .. } => vec![input],
        Layer::Concat { inputs, .. } | Layer::Add { inputs, .. } => inputs.iter().collect(),
    };
    if let Some(r) = reads.iter().find(|r| !written.contains_key(r.as_str())) {
        return Err(format!(
            "layers[{k}] reads `{r}`, which no earlier layer writes"
        ));
    }
    match layer {
        Layer::Add { inputs, .. } if inputs.len() != 2 => Err(format!(
            "layers[{k}]: add takes 2 inputs, not {}",
            inputs.len()
        )),
        Layer::Concat { inputs, .. } if inputs.is_empty() => {
            Err(format!("layers[{k}]: concat of nothing"))
        }
        Layer::Conv2d {
            activation,
            slope,
            groups,
            batch_norm,
            ..
        } => {
            if let Some(bn) = batch_norm {
                if !(bn.epsilon.is_finite() && bn.epsilon >= 0.0) {
                    return Err(format!(
                        "layers[{k}]: batch_norm.epsilon {} must be finite and at least 0",
                        bn.epsilon
                    ));
                }
            }
            if *activation == ActivationName::LeakyRelu && !slope.is_some_and(f32::is_finite) {
                return Err(format!("layers[{k}]: leaky_relu needs a finite `slope`"));
            }
            if *groups == 0 {
                return Err(format!("layers[{k}]: groups must be at least 1"));
            }
            Ok(())
        }
        Layer::ResizeBilinear { size, .. } => {
            at_most(size[0], MAX_IMAGE_SIDE, "resize height")?;
            at_most(size[1], MAX_IMAGE_SIDE, "resize width")?;
            Ok(())
        }
        _ => Ok(()),
    }
}
