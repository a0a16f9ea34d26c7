//! The documented value ranges of a model's inputs (docs/FORMAT.md,
//! "Inputs"), held against a caller's arrays: what passes every shape
//! check but is in another encoding (pixel boxes where the model reads
//! deltas, pixels not divided by 255, keypoints in pixels) gives a
//! plausible probability and no error. Each mismatch found is said once
//! by the bindings, in words that name the expected encoding.

use std::collections::BTreeMap;

use crate::config::{feature_width, Config, Feature, SpeedEncoding, Stream};
use crate::io::tensor::TensorView;

/// Every input of `config` in `inputs` whose values are off their
/// documented range, as a message naming the input, the feature and the
/// encoding expected. Inputs missing or of the wrong shape are the
/// session's to refuse, not looked at here.
pub fn off_range(config: &Config, inputs: &BTreeMap<String, TensorView>) -> Vec<String> {
    let mut out = Vec::new();
    for s in config.members().iter().flat_map(|m| &m.streams) {
        let Some(v) = inputs.get(s.name()) else {
            continue;
        };
        let found = match s {
            Stream::Vivit(_) => pixels(v.data),
            Stream::NonVisual(n) => {
                let width = n.features_width();
                let mut at = 0;
                let mut found = None;
                for &f in &n.features {
                    let w = feature_width(f, n.speed_encoding);
                    let values = column(v.data, width, at..at + w);
                    found = found.or_else(|| feature(f, n.normalize, n.speed_encoding, &values));
                    at += w;
                }
                found
            }
        };
        if let Some(why) = found {
            let msg = format!("input `{}`: {why} (docs/FORMAT.md, \"Inputs\")", s.name());
            if !out.contains(&msg) {
                out.push(msg);
            }
        }
    }
    out
}

/// The values of columns `cols` of rows `width` wide.
fn column(data: &[f32], width: usize, cols: std::ops::Range<usize>) -> Vec<f32> {
    if width == 0 || !data.len().is_multiple_of(width) {
        return Vec::new();
    }
    data.chunks(width)
        .flat_map(|r| r[cols.clone()].iter().copied())
        .collect()
}

fn median_abs(v: &[f32]) -> f32 {
    let mut a: Vec<f32> = v
        .iter()
        .map(|x| x.abs())
        .filter(|x| x.is_finite())
        .collect();
    a.sort_by(f32::total_cmp);
    a.get(a.len() / 2).copied().unwrap_or(0.0)
}

/// Why `values` of feature `f` are not in its encoding, if they are not.
fn feature(f: Feature, normalize: bool, speed: SpeedEncoding, values: &[f32]) -> Option<String> {
    if values.is_empty() {
        return None;
    }
    let name = f.name();
    let (lo, hi) = values
        .iter()
        .fold((f32::MAX, f32::MIN), |(l, h), &x| (l.min(x), h.max(x)));
    match f {
        Feature::Bbox | Feature::Center if normalize => (lo >= 0.0 && median_abs(values) > 150.0)
            .then(|| format!(
                "`{name}` holds positions (median {:.0}, none negative), where the model reads \
                 each frame's offset from the window's first, in pixels (v_t − v_0)",
                median_abs(values)
            )),
        Feature::Bbox | Feature::Center => (hi <= 1.5 && lo >= -0.5).then(|| format!(
            "`{name}` is within [{lo:.2}, {hi:.2}], where the model reads pixels"
        )),
        Feature::Pose => (lo < -0.05 || hi > 1.05).then(|| format!(
            "`{name}` spans [{lo:.1}, {hi:.1}], where the model reads 18 joints' x then y in [0, 1] \
             of the frame (zeros where missing)"
        )),
        Feature::Speed if speed == SpeedEncoding::Code => {
            let codes = values.iter().all(|&x| x.fract() == 0.0 && (0.0..=4.0).contains(&x));
            (!codes).then(|| format!(
                "`speed` holds {lo}..{hi}, where the model reads the ego action's code (0 stopped, \
                 1 moving slow, 2 moving fast, 3 decelerating, 4 accelerating)"
            ))
        }
        _ => {
            let flags = values.iter().all(|&x| x == 0.0 || x == 1.0);
            (!flags).then(|| format!(
                "`{name}` holds values other than 0 and 1 ({lo}..{hi}), where the model reads flags"
            ))
        }
    }
}

/// Why crops are not RGB / 255, if they are not.
fn pixels(data: &[f32]) -> Option<String> {
    let (lo, hi) = data
        .iter()
        .fold((f32::MAX, f32::MIN), |(l, h), &x| (l.min(x), h.max(x)));
    (!data.is_empty() && (hi > 1.5 || lo < -0.5)).then(|| {
        format!(
        "the crops span [{lo:.0}, {hi:.0}], where the model reads RGB divided by 255, in [0, 1]"
    )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bbox_config() -> Config {
        Config::parse(include_str!("../../weights/configs/bbox-only.json")).unwrap()
    }

    #[test]
    fn pixel_boxes_where_deltas_are_read_are_named() {
        let c = bbox_config();
        let (name, shape) = c.inputs().remove(0);
        let n: usize = shape.iter().product();
        let raw: Vec<f32> = (0..n).map(|i| 400.0 + (i % 7) as f32 * 30.0).collect();
        let deltas: Vec<f32> = (0..n).map(|i| (i % 9) as f32 * 4.0 - 16.0).collect();
        let mut shape1 = vec![1];
        shape1.extend(&shape);
        let raw_in = BTreeMap::from([(
            name.clone(),
            TensorView {
                shape: &shape1,
                data: &raw,
            },
        )]);
        let w = off_range(&c, &raw_in);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].contains("`bbox` holds positions") && w[0].contains("v_t − v_0"),
            "{w:?}"
        );
        let ok_in = BTreeMap::from([(
            name,
            TensorView {
                shape: &shape1,
                data: &deltas,
            },
        )]);
        assert!(off_range(&c, &ok_in).is_empty());
    }
}
