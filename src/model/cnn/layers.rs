//! The layers of a convolutional network as a file's config lists them
//! (`docs/DETECTOR.md`, `docs/POSE.md`): convolutions (with batch norm
//! and an activation), max pooling, bilinear resizing, concatenation and
//! sums over named channels-last values. The detector's and the pose
//! estimator's configs both hold a list of them.

use std::collections::BTreeMap;

use serde::Deserialize;

use crate::io::limits::{at_most, MAX_IMAGE_SIDE};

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
