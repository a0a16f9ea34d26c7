//! `OUT/context.csv` (or `context.json` under `--format json`): what the
//! camera told the model about each tracked box at each frame where the
//! pipeline computes it: the orientation and the cue that said it, and
//! the scene flags (docs/STREAMING.md, "What the camera saw"). Written frame
//! by frame as [`RowFile`]s are.

use std::path::{Path, PathBuf};

use super::outputs::RowFormat;
use super::rowfile::RowFile;
use vitped::data::context::Scene;
use vitped::error::Result;
use vitped::perception::orientation::Facing;
use vitped::runtime::pipeline::FrameResult;

/// The CSV header.
pub const HEADER: &str =
    "frame,track,x1,y1,x2,y2,orientation,orientation_from,stop_sign,traffic_light";

/// The context rows of a run.
pub struct ContextRows {
    file: RowFile,
    json: bool,
}

impl ContextRows {
    /// Makes `dir/context.csv`, or `context.json` for [`RowFormat::Json`].
    pub fn create(dir: &Path, format: RowFormat) -> Result<Self> {
        let json = format == RowFormat::Json;
        let file = match json {
            true => RowFile::create(&dir.join("context.json"), b"[", b"\n]\n")?,
            false => RowFile::create(
                &dir.join("context.csv"),
                format!("{HEADER}\n").as_bytes(),
                b"",
            )?,
        };
        Ok(ContextRows { file, json })
    }

    /// Writes one frame's rows: every tracked box, where the pipeline saw
    /// the frame (on the stride).
    pub fn add(&mut self, r: &FrameResult) -> Result<()> {
        if r.orientations.is_empty() && r.scene.is_none() {
            return self.file.commit();
        }
        for (i, d) in r.tracks.iter().enumerate() {
            let facing = r.orientations.get(i).copied().flatten();
            let first = self.file.rows() == 0;
            let row = match self.json {
                true => json_row(r.frame.index, &d.track, d.bbox, facing, r.scene, first),
                false => csv_row(r.frame.index, &d.track, d.bbox, facing, r.scene),
            };
            self.file.row(row.as_bytes());
        }
        self.file.commit()
    }

    /// Rows written.
    pub fn rows(&self) -> usize {
        self.file.rows()
    }

    /// Closes the file; its path.
    pub fn finish(self) -> Result<PathBuf> {
        self.file.finish()
    }

    /// After a failure: the whole rows kept, closed.
    pub fn close_whole(self) {
        self.file.close_whole();
    }
}

fn csv_row(
    frame: usize,
    track: &str,
    b: [f64; 4],
    facing: Option<Facing>,
    scene: Option<Scene>,
) -> String {
    let mut csv = csv::WriterBuilder::new().from_writer(Vec::new());
    let coords = b.map(|v| format!("{v:.2}"));
    let row = [
        frame.to_string(),
        track.to_string(),
        coords[0].clone(),
        coords[1].clone(),
        coords[2].clone(),
        coords[3].clone(),
        facing.map_or("", |f| f.orientation.word()).into(),
        facing.map_or("none", |f| f.from.name()).into(),
        scene.map_or(String::new(), |s| u8::from(s.stop_sign).to_string()),
        scene.and_then(|s| s.light.colour()).unwrap_or("").into(),
    ];
    let _ = csv.write_record(&row);
    String::from_utf8(csv.into_inner().unwrap_or_default()).unwrap_or_default()
}

fn json_row(
    frame: usize,
    track: &str,
    b: [f64; 4],
    facing: Option<Facing>,
    scene: Option<Scene>,
    first: bool,
) -> String {
    let o = serde_json::json!({
        "frame": frame,
        "track": track,
        "box": b.map(|v| (v * 100.0).round() / 100.0),
        "orientation": facing.map(|f| f.orientation.word()),
        "orientation_from": facing.map_or("none", |f| f.from.name()),
        "stop_sign": scene.map(|s| s.stop_sign),
        "traffic_light": scene.and_then(|s| s.light.colour()),
    });
    format!("{}\n  {o}", if first { "" } else { "," })
}
