//! The benchmark's sequences (JAAD.md, steps 1-6) and the non-visual
//! features of MODEL.md section 5.

use std::path::Path;

use super::context::{FrameContext, Light, Road, CARRYING_BITS, ORIENTATION_BITS};
use super::jaad::{read_video, read_video_with_context, split, Video};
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
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Subset {
    /// jaad_all: every pedestrian track.
    All,
    /// jaad_beh: tracks with behaviour annotations (ids ending in `b`).
    Beh,
}

impl Subset {
    /// `all` / `jaad_all` or `beh` / `jaad_beh` (the bindings' spelling).
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "all" | "jaad_all" => Some(Subset::All),
            "beh" | "jaad_beh" => Some(Subset::Beh),
            _ => None,
        }
    }

    /// `jaad_all` or `jaad_beh`.
    pub fn name(self) -> &'static str {
        match self {
            Subset::All => "jaad_all",
            Subset::Beh => "jaad_beh",
        }
    }
}

/// The default split lists of `split_ids/default/`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    /// `train.txt`.
    Train,
    /// `val.txt`.
    Val,
    /// `test.txt`.
    Test,
}

impl Split {
    /// `train`, `val` or `test`.
    pub fn parse(s: &str) -> Option<Self> {
        [Split::Train, Split::Val, Split::Test]
            .into_iter()
            .find(|x| x.name() == s)
    }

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
    /// OBSERVE scene and appearance records; empty where the video's
    /// context was not read (then the context features cannot be made).
    pub context: Vec<FrameContext>,
    /// OBSERVE `pose` vectors (18 joints, x then y, in [0, 1]); empty where
    /// no pose was estimated (JAAD has no pose data): then `pose` is zeros.
    pub poses: Vec<[f32; 36]>,
}

impl Window {
    /// Whether the window carries its scene and appearance records.
    pub fn has_context(&self) -> bool {
        self.context.len() == self.boxes.len()
    }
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
                context: v.context.as_ref().map_or_else(Vec::new, |vc| {
                    frames.iter().map(|&f| vc.at(&c.id, f)).collect()
                }),
                poses: Vec::new(),
            });
            i += STEP;
        }
    }
    out
}

/// The windows of a split (`split_ids/default/{split}.txt`), videos in list order.
pub fn windows(jaad: &Path, subset: Subset, which: Split) -> Result<Vec<Window>> {
    windows_with(jaad, subset, which, false)
}

/// [`windows`], with each window's scene and appearance records when
/// `context` (they need `annotations_traffic/` and `annotations_appearance/`).
pub fn windows_with(
    jaad: &Path,
    subset: Subset,
    which: Split,
    context: bool,
) -> Result<Vec<Window>> {
    super::jaad::check_folder(jaad)?;
    if context {
        super::context::check_folders(jaad)?;
    }
    let mut out = Vec::new();
    for name in split(jaad, "default", which.name())? {
        let v = if context {
            read_video_with_context(jaad, &name)?
        } else {
            read_video(jaad, &name)?
        };
        out.extend(video_windows(&v, subset));
    }
    Ok(out)
}

/// One window's features in the order of `features`, `[steps, F]` flattened
/// (steps: the window's length, less one with `normalize`).
/// `pose` is zeros where the window has no poses (JAAD's pose data is not
/// available here; `predict` estimates them from frames). The context
/// features are zeros where `w.context` is empty: check
/// [`Window::has_context`] first (`FeatureSpec::stack` does).
pub fn features(
    w: &Window,
    features: &[Feature],
    normalize: bool,
    speed: SpeedEncoding,
) -> Vec<f32> {
    let first = usize::from(normalize);
    let center = |b: &[f32; 4]| [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0];
    let ctx = |t: usize| w.context.get(t).copied().unwrap_or_default();
    let one = |b: bool| if b { 1.0 } else { 0.0 };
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
                Feature::Pose => out.extend(w.poses.get(t).copied().unwrap_or([0.0; 36])),
                Feature::PedCrossing => out.push(f32::from(u8::from(ctx(t).scene.ped_crossing))),
                Feature::PedSign => out.push(f32::from(u8::from(ctx(t).scene.ped_sign))),
                Feature::StopSign => out.push(f32::from(u8::from(ctx(t).scene.stop_sign))),
                Feature::TrafficLight => {
                    let l = ctx(t).scene.light;
                    out.extend([one(l == Light::Red), one(l == Light::Green)]);
                }
                Feature::RoadType => {
                    let r = ctx(t).road;
                    out.extend([
                        one(r == Road::Street),
                        one(r == Road::ParkingLot),
                        one(r == Road::Garage),
                    ]);
                }
                Feature::Orientation => {
                    out.extend(ORIENTATION_BITS.map(|b| one(ctx(t).appearance & (1 << b) != 0)))
                }
                Feature::Carrying => {
                    out.extend(CARRYING_BITS.map(|b| one(ctx(t).appearance & (1 << b) != 0)))
                }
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
