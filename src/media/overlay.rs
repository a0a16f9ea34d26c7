//! Overlay frames a person can check, as the paper's qualitative figures:
//! each tracked box red when the model says the pedestrian will cross
//! (p ≥ 0.5), green when not, grey while its window is still filling; the
//! track id and probability beside it in DejaVu Sans (shipped in `assets/`),
//! the frame number at the top left and a legend at the bottom left. Lines
//! and text scale with the frame; labels stay inside it and never cover
//! each other or the legend.

use std::collections::BTreeMap;

use ab_glyph::{FontRef, PxScale};
use image::{Rgb, RgbImage};
use imageproc::drawing::{
    draw_filled_circle_mut, draw_filled_rect_mut, draw_hollow_rect_mut, draw_line_segment_mut,
    draw_text_mut, text_size,
};
use imageproc::rect::Rect;

use crate::error::{Error, Result};
use crate::media::frames::Frame;
use crate::perception::orientation::Orientation;
use crate::perception::pose::{Pose, MIN_SCORE, SKELETON};
use crate::perception::tracks::Detection;
use crate::runtime::stream::{crosses, probability_text, CROSSING_THRESHOLD};

const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
const RED: Rgb<u8> = Rgb([230, 30, 30]);
const GREEN: Rgb<u8> = Rgb([30, 200, 60]);
const GREY: Rgb<u8> = Rgb([170, 170, 170]);
const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const BLACK: Rgb<u8> = Rgb([20, 20, 20]);
const BONE: Rgb<u8> = Rgb([255, 200, 0]);
const JOINT: Rgb<u8> = Rgb([0, 200, 255]);

/// A label's rectangle: left, top, width, height in pixels.
pub type LabelBox = [i32; 4];

/// Sizes that follow the frame: 576 rows get 2 px lines and 16 px text,
/// 1080 rows 4 px and 30 px.
struct Style {
    text: PxScale,
    line: i32,
    pad: i32,
}

impl Style {
    fn of(height: usize) -> Style {
        let h = height as f32;
        Style {
            text: PxScale::from((h / 36.0).clamp(10.0, 96.0)),
            line: (h / 288.0).round().max(1.0) as i32,
            pad: (h / 200.0).round().max(2.0) as i32,
        }
    }
}

/// The frame with every detection drawn; `probs` holds this frame's
/// probability of each track that has one.
pub fn draw(frame: &Frame, dets: &[Detection], probs: &BTreeMap<&str, f32>) -> Result<RgbImage> {
    draw_with(frame, dets, &Drawn::default(), probs, true)
}

/// [`draw`] with each detection's skeleton (`poses` in `dets` order, or
/// empty): bones between the keypoints seen (score ≥ `pose::MIN_SCORE`),
/// under the boxes and labels; and each detection's orientation (`facing`
/// in `dets` order, or empty) after its label.
pub fn draw_posed(
    frame: &Frame,
    dets: &[Detection],
    poses: &[Pose],
    facing: &[Option<Orientation>],
    probs: &BTreeMap<&str, f32>,
) -> Result<RgbImage> {
    let notes: Vec<&str> = facing
        .iter()
        .map(|f| f.map_or("", Orientation::word))
        .collect();
    draw_with(
        frame,
        dets,
        &Drawn {
            poses,
            notes: &notes,
        },
        probs,
        true,
    )
}

/// What is drawn besides boxes: skeletons, and a note after each label.
#[derive(Default)]
struct Drawn<'a> {
    poses: &'a [Pose],
    notes: &'a [&'a str],
}

/// The detector's boxes (grey, labelled as given), the frame number and no
/// legend: there are no probabilities to explain.
pub fn draw_detections(frame: &Frame, dets: &[Detection]) -> Result<RgbImage> {
    draw_with(frame, dets, &Drawn::default(), &BTreeMap::new(), false)
}

fn draw_with(
    frame: &Frame,
    dets: &[Detection],
    drawn: &Drawn,
    probs: &BTreeMap<&str, f32>,
    with_legend: bool,
) -> Result<RgbImage> {
    let font = FontRef::try_from_slice(FONT)
        .map_err(|e| Error::Unsupported(format!("the shipped font does not load: {e}")))?;
    let mut img = RgbImage::from_raw(frame.width as u32, frame.height as u32, frame.rgb.clone())
        .ok_or_else(|| Error::Unsupported("frame buffer of the wrong size".into()))?;
    let style = Style::of(frame.height);
    for p in drawn.poses {
        draw_skeleton(&mut img, p, style.line);
    }
    let mut taken = vec![caption(
        &mut img,
        &font,
        &style,
        &format!("frame {}", frame.index),
        None,
    )];
    if with_legend {
        taken.push(legend(&mut img, &font, &style));
    }
    let mut labels = Vec::with_capacity(dets.len());
    for (i, d) in dets.iter().enumerate() {
        let p = probs.get(d.track.as_str()).copied();
        let colour = colour_of(p);
        draw_box(&mut img, d.bbox, colour, style.line);
        let mut text = match p {
            Some(p) => format!("{} {}", d.track, probability_text(p, 2)),
            None => d.track.clone(),
        };
        if let Some(note) = drawn.notes.get(i).filter(|n| !n.is_empty()) {
            text = format!("{text} {note}");
        }
        let (tw, th) = text_size(style.text, &font, &text);
        let size = [tw as i32 + 2 * style.pad, th as i32 + 2 * style.pad];
        labels.push((d.bbox, size, text, colour));
    }
    let wanted: Vec<([f64; 4], [i32; 2])> = labels.iter().map(|l| (l.0, l.1)).collect();
    let placed = place_labels(&wanted, [frame.width as i32, frame.height as i32], &taken);
    for ((_, _, text, colour), at) in labels.iter().zip(placed) {
        let [x, y, w, h] = at;
        draw_filled_rect_mut(
            &mut img,
            Rect::at(x, y).of_size(w as u32, h as u32),
            *colour,
        );
        draw_text_mut(
            &mut img,
            WHITE,
            x + style.pad,
            y + style.pad,
            style.text,
            &font,
            text,
        );
    }
    Ok(img)
}

/// One skeleton: `line`-thick bones and a dot per joint seen.
fn draw_skeleton(img: &mut RgbImage, pose: &Pose, line: i32) {
    let seen = |i: usize| pose[i].score >= MIN_SCORE;
    for &(a, b) in &SKELETON {
        if !(seen(a) && seen(b)) {
            continue;
        }
        // Thickness as parallel 1 px segments.
        for o in -(line / 2)..=(line - 1) / 2 {
            for (dx, dy) in [(o, 0), (0, o)] {
                draw_line_segment_mut(
                    img,
                    (pose[a].x + dx as f32, pose[a].y + dy as f32),
                    (pose[b].x + dx as f32, pose[b].y + dy as f32),
                    BONE,
                );
            }
        }
    }
    for k in pose.iter().filter(|k| k.score >= MIN_SCORE) {
        draw_filled_circle_mut(
            img,
            (k.x.round() as i32, k.y.round() as i32),
            line + 1,
            JOINT,
        );
    }
}

fn colour_of(p: Option<f32>) -> Rgb<u8> {
    match p {
        Some(p) if crosses(p) => RED,
        Some(_) => GREEN,
        None => GREY,
    }
}

/// A box's outline, `line` pixels wide, clamped into the frame.
fn draw_box(img: &mut RgbImage, bbox: [f64; 4], colour: Rgb<u8>, line: i32) {
    let (w, h) = (img.width() as i32, img.height() as i32);
    let [x1, y1, x2, y2] = bbox.map(|v| v.round().clamp(-1e6, 1e6) as i32);
    let (x1, y1) = (x1.clamp(0, w - 1), y1.clamp(0, h - 1));
    let (x2, y2) = (x2.clamp(x1 + 1, w), y2.clamp(y1 + 1, h));
    for t in 0..line {
        let r = Rect::at(x1 + t, y1 + t).of_size(
            (x2 - x1 - 2 * t).max(1) as u32,
            (y2 - y1 - 2 * t).max(1) as u32,
        );
        draw_hollow_rect_mut(img, r, colour);
    }
}

/// White text on a dark plate at the top left (or at `at`); its rectangle.
fn caption(
    img: &mut RgbImage,
    font: &FontRef,
    style: &Style,
    text: &str,
    at: Option<[i32; 2]>,
) -> LabelBox {
    let (tw, th) = text_size(style.text, font, text);
    let (w, h) = (tw as i32 + 2 * style.pad, th as i32 + 2 * style.pad);
    let [x, y] = at.unwrap_or([0, 0]);
    draw_filled_rect_mut(img, Rect::at(x, y).of_size(w as u32, h as u32), BLACK);
    draw_text_mut(
        img,
        WHITE,
        x + style.pad,
        y + style.pad,
        style.text,
        font,
        text,
    );
    [x, y, w, h]
}

/// The three colours and what they mean, at the bottom left; the
/// rectangle it covers.
fn legend(img: &mut RgbImage, font: &FontRef, style: &Style) -> LabelBox {
    let t = CROSSING_THRESHOLD;
    let rows = [
        (RED, format!("will cross (p >= {t:.2})")),
        (GREEN, format!("will not cross (p < {t:.2})")),
        (GREY, "window filling".to_string()),
    ];
    let sizes: Vec<(u32, u32)> = rows
        .iter()
        .map(|r| text_size(style.text, font, &r.1))
        .collect();
    let row_h = sizes.iter().map(|s| s.1).max().unwrap_or(0) as i32 + 2 * style.pad;
    let swatch = row_h;
    let w = sizes.iter().map(|s| s.0).max().unwrap_or(0) as i32 + swatch + 3 * style.pad;
    let h = row_h * rows.len() as i32;
    let y0 = (img.height() as i32 - h).max(0);
    draw_filled_rect_mut(img, Rect::at(0, y0).of_size(w as u32, h as u32), BLACK);
    for (i, (colour, text)) in rows.iter().enumerate() {
        let y = y0 + i as i32 * row_h;
        let s = (swatch - 2 * style.pad).max(1) as u32;
        draw_filled_rect_mut(
            img,
            Rect::at(style.pad, y + style.pad).of_size(s, s),
            *colour,
        );
        draw_text_mut(
            img,
            WHITE,
            swatch + 2 * style.pad,
            y + style.pad,
            style.text,
            font,
            text,
        );
    }
    [0, y0, w, h]
}

/// Where each label goes: for a box `[x1, y1, x2, y2]` and a label
/// `[w, h]`, the first place, of above the box, inside its top, below it,
/// and then further down or up in label-height steps, that lies inside the
/// `[width, height]` frame and covers neither `taken` nor an earlier label.
/// A label that finds no free place goes where it covers least.
pub fn place_labels(
    labels: &[([f64; 4], [i32; 2])],
    frame: [i32; 2],
    taken: &[LabelBox],
) -> Vec<LabelBox> {
    let mut used: Vec<LabelBox> = taken.to_vec();
    let mut out = Vec::with_capacity(labels.len());
    for &(bbox, [w, h]) in labels {
        let [x1, y1, _, y2] = bbox.map(|v| v.round().clamp(-1e6, 1e6) as i32);
        let x = x1.clamp(0, (frame[0] - w).max(0));
        let clamp_y = |y: i32| y.clamp(0, (frame[1] - h).max(0));
        let mut tries = vec![y1 - h, y1, y2];
        for k in 1..=(frame[1] / h.max(1)) {
            tries.extend([y1 - h - k * h, y1 + k * h]);
        }
        let candidates: Vec<LabelBox> = tries.into_iter().map(|y| [x, clamp_y(y), w, h]).collect();
        let best = candidates
            .iter()
            .find(|c| used.iter().all(|u| overlap(c, u) == 0))
            .or_else(|| {
                candidates
                    .iter()
                    .min_by_key(|c| used.iter().map(|u| overlap(c, u)).sum::<i64>())
            })
            .copied()
            .unwrap_or([x, clamp_y(y1 - h), w, h]);
        used.push(best);
        out.push(best);
    }
    out
}

/// The area two rectangles share.
fn overlap(a: &LabelBox, b: &LabelBox) -> i64 {
    let w = (a[0] + a[2]).min(b[0] + b[2]) - a[0].max(b[0]);
    let h = (a[1] + a[3]).min(b[1] + b[3]) - a[1].max(b[1]);
    if w <= 0 || h <= 0 {
        0
    } else {
        w as i64 * h as i64
    }
}

#[cfg(test)]
mod tests {
    use super::{overlap, place_labels};

    #[test]
    fn labels_stay_inside_and_apart() {
        // Three pedestrians side by side at the top edge, one at the right
        // edge: the README picture's crowd.
        let labels = [
            ([100.0, 5.0, 140.0, 120.0], [80, 20]),
            ([120.0, 8.0, 160.0, 125.0], [80, 20]),
            ([130.0, 2.0, 170.0, 110.0], [80, 20]),
            ([750.0, 300.0, 790.0, 420.0], [80, 20]),
        ];
        let legend = [0, 500, 200, 76];
        let placed = place_labels(&labels, [768, 576], &[legend]);
        for (i, a) in placed.iter().enumerate() {
            assert!(
                a[0] >= 0 && a[1] >= 0 && a[0] + a[2] <= 768 && a[1] + a[3] <= 576,
                "{a:?}"
            );
            assert_eq!(overlap(a, &legend), 0, "{a:?}");
            for b in &placed[..i] {
                assert_eq!(overlap(a, b), 0, "{a:?} covers {b:?}");
            }
        }
    }
}
