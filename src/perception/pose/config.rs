//! The config of a vitped-pose-1 file (`docs/POSE.md`): the input's
//! normalisation, the layers (the detector's layer list, `docs/DETECTOR.md`),
//! the four CenterNet heads and the decoding's constants. Checked whole
//! before any graph is built.

use std::collections::BTreeMap;

use serde::Deserialize;

use crate::io::limits::{at_most, MAX_IMAGE_SIDE};
use crate::perception::detector::config::{check_layer, Layer, MAX_DETECTOR_LAYERS};

/// The COCO-17 keypoints, in MoveNet's order.
pub const KEYPOINTS: [&str; 17] = [
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
];

/// The network's input: a square RGB crop, `pixel · scale + offset` per channel.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PoseInput {
    /// The value the first layers read.
    pub name: String,
    /// The crop's side in pixels.
    pub size: usize,
    /// Multiplies 0–255 pixel values, per channel (MoveNet: 1/127.5).
    pub scale: [f32; 3],
    /// Added after the scale, per channel (MoveNet: −1).
    pub offset: [f32; 3],
}

/// The values the heads are read from, each `[cells, cells, channels]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PoseHeads {
    /// 17 keypoint logits per cell (sigmoid in the graph).
    pub heatmap: String,
    /// 1 person-centre logit per cell (sigmoid in the graph).
    pub center: String,
    /// 34: per keypoint (dy, dx) in cells from the cell.
    pub regress: String,
    /// 34: per keypoint (dy, dx) sub-cell offsets.
    pub offset: String,
}

/// The whole `config` metadata string.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PoseConfig {
    /// `movenet-singlepose`.
    pub kind: String,
    /// Where the weights came from.
    #[serde(default)]
    pub source: String,
    /// The input.
    pub input: PoseInput,
    /// In execution order.
    pub layers: Vec<Layer>,
    /// The head values.
    pub heads: PoseHeads,
    /// Cells per side of every head.
    pub cells: usize,
    /// Keypoint names, the COCO-17 order.
    pub keypoints: Vec<String>,
    /// Tensor `[cells, cells]`: multiplies the centre map before its argmax
    /// (MoveNet favours people near the crop's centre).
    pub center_weight: String,
    /// Added to a cell's distance from the regressed keypoint before the
    /// heatmap is divided by it.
    pub distance_bias: f32,
    /// Cells → the crop's unit square (MoveNet: 1/48 rounded to float16).
    pub output_scale: f32,
}

impl PoseConfig {
    /// Parses and checks the config.
    ///
    /// # Errors
    /// A message naming the field that is wrong.
    pub fn parse(json: &str) -> Result<Self, String> {
        let c: PoseConfig =
            serde_json::from_str(json).map_err(|e| format!("the pose config: {e}"))?;
        c.check()?;
        Ok(c)
    }

    fn check(&self) -> Result<(), String> {
        if self.kind != "movenet-singlepose" {
            return Err(format!(
                "kind `{}`: only `movenet-singlepose` estimators are known",
                self.kind
            ));
        }
        let i = &self.input;
        at_most(i.size, MAX_IMAGE_SIDE, "input.size")?;
        if i.size == 0 {
            return Err("input.size must be at least 1".into());
        }
        if let Some(v) = i.scale.iter().chain(&i.offset).find(|v| !v.is_finite()) {
            return Err(format!(
                "input.scale and input.offset must be finite, not {v}"
            ));
        }
        if self.keypoints != KEYPOINTS {
            return Err(format!(
                "keypoints {:?}: the 17 COCO keypoints in MoveNet's order are expected",
                self.keypoints
            ));
        }
        at_most(self.cells, MAX_IMAGE_SIDE, "cells")?;
        if self.cells == 0 {
            return Err("cells must be at least 1".into());
        }
        for (what, v) in [
            ("distance_bias", self.distance_bias),
            ("output_scale", self.output_scale),
        ] {
            if !v.is_finite() || v <= 0.0 {
                return Err(format!("{what} {v} must be positive"));
            }
        }
        self.check_layers()
    }

    fn check_layers(&self) -> Result<(), String> {
        at_most(self.layers.len(), MAX_DETECTOR_LAYERS, "layers")?;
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
        let h = &self.heads;
        for (what, v) in [
            ("heatmap", &h.heatmap),
            ("center", &h.center),
            ("regress", &h.regress),
            ("offset", &h.offset),
        ] {
            if !written.contains_key(v.as_str()) {
                return Err(format!("heads.{what} reads `{v}`, which no layer writes"));
            }
        }
        Ok(())
    }
}
