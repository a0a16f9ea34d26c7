//! Overlay frames a person can check, as the paper's qualitative figures:
//! each tracked box red when the model says the pedestrian will cross
//! (p ≥ 0.5), green when not, grey while its window is still filling; the
//! track id and probability above it in DejaVu Sans (shipped in `assets/`).

use std::collections::BTreeMap;

use ab_glyph::{FontRef, PxScale};
use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_filled_rect_mut, draw_hollow_rect_mut, draw_text_mut, text_size};
use imageproc::rect::Rect;

use super::frames::Frame;
use super::tracks::Detection;
use crate::error::{Error, Result};

const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
const RED: Rgb<u8> = Rgb([230, 30, 30]);
const GREEN: Rgb<u8> = Rgb([30, 200, 60]);
const GREY: Rgb<u8> = Rgb([170, 170, 170]);

/// The frame with every detection drawn; `probs` holds this frame's
/// probability of each track that has one.
pub fn draw(frame: &Frame, dets: &[Detection], probs: &BTreeMap<&str, f32>) -> Result<RgbImage> {
    let font = FontRef::try_from_slice(FONT)
        .map_err(|e| Error::Unsupported(format!("the shipped font does not load: {e}")))?;
    let mut img = RgbImage::from_raw(frame.width as u32, frame.height as u32, frame.rgb.clone())
        .ok_or_else(|| Error::Unsupported("frame buffer of the wrong size".into()))?;
    let scale = PxScale::from((frame.height as f32 / 36.0).clamp(12.0, 28.0));
    let (w, h) = (frame.width as i32, frame.height as i32);
    for d in dets {
        let p = probs.get(d.track.as_str()).copied();
        let colour = match p {
            Some(p) if p >= 0.5 => RED,
            Some(_) => GREEN,
            None => GREY,
        };
        let [x1, y1, x2, y2] = d.bbox.map(|v| v.round() as i32);
        let (x1, y1) = (x1.clamp(0, w - 1), y1.clamp(0, h - 1));
        let (x2, y2) = (x2.clamp(x1 + 1, w), y2.clamp(y1 + 1, h));
        for t in 0..3 {
            let r = Rect::at(x1 - t, y1 - t)
                .of_size((x2 - x1 + 2 * t) as u32, (y2 - y1 + 2 * t) as u32);
            draw_hollow_rect_mut(&mut img, r, colour);
        }
        let label = match p {
            Some(p) => format!("{} {:.2}", d.track, p),
            None => d.track.clone(),
        };
        let (tw, th) = text_size(scale, &font, &label);
        let ty = (y1 - th as i32 - 6).max(0);
        draw_filled_rect_mut(
            &mut img,
            Rect::at(x1 - 2, ty).of_size(tw + 6, th + 6),
            colour,
        );
        draw_text_mut(
            &mut img,
            Rgb([255, 255, 255]),
            x1 + 1,
            ty + 2,
            scale,
            &font,
            &label,
        );
    }
    Ok(img)
}
