//! Where `vitped predict` puts each frame's results as the pipeline hands
//! them over: the rows, the poses, the overlay frames, the JSON lines and
//! the progress line.

use std::path::{Path, PathBuf};

use super::jsonl::JsonLines;
use super::outputs::{OutDir, RowFormat, Rows, VideoWriter};
use super::overlays::{OverlayWriter, Targets};
use super::predict::PredictArgs;
use vitped::error::{Error, Result};
use vitped::runtime::pipeline::FrameResult;

/// Every frame's outputs, gathered as the run goes.
pub struct Sinks {
    pub rows: Rows,
    pub poses: Option<PoseRows>,
    overlays: Option<OverlayWriter>,
    lines: Option<JsonLines>,
    bar: indicatif::ProgressBar,
    /// Frames handed over so far.
    pub taken: usize,
    /// The last frame's number.
    pub last: usize,
}

impl Sinks {
    /// The outputs `a` asks for, into `out`: `poses` where the pose
    /// estimator runs, `total` frames where the source knows.
    pub fn start(
        a: &PredictArgs,
        out: &mut OutDir,
        poses: bool,
        video: Option<VideoWriter>,
        total: Option<usize>,
    ) -> Result<Self> {
        let pngs = (!a.no_overlay && out.writes_files())
            .then(|| out.overlay())
            .transpose()?;
        let lines = match (a.format, out.writes_files()) {
            (RowFormat::Jsonl, true) => Some(JsonLines::to_file(
                &out.path.join(RowFormat::Jsonl.rows_file()),
            )?),
            (RowFormat::Jsonl, false) => Some(JsonLines::to_stdout()),
            _ => None,
        };
        Ok(Sinks {
            rows: Rows::default(),
            poses: poses.then(PoseRows::default),
            overlays: OverlayWriter::start(Targets { pngs, video })?,
            lines,
            bar: progress(total),
            taken: 0,
            last: 0,
        })
    }

    /// Takes one frame's results.
    pub fn take(&mut self, r: &FrameResult) -> Result<()> {
        self.taken += 1;
        self.last = r.frame.index;
        self.rows.add(r.predictions);
        if let Some(p) = &mut self.poses {
            p.add(r.frame.index, r.tracks, r.poses);
        }
        if let Some(w) = &mut self.overlays {
            w.push(r)?;
        }
        if let Some(l) = &mut self.lines {
            l.frame(r)?;
        }
        self.bar.set_position(r.frame.index as u64);
        let latency = r.frame.arrived.map_or(String::new(), |t| {
            format!(", latency {:.0} ms", t.elapsed().as_secs_f64() * 1e3)
        });
        let dropped = r.frame.index.saturating_sub(self.taken);
        let dropped = (dropped > 0).then(|| format!(", {dropped} dropped"));
        self.bar.set_message(format!(
            "{} tracks, {} predictions{latency}{}",
            r.tracks.len(),
            self.rows.count(),
            dropped.unwrap_or_default()
        ));
        Ok(())
    }

    /// Waits for the overlay writer and clears the progress line; the
    /// video writer, for [`VideoWriter::finish`].
    pub fn finish(&mut self) -> Result<Option<VideoWriter>> {
        self.bar.finish_and_clear();
        let written = self.overlays.take().map(OverlayWriter::finish);
        Ok(written.transpose()?.flatten())
    }
}

/// A bar with the total and the time left where the frame count is known,
/// a spinner with the rate otherwise (a live source: no end to count to).
/// Shown on a terminal only.
fn progress(total: Option<usize>) -> indicatif::ProgressBar {
    match total {
        Some(n) => indicatif::ProgressBar::new(n as u64).with_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} frame {pos}/{len}, {msg} ({per_sec}, {eta} left)",
            )
            .expect("static template"),
        ),
        None => indicatif::ProgressBar::new_spinner().with_style(
            indicatif::ProgressStyle::with_template("{spinner} frame {pos}, {msg} ({per_sec})")
                .expect("static template"),
        ),
    }
}

/// `poses.csv`: one row per joint of every tracked pedestrian in every
/// frame the estimator ran on, frames numbered as in `predictions.csv`.
pub struct PoseRows {
    csv: csv::Writer<Vec<u8>>,
    people: usize,
}

impl Default for PoseRows {
    fn default() -> Self {
        let mut csv = csv::Writer::from_writer(Vec::new());
        // Writing into memory cannot fail.
        let _ = csv.write_record(["frame", "track", "joint", "x", "y", "score"]);
        PoseRows { csv, people: 0 }
    }
}

impl PoseRows {
    fn add(
        &mut self,
        frame: usize,
        tracks: &[vitped::perception::tracks::Detection],
        poses: &[vitped::perception::pose::Pose],
    ) {
        let frame = frame.to_string();
        for (d, p) in tracks.iter().zip(poses) {
            self.people += 1;
            for (name, k) in vitped::perception::pose::KEYPOINTS.iter().zip(p) {
                let _ = self.csv.write_record([
                    frame.as_str(),
                    d.track.as_str(),
                    name,
                    &format!("{:.2}", k.x),
                    &format!("{:.2}", k.y),
                    &format!("{:.4}", k.score),
                ]);
            }
        }
    }

    /// Writes `dir/poses.csv`; its path.
    pub fn write(self, dir: &Path) -> Result<PathBuf> {
        let path = dir.join("poses.csv");
        let people = self.people;
        let bytes = self
            .csv
            .into_inner()
            .map_err(|e| Error::data(&path, format!("cannot write: {e}")))?;
        vitped::io::write_atomically(&path, &bytes)?;
        eprintln!(
            "estimated {people} poses (17 keypoints each): {}",
            path.display()
        );
        Ok(path)
    }
}
