//! Track files: MOTChallenge (`frame,id,left,top,width,height,conf,...`,
//! 1-based frames, ground truth and tracker output alike), a simple CSV
//! (`frame,track,x1,y1,x2,y2` with that header), and JAAD annotation XML.
//! Every bad row is an error naming the file, line and field.

use std::collections::BTreeMap;
use std::path::Path;

use crate::error::{Error, Result};
use crate::limits::{MAX_COORDINATE, MAX_DETECTIONS_PER_FRAME, MAX_VIDEO_FRAMES};

/// One tracked box in one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    /// The track's id (MOT ids as decimal text, JAAD's pedestrian ids as is).
    pub track: String,
    /// `[x1, y1, x2, y2]` in pixels.
    pub bbox: [f64; 4],
    /// Detector confidence where the file gives one.
    pub score: f64,
}

/// Every detection by 1-based frame.
#[derive(Clone, Debug, Default)]
pub struct Tracks {
    /// Detections by 1-based frame.
    pub frames: BTreeMap<usize, Vec<Detection>>,
}

impl Tracks {
    /// MOTChallenge text: `frame,id,left,top,width,height,score,-1,-1,-1`
    /// per box, frames in order; the id column is `-1` for detections
    /// (`ids` false), the track id otherwise.
    pub fn mot_text(&self, ids: bool) -> String {
        let mut text = String::new();
        for (frame, boxes) in &self.frames {
            for b in boxes {
                let [x1, y1, x2, y2] = b.bbox;
                let id = if ids { b.track.as_str() } else { "-1" };
                text.push_str(&format!(
                    "{frame},{id},{x1:.2},{y1:.2},{:.2},{:.2},{:.4},-1,-1,-1\n",
                    x2 - x1,
                    y2 - y1,
                    b.score
                ));
            }
        }
        text
    }

    /// Boxes in all frames.
    pub fn boxes(&self) -> usize {
        self.frames.values().map(Vec::len).sum()
    }

    /// The detections of frame `k` (1-based).
    pub fn at(&self, k: usize) -> &[Detection] {
        self.frames.get(&k).map_or(&[], Vec::as_slice)
    }

    /// Reads a track file by its form: `.xml` as JAAD annotations, a first
    /// line starting `frame,` as the CSV form, anything else as MOT.
    pub fn read(path: &Path) -> Result<Self> {
        if path.extension().is_some_and(|x| x == "xml") {
            return Self::jaad(path);
        }
        let text = crate::io::read_text(path)?;
        if text.trim_start().starts_with("frame,") {
            Self::parse(path, &text, Form::Csv)
        } else {
            Self::parse(path, &text, Form::Mot)
        }
    }

    /// Reads MOTChallenge detections (`frame,-1,left,top,width,height,score,...`):
    /// the track file's rows with the id column ignored (every row is its own
    /// detection; ids become `det0`, `det1`, ... per frame).
    pub fn read_detections(path: &Path) -> Result<Self> {
        let text = crate::io::read_text(path)?;
        let mut t = Self::parse_rows(path, &text, Form::Mot)?;
        if let Some((k, d)) = t
            .frames
            .iter()
            .find(|(_, d)| d.len() > MAX_DETECTIONS_PER_FRAME)
        {
            return Err(Error::data(
                path,
                format!(
                    "frame {k} has {} detections, over the limit of {MAX_DETECTIONS_PER_FRAME} (docs/LIMITS.md)",
                    d.len()
                ),
            ));
        }
        for dets in t.frames.values_mut() {
            for (i, d) in dets.iter_mut().enumerate() {
                d.track = format!("det{i}");
            }
        }
        Ok(t)
    }

    fn parse(path: &Path, text: &str, form: Form) -> Result<Self> {
        let t = Self::parse_rows(path, text, form)?;
        for (k, dets) in &t.frames {
            for (i, d) in dets.iter().enumerate() {
                if dets[..i].iter().any(|o| o.track == d.track) {
                    return Err(Error::data(
                        path,
                        format!("frame {k} has track `{}` twice", d.track),
                    ));
                }
            }
        }
        Ok(t)
    }

    fn parse_rows(path: &Path, text: &str, form: Form) -> Result<Self> {
        let mut t = Tracks::default();
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') || (form == Form::Csv && i == 0) {
                continue;
            }
            let (frame, det) = parse_row(line, form).map_err(|(field, why)| {
                Error::data(path, format!("line {}, field `{field}`: {why}", i + 1))
            })?;
            t.frames.entry(frame).or_default().push(det);
        }
        if t.frames.is_empty() {
            return Err(Error::data(path, "holds no rows"));
        }
        Ok(t)
    }

    /// The pedestrian tracks of one JAAD annotation file (frames become 1-based).
    fn jaad(path: &Path) -> Result<Self> {
        let (dir, name) = match (path.parent().and_then(Path::parent), path.file_stem()) {
            (Some(d), Some(n)) => (d, n.to_string_lossy().to_string()),
            _ => {
                return Err(Error::data(
                    path,
                    "expected JAAD/annotations/video_XXXX.xml",
                ))
            }
        };
        let v = crate::data::jaad::read_video(dir, &name)?;
        let mut t = Tracks::default();
        for tr in &v.tracks {
            for (f, b) in tr.frames.iter().zip(&tr.boxes) {
                t.frames
                    .entry(*f as usize + 1)
                    .or_default()
                    .push(Detection {
                        track: tr.id.clone(),
                        bbox: b.map(f64::from),
                        score: 1.0,
                    });
            }
        }
        Ok(t)
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Form {
    Mot,
    Csv,
}

/// A row's frame and box, or the field that is wrong and why.
fn parse_row(
    line: &str,
    form: Form,
) -> std::result::Result<(usize, Detection), (&'static str, String)> {
    let f: Vec<&str> = line.split(',').map(str::trim).collect();
    // Both forms start with six fields: frame, id and four box numbers.
    let need = 6;
    if f.len() < need {
        let why = format!(
            "has {} fields, a {form:?} row needs at least {need}",
            f.len()
        );
        return Err(("row", why));
    }
    let num = |k: usize, name: &'static str| -> std::result::Result<f64, (&'static str, String)> {
        let v: f64 = f[k]
            .parse()
            .map_err(|_| (name, format!("`{}` is not a number", f[k])))?;
        if !v.is_finite() || v.abs() > MAX_COORDINATE as f64 {
            return Err((
                name,
                format!("{v} is not finite or beyond ±{MAX_COORDINATE}"),
            ));
        }
        Ok(v)
    };
    let frame = num(0, "frame")?;
    if frame < 1.0 || frame.fract() != 0.0 || frame > MAX_VIDEO_FRAMES as f64 {
        return Err((
            "frame",
            format!("{frame} is not a frame number 1..={MAX_VIDEO_FRAMES}"),
        ));
    }
    let track = f[1].to_string();
    if track.is_empty() {
        return Err(("id", "is empty".into()));
    }
    let bbox = match form {
        Form::Mot => {
            let (l, tp, w, h) = (
                num(2, "left")?,
                num(3, "top")?,
                num(4, "width")?,
                num(5, "height")?,
            );
            if w <= 0.0 || h <= 0.0 {
                return Err((
                    "width",
                    format!("the box is {w}×{h}: sides must be positive"),
                ));
            }
            [l, tp, l + w, tp + h]
        }
        Form::Csv => {
            let b = [num(2, "x1")?, num(3, "y1")?, num(4, "x2")?, num(5, "y2")?];
            if b[2] <= b[0] || b[3] <= b[1] {
                return Err(("x2", format!("the box {b:?} is empty or inverted")));
            }
            b
        }
    };
    let score = match form {
        Form::Mot if f.len() > 6 => f[6].parse().unwrap_or(1.0),
        _ => 1.0,
    };
    Ok((frame as usize, Detection { track, bbox, score }))
}
