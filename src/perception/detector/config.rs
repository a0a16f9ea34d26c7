//! The detector config of a vitped-detector-1 file (`docs/DETECTOR.md`):
//! the input, a list of layers over named channels-last values, and the
//! GFL heads that read them. Checked whole before any graph is built.

use std::collections::BTreeMap;

use serde::Deserialize;

use crate::io::limits::{at_most, MAX_IMAGE_SIDE, MAX_LAYERS, MAX_WIDTH};
pub(crate) use crate::model::cnn::layers::check_layer;
pub use crate::model::cnn::layers::{ActivationName, BatchNormSpec, Layer};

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
