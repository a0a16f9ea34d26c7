//! What a camera sees around a pedestrian, from JAAD's
//! `annotations_traffic/` (per frame: zebra crossing, signs, traffic light;
//! per video: the road) and `annotations_appearance/` (per pedestrian and
//! frame: body orientation, what they carry). Attributes that say what the
//! pedestrian will do (`crossing_point`, `decision_point`, `crossing`) or
//! behaviour tags (`cross`, `look`, ...) are not read: docs/JAAD.md.

use std::collections::BTreeMap;
use std::path::Path;

use super::xml::{at, attr, parse, read_xml};
use crate::error::{Error, Result};
use crate::io::limits::MAX_VIDEO_FRAMES;

/// The traffic light facing the vehicle.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Light {
    /// No light (`n/a`).
    #[default]
    None,
    /// Red.
    Red,
    /// Green.
    Green,
}

impl Light {
    /// The colour as outputs write it (`red`, `green`), none for no light.
    pub fn colour(self) -> Option<&'static str> {
        match self {
            Light::None => None,
            Light::Red => Some("red"),
            Light::Green => Some("green"),
        }
    }
}

/// The video's road (`road_type`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Road {
    /// `street`.
    #[default]
    Street,
    /// `parking_lot`.
    ParkingLot,
    /// `garage`.
    Garage,
}

/// The scene of one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Scene {
    /// A zebra crossing is in view.
    pub ped_crossing: bool,
    /// A pedestrian-crossing sign is in view.
    pub ped_sign: bool,
    /// A stop sign is in view.
    pub stop_sign: bool,
    /// The traffic light facing the vehicle.
    pub light: Light,
}

/// The appearance attributes read, in the order of their bits in
/// [`FrameContext::appearance`]: orientation first, then what is carried.
pub const APPEARANCE: [&str; 10] = [
    "pose_front",
    "pose_back",
    "pose_left",
    "pose_right",
    "phone",
    "umbrella",
    "stroller_cart",
    "bicycle_motorcycle",
    "baby",
    "object",
];

/// Bits of [`APPEARANCE`] that are the body orientation.
pub const ORIENTATION_BITS: std::ops::Range<usize> = 0..4;
/// Bits of [`APPEARANCE`] that are what the pedestrian carries.
pub const CARRYING_BITS: std::ops::Range<usize> = 4..10;

/// Everything known around one pedestrian at one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameContext {
    /// The frame's scene.
    pub scene: Scene,
    /// The video's road.
    pub road: Road,
    /// Bit i set: attribute `APPEARANCE[i]` is 1. 0 where the pedestrian has
    /// no appearance entry at that frame (JAAD annotates about 3 boxes in 4).
    pub appearance: u16,
}

/// One video's scene and appearance annotations.
#[derive(Clone, Debug, Default)]
pub struct VideoContext {
    /// The road of the whole video.
    pub road: Road,
    /// The scene per frame (index = frame).
    pub scenes: Vec<Scene>,
    /// Appearance bits by pedestrian id, then frame.
    pub appearance: BTreeMap<String, BTreeMap<u32, u16>>,
}

impl VideoContext {
    /// What is known around pedestrian `id` at `frame`.
    pub fn at(&self, id: &str, frame: u32) -> FrameContext {
        FrameContext {
            scene: self.scenes.get(frame as usize).copied().unwrap_or_default(),
            road: self.road,
            appearance: self
                .appearance
                .get(id)
                .and_then(|f| f.get(&frame))
                .copied()
                .unwrap_or(0),
        }
    }
}

/// Whether the JAAD folder has the two context folders; an error naming the
/// missing one otherwise.
pub fn check_folders(jaad: &Path) -> Result<()> {
    for sub in ["annotations_traffic", "annotations_appearance"] {
        if !jaad.join(sub).is_dir() {
            return Err(Error::data(
                jaad,
                format!(
                    "has no {sub}/, which the model's scene or appearance features need \
                     (JAAD's repository, ykotseruba/JAAD, ships it beside annotations/)"
                ),
            ));
        }
    }
    Ok(())
}

/// Reads `annotations_traffic/{name}_traffic.xml` and
/// `annotations_appearance/{name}_appearance.xml`. Every frame
/// `0..frame_count` must have a scene entry.
pub fn read_context(jaad: &Path, name: &str, frame_count: usize) -> Result<VideoContext> {
    let (road, scenes) = read_traffic(jaad, name, frame_count)?;
    Ok(VideoContext {
        road,
        scenes,
        appearance: read_appearance(jaad, name)?,
    })
}

fn flag(path: &Path, doc: &roxmltree::Document, n: roxmltree::Node, name: &str) -> Result<bool> {
    match attr::<u8>(path, doc, n, name)? {
        0 => Ok(false),
        1 => Ok(true),
        v => Err(Error::data(
            path,
            format!(
                "<{}> at {}: `{name}` = {v}, expected 0 or 1",
                n.tag_name().name(),
                at(doc, n)
            ),
        )),
    }
}

fn read_traffic(jaad: &Path, name: &str, frame_count: usize) -> Result<(Road, Vec<Scene>)> {
    let path = jaad
        .join("annotations_traffic")
        .join(format!("{name}_traffic.xml"));
    let text = read_xml(&path)?;
    let doc = parse(&path, &text)?;
    let road = match doc
        .descendants()
        .find(|n| n.has_tag_name("road_type"))
        .and_then(|n| n.text())
        .map(str::trim)
    {
        Some("street") => Road::Street,
        Some("parking_lot") => Road::ParkingLot,
        Some("garage") => Road::Garage,
        Some(other) => {
            return Err(Error::data(
                &path,
                format!("unknown <road_type> `{other}` (street, parking_lot or garage)"),
            ))
        }
        None => return Err(Error::data(&path, "no <road_type>")),
    };
    let mut scenes: Vec<Option<Scene>> = vec![None; frame_count];
    for f in doc.descendants().filter(|n| n.has_tag_name("frame")) {
        let id: u64 = attr(&path, &doc, f, "id")?;
        if id >= frame_count as u64 || id >= MAX_VIDEO_FRAMES {
            return Err(Error::data(
                &path,
                format!(
                    "<frame> at {}: id {id} is past the video's {frame_count} frames",
                    at(&doc, f)
                ),
            ));
        }
        let light = match f.attribute("traffic_light").unwrap_or("") {
            "n/a" => Light::None,
            "red" => Light::Red,
            "green" => Light::Green,
            other => {
                return Err(Error::data(
                    &path,
                    format!(
                        "<frame> at {}: unknown traffic_light `{other}` (n/a, red or green)",
                        at(&doc, f)
                    ),
                ))
            }
        };
        scenes[id as usize] = Some(Scene {
            ped_crossing: flag(&path, &doc, f, "ped_crossing")?,
            ped_sign: flag(&path, &doc, f, "ped_sign")?,
            stop_sign: flag(&path, &doc, f, "stop_sign")?,
            light,
        });
    }
    let scenes = scenes
        .into_iter()
        .enumerate()
        .map(|(i, s)| {
            s.ok_or_else(|| Error::data(&path, format!("frame {i} has no <frame> entry")))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((road, scenes))
}

fn read_appearance(jaad: &Path, name: &str) -> Result<BTreeMap<String, BTreeMap<u32, u16>>> {
    let path = jaad
        .join("annotations_appearance")
        .join(format!("{name}_appearance.xml"));
    let text = read_xml(&path)?;
    let doc = parse(&path, &text)?;
    let mut out: BTreeMap<String, BTreeMap<u32, u16>> = BTreeMap::new();
    for t in doc.descendants().filter(|n| n.has_tag_name("track")) {
        let id = t.attribute("id").unwrap_or("").to_string();
        let frames = out.entry(id).or_default();
        for b in t.children().filter(|n| n.has_tag_name("box")) {
            let frame: u32 = attr(&path, &doc, b, "frame")?;
            let mut bits = 0u16;
            for (i, a) in APPEARANCE.iter().enumerate() {
                if flag(&path, &doc, b, a)? {
                    bits |= 1 << i;
                }
            }
            frames.insert(frame, bits);
        }
    }
    Ok(out)
}
