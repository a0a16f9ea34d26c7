//! The scene features a camera gives: a stop sign and a traffic light in
//! view, from the detector's own COCO classes, and the light's colour from
//! its pixels (`docs/STREAMING.md`, "What a camera gives").

use crate::data::context::{Light, Scene};
use crate::error::{Error, Result};
use crate::media::frames::Frame;
use crate::perception::detector::{BoxDetection, DetectorConfig};

/// The detector's classes the scene is read from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SceneClasses {
    /// COCO's `stop sign`.
    pub stop_sign: usize,
    /// COCO's `traffic light`.
    pub traffic_light: usize,
}

impl SceneClasses {
    /// The two classes in `config`'s class list.
    ///
    /// # Errors
    /// [`Error::Unsupported`] naming a class the detector does not score.
    pub fn of(config: &DetectorConfig) -> Result<Self> {
        let find = |name: &str| {
            config.class(name).ok_or_else(|| {
                Error::Unsupported(format!(
                    "the detector has no `{name}` class, which the model's scene features need"
                ))
            })
        };
        Ok(SceneClasses {
            stop_sign: find("stop sign")?,
            traffic_light: find("traffic light")?,
        })
    }
}

/// A lit lamp's pixel: bright, and one channel well above the others.
const LIT: i32 = 140;
const MARGIN: i32 = 60;
/// The share of a light's box that must be lit for it to count as red or green.
pub const MIN_LIT_SHARE: f32 = 0.02;

/// The frame's scene: a stop sign where any is detected; the light whose lit
/// share is largest among the detected ones, `Light::None` where none is lit.
pub fn scene(frame: &Frame, stop_signs: &[BoxDetection], lights: &[BoxDetection]) -> Scene {
    let light = lights
        .iter()
        .map(|l| light_colour(frame, &l.bbox))
        .filter(|&(l, _)| l != Light::None)
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map_or(Light::None, |(l, _)| l);
    Scene {
        stop_sign: !stop_signs.is_empty(),
        light,
        ..Scene::default()
    }
}

/// The colour of the light in `bbox` (frame pixels), and its lit share:
/// red or green where at least [`MIN_LIT_SHARE`] of the box's pixels are
/// lit in that colour, more than in the other.
pub fn light_colour(frame: &Frame, bbox: &[f64; 4]) -> (Light, f32) {
    let clamp = |v: f64, n: usize| (v.max(0.0) as usize).min(n);
    let (x0, x1) = (clamp(bbox[0], frame.width), clamp(bbox[2], frame.width));
    let (y0, y1) = (clamp(bbox[1], frame.height), clamp(bbox[3], frame.height));
    let (mut red, mut green) = (0usize, 0usize);
    for y in y0..y1 {
        let row = &frame.rgb[(y * frame.width + x0) * 3..(y * frame.width + x1) * 3];
        for p in row.chunks_exact(3) {
            let [r, g, b] = [p[0], p[1], p[2]].map(i32::from);
            if r >= LIT && r - g >= MARGIN && r - b >= MARGIN {
                red += 1;
            } else if g >= LIT && g - r >= MARGIN {
                green += 1;
            }
        }
    }
    let area = ((x1 - x0) * (y1 - y0)).max(1) as f32;
    let (r, g) = (red as f32 / area, green as f32 / area);
    if r.max(g) < MIN_LIT_SHARE {
        (Light::None, 0.0)
    } else if r > g {
        (Light::Red, r)
    } else {
        (Light::Green, g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame_with(lamp: [u8; 3], rows: std::ops::Range<usize>) -> Frame {
        let (w, h) = (20, 30);
        let mut rgb = vec![30u8; w * h * 3];
        for y in rows {
            for x in 5..15 {
                rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&lamp);
            }
        }
        Frame::new(1, w, h, rgb)
    }

    fn det(bbox: [f64; 4]) -> BoxDetection {
        BoxDetection {
            bbox,
            score: 0.9,
            head: 0,
            cell: 0,
        }
    }

    #[test]
    fn a_lit_lamp_gives_its_colour_and_a_dark_one_none() {
        let bbox = [4.0, 0.0, 16.0, 30.0];
        let red = frame_with([230, 40, 30], 2..8);
        assert_eq!(light_colour(&red, &bbox).0, Light::Red);
        let green = frame_with([40, 220, 160], 20..26);
        assert_eq!(light_colour(&green, &bbox).0, Light::Green);
        // Yellow is neither; a box off the frame is empty, not a panic.
        let amber = frame_with([240, 200, 30], 10..16);
        assert_eq!(light_colour(&amber, &bbox).0, Light::None);
        assert_eq!(
            light_colour(&red, &[-50.0, -9.0, -1.0, 99.0]).0,
            Light::None
        );
        assert_eq!(light_colour(&red, &[50.0, 40.0, 90.0, 99.0]).0, Light::None);
    }

    #[test]
    fn the_scene_has_a_stop_sign_when_one_is_detected() {
        let red = frame_with([230, 40, 30], 2..8);
        let s = scene(
            &red,
            &[det([0.0, 0.0, 5.0, 5.0])],
            &[det([4.0, 0.0, 16.0, 30.0])],
        );
        assert!(s.stop_sign);
        assert_eq!(s.light, Light::Red);
        let s = scene(&red, &[], &[]);
        assert_eq!(s, Scene::default());
    }
}
