//! The JAAD annotations: the XML of `annotations/`, `annotations_vehicle/`,
//! `annotations_attributes/` and the video lists of `split_ids/`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::context::{read_context, VideoContext};
use crate::error::{Error, Result};

/// One pedestrian track of an annotation file.
#[derive(Clone, Debug)]
pub struct Track {
    /// `pedestrian` or `ped` (groups, `people`, are not read).
    pub label: String,
    /// The pedestrian id (`…b` behaviour-annotated, `…p` groups).
    pub id: String,
    /// Frames inside the picture (boxes with `outside="1"` are left out), in order.
    pub frames: Vec<u32>,
    /// `[x_tl, y_tl, x_br, y_br]` per frame, pixels.
    pub boxes: Vec<[f32; 4]>,
}

/// A pedestrian's attributes.
#[derive(Clone, Debug)]
pub struct Pedestrian {
    /// 1 crossing, 0 not, −1 irrelevant.
    pub crossing: i32,
    /// The frame of the crossing decision, −1 if none.
    pub crossing_point: i64,
}

/// One video's annotations.
#[derive(Clone, Debug)]
pub struct Video {
    /// `video_XXXX`.
    pub name: String,
    /// Frames (`<size>`).
    pub frame_count: usize,
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// Pedestrian tracks.
    pub tracks: Vec<Track>,
    /// Ego-vehicle action code per frame (0 stopped .. 4 accelerating).
    pub vehicle: Vec<u8>,
    /// Attributes by pedestrian id.
    pub attributes: BTreeMap<String, Pedestrian>,
    /// Scene and appearance, when read (`read_video_with_context`).
    pub context: Option<VideoContext>,
}

use super::xml::{at, attr, number, parse, read_xml};
use crate::io::limits::{MAX_COORDINATE, MAX_VIDEO_FRAMES};

/// Says what a JAAD folder must hold when `jaad` does not hold it.
pub fn check_folder(jaad: &Path) -> Result<()> {
    for sub in [
        "annotations",
        "annotations_vehicle",
        "annotations_attributes",
        "split_ids/default",
    ] {
        if !jaad.join(sub).is_dir() {
            return Err(Error::data(
                jaad,
                format!(
                    "not a JAAD folder: it has no {sub}/ (expected annotations/, annotations_vehicle/, \
                     annotations_attributes/ and split_ids/ as in the JAAD repository, ykotseruba/JAAD)"
                ),
            ));
        }
    }
    Ok(())
}

/// A box is finite, within `MAX_COORDINATE` and not inverted.
fn check_box(b: &[f32; 4]) -> std::result::Result<(), String> {
    if let Some(v) = b
        .iter()
        .find(|v| !v.is_finite() || v.abs() > MAX_COORDINATE)
    {
        return Err(format!(
            "coordinate {v} is not a finite number within ±{MAX_COORDINATE}"
        ));
    }
    if b[2] < b[0] || b[3] < b[1] {
        return Err(format!(
            "the box [{}, {}, {}, {}] is inverted (xbr < xtl or ybr < ytl)",
            b[0], b[1], b[2], b[3]
        ));
    }
    Ok(())
}

/// The code of an ego-vehicle action name (0 stopped .. 4 accelerating).
pub fn action_code(action: &str) -> Option<u8> {
    Some(match action {
        "stopped" => 0,
        "moving_slow" => 1,
        "moving_fast" => 2,
        "decelerating" => 3,
        "accelerating" => 4,
        _ => return None,
    })
}

/// The video names of `split_ids/{set}/{split}.txt`.
pub fn split(jaad: &Path, set: &str, split: &str) -> Result<Vec<String>> {
    let path = jaad
        .join("split_ids")
        .join(set)
        .join(format!("{split}.txt"));
    let text = read_xml(&path)?;
    Ok(text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(String::from)
        .collect())
}

/// Reads one video's three annotation files from a JAAD folder.
pub fn read_video(jaad: &Path, name: &str) -> Result<Video> {
    read_video_with(jaad, name, false)
}

/// Reads one video's three annotation files and its scene and appearance
/// files (`data::context`).
pub fn read_video_with_context(jaad: &Path, name: &str) -> Result<Video> {
    read_video_with(jaad, name, true)
}

fn read_video_with(jaad: &Path, name: &str, context: bool) -> Result<Video> {
    let path: PathBuf = jaad.join("annotations").join(format!("{name}.xml"));
    let text = read_xml(&path)?;
    let doc = parse(&path, &text)?;
    let find = |tag: &str| doc.descendants().find(|n| n.has_tag_name(tag));
    let text_of = |tag: &str| -> Result<u32> {
        let n = find(tag).ok_or_else(|| Error::data(&path, format!("no <{tag}>")))?;
        number(n.text().unwrap_or(""))
            .map_err(|why| Error::data(&path, format!("<{tag}> at {} {why}", at(&doc, n))))
    };
    let frame_count = text_of("size")?;
    if u64::from(frame_count) > MAX_VIDEO_FRAMES {
        return Err(Error::data(
            &path,
            format!("<size> is {frame_count} frames, over the limit of {MAX_VIDEO_FRAMES} (docs/LIMITS.md)"),
        ));
    }
    let frame_count = frame_count as usize;
    let width = text_of("width")?;
    let height = text_of("height")?;
    let mut tracks = Vec::new();
    for t in doc.descendants().filter(|n| n.has_tag_name("track")) {
        if let Some(track) = read_track(&path, &doc, t)? {
            tracks.push(track);
        }
    }

    let vehicle = read_vehicle(jaad, name, frame_count)?;
    let attributes = read_attributes(jaad, name)?;
    let context = if context {
        Some(read_context(jaad, name, frame_count)?)
    } else {
        None
    };
    Ok(Video {
        name: name.to_string(),
        frame_count,
        width,
        height,
        tracks,
        vehicle,
        attributes,
        context,
    })
}

/// A pedestrian's `<track>` (None for other labels): its id and its boxes
/// inside the picture.
fn read_track(path: &Path, doc: &roxmltree::Document, t: roxmltree::Node) -> Result<Option<Track>> {
    let label = t.attribute("label").unwrap_or("");
    if label != "pedestrian" && label != "ped" {
        return Ok(None);
    }
    let mut track = Track {
        label: label.to_string(),
        id: String::new(),
        frames: Vec::new(),
        boxes: Vec::new(),
    };
    for b in t.children().filter(|n| n.has_tag_name("box")) {
        if track.id.is_empty() {
            if let Some(id) = b
                .children()
                .find(|n| n.has_tag_name("attribute") && n.attribute("name") == Some("id"))
            {
                track.id = id.text().unwrap_or("").trim().to_string();
            }
        }
        if attr::<u32>(path, doc, b, "outside")? == 1 {
            continue;
        }
        let frame: u32 = attr(path, doc, b, "frame")?;
        let mut coords = [0f32; 4];
        for (c, name) in coords.iter_mut().zip(["xtl", "ytl", "xbr", "ybr"]) {
            *c = attr(path, doc, b, name)?;
        }
        check_box(&coords).map_err(|why| {
            Error::data(
                path,
                format!(
                    "pedestrian `{}`, frame {frame} (<box> at {}): {why}",
                    track.id,
                    at(doc, b)
                ),
            )
        })?;
        track.frames.push(frame);
        track.boxes.push(coords);
    }
    if track.id.is_empty() {
        return Err(Error::data(
            path,
            format!("<track> at {} has no id attribute", at(doc, t)),
        ));
    }
    Ok(Some(track))
}

/// The ego vehicle's action code per frame, from `annotations_vehicle/`.
fn read_vehicle(jaad: &Path, name: &str, frame_count: usize) -> Result<Vec<u8>> {
    let vpath = jaad
        .join("annotations_vehicle")
        .join(format!("{name}_vehicle.xml"));
    let vtext = read_xml(&vpath)?;
    let vdoc = parse(&vpath, &vtext)?;
    let mut vehicle = vec![0u8; frame_count];
    for f in vdoc.descendants().filter(|n| n.has_tag_name("frame")) {
        let id: u64 = attr(&vpath, &vdoc, f, "id")?;
        if id >= MAX_VIDEO_FRAMES {
            return Err(Error::data(
                &vpath,
                format!(
                    "<frame> at {}: id {id} is over the limit of {MAX_VIDEO_FRAMES} frames (docs/LIMITS.md)",
                    at(&vdoc, f)
                ),
            ));
        }
        let id = id as usize;
        let action = f.attribute("action").unwrap_or("");
        let code = action_code(action).ok_or_else(|| {
            Error::data(
                &vpath,
                format!("<frame> at {}: unknown action `{action}`", at(&vdoc, f)),
            )
        })?;
        if id >= vehicle.len() {
            vehicle.resize(id + 1, 0);
        }
        vehicle[id] = code;
    }
    Ok(vehicle)
}

/// `crossing` and `crossing_point` per pedestrian, from `annotations_attributes/`.
fn read_attributes(jaad: &Path, name: &str) -> Result<BTreeMap<String, Pedestrian>> {
    let apath = jaad
        .join("annotations_attributes")
        .join(format!("{name}_attributes.xml"));
    let atext = read_xml(&apath)?;
    let adoc = parse(&apath, &atext)?;
    let mut attributes = BTreeMap::new();
    for p in adoc.descendants().filter(|n| n.has_tag_name("pedestrian")) {
        let id = p.attribute("id").unwrap_or("").to_string();
        attributes.insert(
            id,
            Pedestrian {
                crossing: attr(&apath, &adoc, p, "crossing")?,
                crossing_point: attr(&apath, &adoc, p, "crossing_point")?,
            },
        );
    }
    Ok(attributes)
}
