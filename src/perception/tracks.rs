//! Track files: MOTChallenge (`frame,id,left,top,width,height,conf,...`,
//! 1-based frames, ground truth and tracker output alike), CSV with a
//! header naming its columns (`frame,track,x1,y1,x2,y2` or
//! `frame,track,left,top,width,height`, any order, `id` for `track`, an
//! optional `score`), and JAAD annotation XML. Every bad row is an error
//! naming the file, line and field.

use std::collections::BTreeMap;
use std::path::Path;

use crate::error::{Error, Result};
use crate::io::limits::{MAX_COORDINATE, MAX_DETECTIONS_PER_FRAME, MAX_VIDEO_FRAMES};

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
                text.push_str(&mot_row(*frame, b, ids));
            }
        }
        text
    }

    /// Boxes in all frames.
    pub fn boxes(&self) -> usize {
        self.frames.values().map(Vec::len).sum()
    }

    /// Checks the tracks against the frames they are drawn on and cropped
    /// from: `[width, height]` and, where known, the frame count. Refused
    /// (naming `path` and the numbers): tracks that start past the last
    /// frame, and files where over a tenth of the boxes lie wholly outside
    /// the frame (tracks of another video size, e.g. JAAD's 1920×1080).
    /// Returned as warnings: fewer such boxes, boxes crossing the edge,
    /// tracks that run past the last frame.
    pub fn check_against(
        &self,
        path: &Path,
        size: [usize; 2],
        frames: Option<usize>,
    ) -> Result<Vec<String>> {
        let [w, h] = size.map(|v| v as f64);
        let all: Vec<&Detection> = self.frames.values().flatten().collect();
        let outside = all
            .iter()
            .filter(|d| d.bbox[0] >= w || d.bbox[1] >= h || d.bbox[2] <= 0.0 || d.bbox[3] <= 0.0)
            .count();
        let crossing = all
            .iter()
            .filter(|d| {
                d.bbox[0] < -1.0 || d.bbox[1] < -1.0 || d.bbox[2] > w + 1.0 || d.bbox[3] > h + 1.0
            })
            .count();
        let reach = all
            .iter()
            .fold([0f64; 2], |m, d| [m[0].max(d.bbox[2]), m[1].max(d.bbox[3])]);
        let sizes = format!(
            "the frames are {}×{}, the boxes reach x = {:.0}, y = {:.0}",
            size[0], size[1], reach[0], reach[1]
        );
        if outside * 10 > all.len() {
            return Err(Error::data(path, format!(
                "{outside} of {} boxes lie wholly outside the frames ({sizes}): are these tracks of \
                 another video, or of another frame size (JAAD's are 1920×1080)?",
                all.len()
            )));
        }
        if crossing * 2 > all.len() {
            return Err(Error::data(
                path,
                format!(
                "{crossing} of {} boxes reach past the frame's edge ({sizes}): most likely the \
                 header names the columns wrongly (left,top,width,height over x1,y1,x2,y2 data, \
                 or the reverse), or the tracks are of another frame size; docs/STREAMING.md, \
                 \"Track files\", lists the headers read",
                all.len()
            ),
            ));
        }
        let mut warnings = Vec::new();
        if crossing > 0 {
            warnings.push(format!(
                "{}: {crossing} of {} boxes reach past the frame's edge ({outside} wholly outside; \
                 {sizes}): they are drawn clipped and cropped with padding",
                path.display(),
                all.len()
            ));
        }
        if let (Some(n), Some(&first), Some(&last)) =
            (frames, self.frames.keys().next(), self.frames.keys().last())
        {
            if first > n {
                return Err(Error::data(
                    path,
                    format!(
                        "the tracks start at frame {first}, after the source's last frame ({n})"
                    ),
                ));
            }
            if last > n {
                warnings.push(format!(
                    "{}: the tracks run to frame {last}, the source has {n} frames: frames \
                     {}..={last} are not used",
                    path.display(),
                    n + 1
                ));
            }
        }
        Ok(warnings)
    }

    /// The detections of frame `k` (1-based).
    pub fn at(&self, k: usize) -> &[Detection] {
        self.frames.get(&k).map_or(&[], Vec::as_slice)
    }

    /// Reads a track file by its form: `.xml` as JAAD annotations, a first
    /// line that is a header (its first field not a number) as CSV with
    /// columns by name ([`Layout::of_header`]), anything else as MOT.
    pub fn read(path: &Path) -> Result<Self> {
        if path.extension().is_some_and(|x| x == "xml") {
            return Self::jaad(path);
        }
        let text = crate::io::read_text(path)?;
        let first = text
            .lines()
            .map(str::trim)
            .find(|l| !l.is_empty() && !l.starts_with('#'));
        match first {
            Some(h)
                if h.split(',')
                    .next()
                    .is_some_and(|f| f.trim().parse::<f64>().is_err()) =>
            {
                let layout = Layout::of_header(h).map_err(|why| Error::data(path, why))?;
                Self::parse(path, &text, &layout)
            }
            _ => Self::parse(path, &text, &Layout::MOT),
        }
    }

    /// Reads MOTChallenge detections (`frame,-1,left,top,width,height,score,...`):
    /// the track file's rows with the id column ignored (every row is its own
    /// detection; ids become `det0`, `det1`, ... per frame).
    pub fn read_detections(path: &Path) -> Result<Self> {
        let text = crate::io::read_text(path)?;
        let mut t = Self::parse_rows(path, &text, &Layout::MOT)?;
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

    fn parse(path: &Path, text: &str, layout: &Layout) -> Result<Self> {
        let t = Self::parse_rows(path, text, layout)?;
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

    fn parse_rows(path: &Path, text: &str, layout: &Layout) -> Result<Self> {
        let mut t = Tracks::default();
        let mut header = layout.header;
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            if std::mem::take(&mut header) {
                continue;
            }
            let (frame, det) = parse_row(line, layout).map_err(|(field, why)| {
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

/// Which column holds what: MOTChallenge's fixed order, or a CSV header's.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    frame: usize,
    track: usize,
    /// `x1, y1, x2, y2` (corners) or `left, top, width, height`.
    bbox: [usize; 4],
    corners: bool,
    score: Option<usize>,
    /// The first row is the header.
    header: bool,
    /// Fields a row has at least.
    fields: usize,
}

/// A CSV header's accepted column names (docs/STREAMING.md).
const CSV_COLUMNS: &str = "frame, track (or id), and either x1,y1,x2,y2 or \
left,top,width,height, and optionally score";

impl Layout {
    const MOT: Layout = Layout {
        frame: 0,
        track: 1,
        bbox: [2, 3, 4, 5],
        corners: false,
        score: Some(6),
        header: false,
        fields: 6,
    };

    /// The columns a CSV header names; an unknown, missing or repeated
    /// column is refused, naming it and what is accepted.
    pub fn of_header(header: &str) -> std::result::Result<Layout, String> {
        let cols: Vec<String> = header
            .split(',')
            .map(|c| c.trim().to_ascii_lowercase())
            .collect();
        let find = |names: &[&str]| -> Vec<usize> {
            (0..cols.len())
                .filter(|&i| names.contains(&cols[i].as_str()))
                .collect()
        };
        let known = [
            "frame",
            "track",
            "id",
            "x1",
            "y1",
            "x2",
            "y2",
            "left",
            "top",
            "width",
            "height",
            "score",
            "conf",
            "confidence",
        ];
        if let Some(c) = cols.iter().find(|c| !known.contains(&c.as_str())) {
            return Err(format!(
                "header column `{c}` is not one of {CSV_COLUMNS} (header: `{header}`)"
            ));
        }
        let one = |names: &[&str]| -> std::result::Result<Option<usize>, String> {
            match find(names)[..] {
                [] => Ok(None),
                [i] => Ok(Some(i)),
                _ => Err(format!(
                    "header names `{}` twice (header: `{header}`)",
                    names.join("`/`")
                )),
            }
        };
        let need = |names: &[&str]| -> std::result::Result<usize, String> {
            one(names)?.ok_or_else(|| {
                format!(
                    "header has no `{}` column: it needs {CSV_COLUMNS} (header: `{header}`)",
                    names[0]
                )
            })
        };
        let (frame, track) = (need(&["frame"])?, need(&["track", "id"])?);
        let corners = find(&["x1", "y1", "x2", "y2"]);
        let sizes = find(&["left", "top", "width", "height"]);
        let bbox = match (corners.len(), sizes.len()) {
            (4, 0) => [need(&["x1"])?, need(&["y1"])?, need(&["x2"])?, need(&["y2"])?],
            (0, 4) => [need(&["left"])?, need(&["top"])?, need(&["width"])?, need(&["height"])?],
            _ => {
                return Err(format!(
                    "header must name a whole box, x1,y1,x2,y2 or left,top,width,height, and not a mix (header: `{header}`)"
                ))
            }
        };
        Ok(Layout {
            frame,
            track,
            bbox,
            corners: corners.len() == 4,
            score: one(&["score", "conf", "confidence"])?,
            header: true,
            fields: cols.len(),
        })
    }
}

/// A row's frame and box, or the field that is wrong and why.
fn parse_row(
    line: &str,
    layout: &Layout,
) -> std::result::Result<(usize, Detection), (&'static str, String)> {
    let f: Vec<&str> = line.split(',').map(str::trim).collect();
    if f.len() < layout.fields {
        let why = format!(
            "has {} fields, a row needs at least {}",
            f.len(),
            layout.fields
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
    let frame = num(layout.frame, "frame")?;
    if frame < 1.0 || frame.fract() != 0.0 || frame > MAX_VIDEO_FRAMES as f64 {
        return Err((
            "frame",
            format!("{frame} is not a frame number 1..={MAX_VIDEO_FRAMES}"),
        ));
    }
    let track = f[layout.track].to_string();
    if track.is_empty() {
        return Err(("id", "is empty".into()));
    }
    let [a, b, c, d] = layout.bbox;
    let bbox = if layout.corners {
        let b = [num(a, "x1")?, num(b, "y1")?, num(c, "x2")?, num(d, "y2")?];
        if b[2] <= b[0] || b[3] <= b[1] {
            return Err(("x2", format!("the box {b:?} is empty or inverted")));
        }
        b
    } else {
        let (l, tp, w, h) = (
            num(a, "left")?,
            num(b, "top")?,
            num(c, "width")?,
            num(d, "height")?,
        );
        if w <= 0.0 || h <= 0.0 {
            return Err((
                "width",
                format!("the box is {w}×{h}: sides must be positive"),
            ));
        }
        [l, tp, l + w, tp + h]
    };
    let score = match layout.score {
        Some(k) if k < f.len() => f[k].parse().unwrap_or(1.0),
        _ => 1.0,
    };
    Ok((frame as usize, Detection { track, bbox, score }))
}

/// One MOTChallenge row (`frame,id,left,top,width,height,score,-1,-1,-1`)
/// of `b` at `frame`; the id is -1 unless `ids` (detections, not tracks).
pub fn mot_row(frame: usize, b: &Detection, ids: bool) -> String {
    let [x1, y1, x2, y2] = b.bbox;
    let id = if ids { b.track.as_str() } else { "-1" };
    format!(
        "{frame},{id},{x1:.2},{y1:.2},{:.2},{:.2},{:.4},-1,-1,-1\n",
        x2 - x1,
        y2 - y1,
        b.score
    )
}
