//! The benchmark's sequences (JAAD.md, steps 1-6) and the non-visual
//! features of MODEL.md section 5.

use std::path::Path;

use super::jaad::{read_video, split, Video};
use crate::config::{Feature, SpeedEncoding};
use crate::error::Result;

/// Observed frames per window (T).
pub const OBSERVE: usize = 16;
/// Fewest frames between a window's end and the event.
pub const TTE_MIN: usize = 30;
/// Most frames between a window's end and the event.
pub const TTE_MAX: usize = 60;
/// int((1 - 0.8) · 16)
pub const STEP: usize = 3;

/// JAAD.md's two benchmark subsets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Subset {
    /// jaad_all: every pedestrian track.
    All,
    /// jaad_beh: tracks with behaviour annotations (ids ending in `b`).
    Beh,
}

impl Subset {
    /// `jaad_all` or `jaad_beh`.
    pub fn name(self) -> &'static str {
        match self {
            Subset::All => "jaad_all",
            Subset::Beh => "jaad_beh",
        }
    }
}

/// The default split lists of `split_ids/default/`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Split {
    /// `train.txt`.
    Train,
    /// `val.txt`.
    Val,
    /// `test.txt`.
    Test,
}

impl Split {
    /// The list's file stem.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

/// One observed window of one track.
#[derive(Clone, Debug)]
pub struct Window {
    /// The video's name.
    pub video: String,
    /// The pedestrian's id.
    pub pedestrian: String,
    /// First observed frame (0-based).
    pub start_frame: u32,
    /// 1 crossing, 0 not.
    pub label: u8,
    /// OBSERVE boxes, pixels.
    pub boxes: Vec<[f32; 4]>,
    /// OBSERVE ego-vehicle action codes.
    pub actions: Vec<u8>,
}

/// A track cut and labelled by step 3, before windowing.
struct Cut {
    id: String,
    label: u8,
    frames: Vec<u32>,
    boxes: Vec<[f32; 4]>,
}

fn cut_tracks(v: &Video, subset: Subset) -> Vec<Cut> {
    let mut cuts: Vec<Cut> = Vec::new();
    for t in &v.tracks {
        if t.id.contains('p') || (subset == Subset::Beh && !t.id.ends_with('b')) {
            continue;
        }
        let attrs =
            t.id.ends_with('b')
                .then(|| v.attributes.get(&t.id))
                .flatten();
        let (keep, label) = match attrs {
            Some(a) if a.crossing_point != -1 => {
                let n = t
                    .frames
                    .iter()
                    .take_while(|&&f| i64::from(f) <= a.crossing_point)
                    .count();
                (n, u8::from(a.crossing > 0))
            }
            Some(a) => (t.frames.len().saturating_sub(2), u8::from(a.crossing > 0)),
            None => (t.frames.len().saturating_sub(2), 0),
        };
        let cut = Cut {
            id: t.id.clone(),
            label,
            frames: t.frames[..keep].to_vec(),
            boxes: t.boxes[..keep].to_vec(),
        };
        // Where two tracks of a video carry the same id, the later one stands.
        cuts.retain(|c| c.id != cut.id);
        cuts.push(cut);
    }
    cuts
}

/// Every window of one video.
pub fn video_windows(v: &Video, subset: Subset) -> Vec<Window> {
    let mut out = Vec::new();
    for c in cut_tracks(v, subset) {
        let len = c.frames.len();
        if len < OBSERVE + TTE_MAX {
            continue;
        }
        let mut i = len - OBSERVE - TTE_MAX;
        while i <= len - OBSERVE - TTE_MIN {
            let frames = &c.frames[i..i + OBSERVE];
            out.push(Window {
                video: v.name.clone(),
                pedestrian: c.id.clone(),
                start_frame: frames[0],
                label: c.label,
                boxes: c.boxes[i..i + OBSERVE].to_vec(),
                actions: frames
                    .iter()
                    .map(|&f| v.vehicle.get(f as usize).copied().unwrap_or(0))
                    .collect(),
            });
            i += STEP;
        }
    }
    out
}

/// The windows of a split (`split_ids/default/{split}.txt`), videos in list order.
pub fn windows(jaad: &Path, subset: Subset, which: Split) -> Result<Vec<Window>> {
    super::jaad::check_folder(jaad)?;
    let mut out = Vec::new();
    for name in split(jaad, "default", which.name())? {
        out.extend(video_windows(&read_video(jaad, &name)?, subset));
    }
    Ok(out)
}

/// One window's features in the order of `features`, `[steps, F]` flattened
/// (steps: the window's length, less one with `normalize`).
/// `pose` is all zeros: JAAD's pose data is not available here.
pub fn features(
    w: &Window,
    features: &[Feature],
    normalize: bool,
    speed: SpeedEncoding,
) -> Vec<f32> {
    let first = usize::from(normalize);
    let center = |b: &[f32; 4]| [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0];
    let mut out = Vec::new();
    for t in first..w.boxes.len() {
        for f in features {
            match f {
                Feature::Bbox => {
                    for k in 0..4 {
                        out.push(w.boxes[t][k] - if normalize { w.boxes[0][k] } else { 0.0 });
                    }
                }
                Feature::Center => {
                    let (c, c0) = (center(&w.boxes[t]), center(&w.boxes[0]));
                    for k in 0..2 {
                        out.push(c[k] - if normalize { c0[k] } else { 0.0 });
                    }
                }
                Feature::Pose => out.extend([0.0; 36]),
                Feature::Speed => match speed {
                    SpeedEncoding::Code => out.push(f32::from(w.actions[t])),
                    SpeedEncoding::Onehot => {
                        let mut v = [0.0; 5];
                        v[w.actions[t] as usize] = 1.0;
                        out.extend(v);
                    }
                },
            }
        }
    }
    out
}
