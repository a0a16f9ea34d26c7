//! `--format jsonl`: one JSON object per frame, written and flushed as the
//! frame is done, for a program downstream (a planner) that reads as the
//! run goes. The layout is documented in docs/STREAMING.md, "Live
//! sources".

use std::io::Write;
use std::path::Path;

use super::rowfile::RowFile;
use vitped::error::{Error, Result};
use vitped::runtime::pipeline::FrameResult;
use vitped::runtime::stream::crosses;

/// Where the lines go: `OUT/predictions.jsonl`, or standard output.
pub enum JsonLines {
    File(RowFile),
    /// Standard output, written as each line is done. A reader that is
    /// slow holds the run back (the pipe fills and the write waits: a live
    /// source then drops frames, counted); one that is gone ends the run
    /// quietly, as a Unix tool does.
    Stdout,
}

impl JsonLines {
    /// Lines into `path` (made new), each whole once written: a run that
    /// stops keeps the frames it finished.
    pub fn to_file(path: &Path) -> Result<Self> {
        Ok(JsonLines::File(RowFile::create(path, b"", b"")?))
    }

    /// Writes `r`'s line.
    pub fn frame(&mut self, r: &FrameResult) -> Result<()> {
        let mut line = serde_json::to_vec(&record(r)).unwrap_or_default();
        line.push(b'\n');
        match self {
            JsonLines::File(f) => {
                f.row(&line);
                f.commit()
            }
            JsonLines::Stdout => {
                let mut out = std::io::stdout().lock();
                match out.write_all(&line).and_then(|_| out.flush()) {
                    Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
                        super::interrupt::stdout_closed();
                        Ok(())
                    }
                    r => r.map_err(|e| {
                        Error::Unsupported(format!("writing to standard output: {e}"))
                    }),
                }
            }
        }
    }

    /// Closes the file (its lines are whole already).
    pub fn finish(self) -> Result<()> {
        match self {
            JsonLines::File(f) => f.finish().map(|_| ()),
            JsonLines::Stdout => Ok(()),
        }
    }
}

/// One frame: its number and time, the latency so far, the scene flags
/// where the model reads them, and every tracked
/// pedestrian with its box, probability (null while its window fills),
/// keypoints and orientation where they were computed.
fn record(r: &FrameResult) -> serde_json::Value {
    let pedestrians: Vec<serde_json::Value> = r
        .tracks
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let p = r.predictions.iter().find(|p| p.track == d.track);
            let p = p.map(|p| p.probability);
            let keypoints = r.poses.get(i).map(|pose| {
                pose.iter()
                    .map(|k| [round(k.x, 2), round(k.y, 2), round(k.score, 4)])
                    .collect::<Vec<_>>()
            });
            let facing = r.orientations.get(i).copied().flatten();
            serde_json::json!({
                "track": d.track,
                "box": d.bbox.map(|v| round(v, 2)),
                "probability": p,
                "crossing": p.map(crosses),
                "keypoints": keypoints,
                "orientation": facing.map(|f| f.orientation.word()),
                "orientation_from": facing.map_or("none", |f| f.from.name()),
            })
        })
        .collect();
    let latency = r
        .frame
        .arrived
        .map(|t| round(t.elapsed().as_secs_f64() * 1e3, 2));
    let scene = r
        .scene
        .map(|s| serde_json::json!({"stop_sign": s.stop_sign, "traffic_light": s.light.colour()}));
    serde_json::json!({
        "frame": r.frame.index,
        "time": r.frame.time.map(|t| round(t, 4)),
        "latency_ms": latency,
        "scene": scene,
        "pedestrians": pedestrians,
        "cpu_fallback": r.fallback,
    })
}

fn round(v: impl Into<f64>, digits: i32) -> f64 {
    let scale = 10f64.powi(digits);
    (v.into() * scale).round() / scale
}
