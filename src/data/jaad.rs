//! The JAAD annotations: the XML of `annotations/`, `annotations_vehicle/`,
//! `annotations_attributes/` and the video lists of `split_ids/`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

#[derive(Clone, Debug)]
pub struct Track {
    /// `pedestrian` or `ped` (groups, `people`, are not read).
    pub label: String,
    pub id: String,
    /// Frames inside the picture (boxes with `outside="1"` are left out), in order.
    pub frames: Vec<u32>,
    /// `[x_tl, y_tl, x_br, y_br]` per frame, pixels.
    pub boxes: Vec<[f32; 4]>,
}

#[derive(Clone, Debug)]
pub struct Pedestrian {
    pub crossing: i32,
    pub crossing_point: i64,
}

#[derive(Clone, Debug)]
pub struct Video {
    pub name: String,
    pub frame_count: usize,
    pub width: u32,
    pub height: u32,
    pub tracks: Vec<Track>,
    /// Ego-vehicle action code per frame (0 stopped .. 4 accelerating).
    pub vehicle: Vec<u8>,
    pub attributes: BTreeMap<String, Pedestrian>,
}

fn read_xml(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path, e))
}

fn parse<'a>(path: &Path, text: &'a str) -> Result<roxmltree::Document<'a>> {
    roxmltree::Document::parse(text).map_err(|e| Error::data(path, format!("malformed XML: {e}")))
}

/// Where in the file a node starts, as "line L" (JAAD files are often one line).
fn at(doc: &roxmltree::Document, node: roxmltree::Node) -> String {
    let p = doc.text_pos_at(node.range().start);
    format!("line {}, column {}", p.row, p.col)
}

fn attr<T: std::str::FromStr>(
    path: &Path,
    doc: &roxmltree::Document,
    node: roxmltree::Node,
    name: &str,
) -> Result<T> {
    let raw = node.attribute(name).ok_or_else(|| {
        Error::data(
            path,
            format!(
                "<{}> at {} has no `{name}`",
                node.tag_name().name(),
                at(doc, node)
            ),
        )
    })?;
    raw.trim().parse().map_err(|_| {
        Error::data(
            path,
            format!(
                "<{}> at {}: `{name}` = `{raw}` is not a number",
                node.tag_name().name(),
                at(doc, node)
            ),
        )
    })
}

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

pub fn read_video(jaad: &Path, name: &str) -> Result<Video> {
    let path: PathBuf = jaad.join("annotations").join(format!("{name}.xml"));
    let text = read_xml(&path)?;
    let doc = parse(&path, &text)?;
    let find = |tag: &str| doc.descendants().find(|n| n.has_tag_name(tag));
    let text_of =
        |tag: &str| -> Result<u32> {
            let n = find(tag).ok_or_else(|| Error::data(&path, format!("no <{tag}>")))?;
            n.text().unwrap_or("").trim().parse().map_err(|_| {
                Error::data(&path, format!("<{tag}> at {} is not a number", at(&doc, n)))
            })
        };
    let frame_count = text_of("size")? as usize;
    let width = text_of("width")?;
    let height = text_of("height")?;
    let mut tracks = Vec::new();
    for t in doc.descendants().filter(|n| n.has_tag_name("track")) {
        let label = t.attribute("label").unwrap_or("");
        if label != "pedestrian" && label != "ped" {
            continue;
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
            if attr::<u32>(&path, &doc, b, "outside")? == 1 {
                continue;
            }
            track.frames.push(attr(&path, &doc, b, "frame")?);
            track.boxes.push([
                attr(&path, &doc, b, "xtl")?,
                attr(&path, &doc, b, "ytl")?,
                attr(&path, &doc, b, "xbr")?,
                attr(&path, &doc, b, "ybr")?,
            ]);
        }
        if track.id.is_empty() {
            return Err(Error::data(
                &path,
                format!("<track> at {} has no id attribute", at(&doc, t)),
            ));
        }
        tracks.push(track);
    }

    let vpath = jaad
        .join("annotations_vehicle")
        .join(format!("{name}_vehicle.xml"));
    let vtext = read_xml(&vpath)?;
    let vdoc = parse(&vpath, &vtext)?;
    let mut vehicle = vec![0u8; frame_count];
    for f in vdoc.descendants().filter(|n| n.has_tag_name("frame")) {
        let id: usize = attr(&vpath, &vdoc, f, "id")?;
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
    Ok(Video {
        name: name.to_string(),
        frame_count,
        width,
        height,
        tracks,
        vehicle,
        attributes,
    })
}
