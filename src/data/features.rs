//! From benchmark windows to model inputs: which features each non-visual
//! stream of a model takes, and the tensors keyed by stream name.

use std::collections::BTreeMap;

use super::sequences::{features, Window, OBSERVE};
use crate::config::{Config, Feature, NonVisual, SpeedEncoding, Stream};
use crate::error::{Error, Result};
use crate::io::tensor::Tensor;

/// What one non-visual stream is fed (MODEL.md section 5).
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureSpec {
    /// The stream's name: its input tensor's key.
    pub stream: String,
    /// The features, in input order.
    pub features: Vec<Feature>,
    /// Features relative to the window's first observation (which is then dropped).
    pub normalize: bool,
    /// How `speed` is encoded.
    pub speed: SpeedEncoding,
}

impl FeatureSpec {
    /// What a non-visual stream of a config reads.
    pub fn of(n: &NonVisual) -> Self {
        FeatureSpec {
            stream: n.name.clone(),
            features: n.features.clone(),
            normalize: n.normalize,
            speed: n.speed_encoding,
        }
    }

    /// Steps of a window of `frames` observations after normalisation.
    pub fn steps(&self, frames: usize) -> usize {
        frames - usize::from(self.normalize)
    }

    /// `[windows, steps, F]` for this stream; the windows are equally long
    /// (`OBSERVE` for JAAD's, the model's `frames` when streaming).
    pub fn stack(&self, ws: &[Window]) -> Result<Tensor> {
        if let Some(f) = self.features.iter().find(|f| f.is_context()) {
            if let Some(w) = ws.iter().find(|w| !w.has_context()) {
                return Err(Error::Unsupported(format!(
                    "stream `{}` reads `{}`, a JAAD scene or appearance feature, but the window of \
                     pedestrian `{}` (video `{}`) carries no such records \
                     (read the windows with data::sequences::windows_with(.., true))",
                    self.stream,
                    f.name(),
                    w.pedestrian,
                    w.video
                )));
            }
        }
        let frames = ws.first().map_or(OBSERVE, |w| w.boxes.len());
        let rows: Vec<Vec<f32>> = ws
            .iter()
            .map(|w| features(w, &self.features, self.normalize, self.speed))
            .collect();
        let steps = self.steps(frames);
        let width = rows.first().map_or(0, |r| r.len() / steps.max(1));
        Ok(Tensor::new(vec![ws.len(), steps, width], rows.concat()))
    }

    /// Whether this stream reads a scene or appearance feature.
    pub fn needs_context(&self) -> bool {
        self.features.iter().any(|f| f.is_context())
    }
}

/// The streams `vitped dataset` writes without a model: `bbox` (bbox only)
/// and `nonvisual` (bbox, center, one-hot speed).
pub fn default_specs() -> Vec<FeatureSpec> {
    vec![
        FeatureSpec {
            stream: "bbox".into(),
            features: vec![Feature::Bbox],
            normalize: true,
            speed: SpeedEncoding::Code,
        },
        FeatureSpec {
            stream: "nonvisual".into(),
            features: vec![Feature::Bbox, Feature::Center, Feature::Speed],
            normalize: true,
            speed: SpeedEncoding::Onehot,
        },
    ]
}

/// One spec per distinct non-visual stream of a model (ensemble members
/// sharing a stream name share its input). Visual streams are refused: JAAD's
/// videos are not available here.
pub fn model_specs(config: &Config) -> Result<Vec<FeatureSpec>> {
    let mut out: Vec<FeatureSpec> = Vec::new();
    for m in config.members() {
        for s in &m.streams {
            match s {
                Stream::NonVisual(n) if !out.iter().any(|o| o.stream == n.name) => {
                    out.push(FeatureSpec::of(n))
                }
                Stream::NonVisual(_) => {}
                Stream::Vivit(v) => {
                    return Err(Error::Unsupported(format!(
                        "stream `{}` is visual: JAAD's videos are not available here, so only non-visual models can be evaluated",
                        v.name
                    )))
                }
            }
        }
    }
    Ok(out)
}

/// One input tensor per stream, keyed by stream name.
pub fn stream_inputs(ws: &[Window], specs: &[FeatureSpec]) -> Result<BTreeMap<String, Tensor>> {
    specs
        .iter()
        .map(|s| Ok((s.stream.clone(), s.stack(ws)?)))
        .collect()
}

/// Whether any of the specs reads a scene or appearance feature.
pub fn needs_context(specs: &[FeatureSpec]) -> bool {
    specs.iter().any(FeatureSpec::needs_context)
}
